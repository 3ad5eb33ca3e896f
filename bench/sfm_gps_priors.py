"""init's structure from motion of the real DJI survey with the images' GPS positions as pose
priors, to be judged on held-out views (README, "From `thermal init` alone").

    .venv/bin/python bench/sfm_gps_priors.py OUT [--sigma-h 1.5] [--sigma-v 3.0]
    .venv/bin/python -m thermal_addon init IMAGES --colmap OUT/sparse/0 --out OUT/survey
    .venv/bin/python -m thermal_addon validate OUT/survey/survey.toml --out OUT/survey/twin

The same pictures (reconstruct's decoded, equalised frames), camera model, single thread and seed
as reconstruct.py; then each image's GPS (EXIF/XMP, DJI's absolute altitude) is written into
pycolmap's database as a WGS84 pose prior with the given sigmas, and the incremental mapping runs
with use_prior_position (pycolmap 4.2.1). On the shared survey: 33 of 33 registered, focal
714.8 px, held-out 0.736 C against 0.73 C without the priors (not adopted).
"""

import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))

from demo_real import DATA  # noqa: E402

import extension_package  # noqa: E402,F401  (the library as thermal_twin.thermal_addon)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--sigma-h", type=float, default=1.5, help="horizontal GPS sigma, metres")
    parser.add_argument("--sigma-v", type=float, default=3.0, help="vertical GPS sigma, metres")
    args = parser.parse_args()
    import pycolmap

    from thermal_twin.thermal_addon.geo import reconstruct
    from thermal_twin.thermal_addon.io.pose_hints import read_pose_hints

    images = DATA / "images"
    work = args.out / ".sfm"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    names = sorted(p.name for p in images.iterdir() if p.suffix.lower() == ".jpg")
    pictures = reconstruct._feature_pictures(images, names, work / "pictures", print)
    originals = dict(zip(pictures, names))
    db = work / "database.db"
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "OPENCV"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = 1
    t0 = time.perf_counter()
    pycolmap.extract_features(db, work / "pictures", image_names=pictures, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=extraction)
    pycolmap.set_random_seed(0)
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = 1
    pycolmap.match_exhaustive(db, matching_options=matching)
    with pycolmap.Database.open(db) as database:
        for image in database.read_all_images():
            hints = read_pose_hints(images / originals[image.name])
            altitude = hints.absolute_altitude_m if hints.absolute_altitude_m is not None else hints.gps_altitude_m
            if hints.latitude_deg is None or altitude is None:
                continue
            prior = pycolmap.PosePrior(position=np.array([hints.latitude_deg, hints.longitude_deg, altitude]),
                                       position_covariance=np.diag([args.sigma_h ** 2, args.sigma_h ** 2,
                                                                    args.sigma_v ** 2]),
                                       coordinate_system=pycolmap.PosePriorCoordinateSystem.WGS84)
            prior.corr_data_id = pycolmap.data_t(
                sensor_id=pycolmap.sensor_t(type=pycolmap.SensorType.CAMERA, id=image.camera_id), id=image.image_id)
            database.write_pose_prior(prior)
        print(f"{database.num_pose_priors()} pose priors")
    pycolmap.set_random_seed(0)
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = 1
    options.use_prior_position = True
    models = pycolmap.incremental_mapping(db, work / "pictures", work / "sparse", options=options)
    best = max(models.values(), key=lambda r: r.num_reg_images())
    for image in best.images.values():
        image.name = originals[image.name]
    sparse = args.out / "sparse" / "0"
    shutil.rmtree(sparse, ignore_errors=True)
    sparse.mkdir(parents=True)
    best.write(sparse)
    camera = next(iter(best.cameras.values()))
    print(f"{best.num_reg_images()} of {len(names)} registered, {best.num_points3D()} points, "
          f"{best.compute_mean_reprojection_error():.2f} px, focal {camera.params[:2]}, "
          f"{time.perf_counter() - t0:.0f} s; model in {sparse}")


if __name__ == "__main__":
    main()
