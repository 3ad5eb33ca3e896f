"""`thermal reconstruct IMAGES --out DIR`: structure from motion with pycolmap, and a mesh.

Features (SIFT, CPU or GPU as pycolmap finds), matching (exhaustive for small sets, sequential
for flight lines), incremental mapping; the largest model goes to DIR/sparse/0. Without a mesh
of its own a survey needs one: for nadir surveys a 2.5D Delaunay terrain over the reliable points
(terrain.py) goes to DIR/terrain.obj. (pycolmap's Poisson meshing needs a dense MVS cloud, which
needs CUDA; on a machine without it the terrain is the mesh there is.)

Radiometric frames (DJI R-JPEG, 16-bit TIFF/PNG counts, float TIFF/EXR/NPY) are decoded and the
features found on 8-bit pictures of their values (`equalised_for_features`), never on a file's
embedded 8-bit preview: on the real DJI survey a model from the R-JPEGs' previews put the focal
length 4 % off and doubled the twin's held-out error (1.76 against 0.79 C, issue #34).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np

from ..base.errors import InputError
from ..io.outputs import check_output_folder
from ..io.thermal_images import EXTENSIONS

MATCHERS = ("exhaustive", "sequential")


def reconstruct(images, out, matcher: str = "exhaustive", camera_model: str = "OPENCV", single_camera: bool = True,
                mesh: str = "terrain", progress=print, names=None, refine_principal_point: bool = False) -> dict:
    """names: only these files of the folder (default: every image in it). refine_principal_point:
    let the bundle adjustment move it (COLMAP keeps it at the image centre by default, right for
    most RGB lenses; a thermal core is often mounted a few pixels off)."""
    import pycolmap

    images, out = Path(images), Path(out)
    if not images.is_dir():
        raise InputError("image folder not found", images)
    names = sorted(names if names is not None else
                   (p.name for p in images.iterdir() if p.is_file() and p.suffix.lower() in EXTENSIONS))
    if len(names) < 3:
        raise InputError(f"structure from motion needs at least 3 images, found {len(names)}", images)
    if matcher not in MATCHERS:
        raise InputError(f"--matcher must be one of {', '.join(MATCHERS)}")
    check_output_folder(out, [images])  # its sparse/0 is replaced: never the images' own folder or above it
    out.mkdir(parents=True, exist_ok=True)
    work = out / ".sfm"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    db = work / "database.db"
    folder, originals = images, None
    pictures = _feature_pictures(images, names, work / "pictures", progress)
    if pictures is not None:  # radiometric frames: pycolmap reads their 8-bit pictures, named back afterwards
        folder, originals = work / "pictures", dict(zip(pictures, names))
        names = pictures
    t = {"start": time.perf_counter()}
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    mode = pycolmap.CameraMode.SINGLE if single_camera else pycolmap.CameraMode.AUTO
    progress(f"reconstruct: features of {len(names)} images")
    # one extraction thread: threads add the images to the database in the order they finish, and
    # the image ids (which decide the mapper's initial pair) then differ from run to run
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = 1
    pycolmap.extract_features(db, folder, image_names=names, camera_mode=mode, reader_options=reader,
                              extraction_options=extraction)
    t["features"] = time.perf_counter()
    progress(f"reconstruct: {matcher} matching")
    # One thread and a fixed seed for matching and mapping: the same images give the same model
    # on one machine (RANSAC draws at random per thread; threaded bundle adjustment sums in a
    # different order each run).
    pycolmap.set_random_seed(0)
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = 1
    (pycolmap.match_exhaustive if matcher == "exhaustive" else pycolmap.match_sequential)(db, matching_options=matching)
    t["matching"] = time.perf_counter()
    progress("reconstruct: incremental mapping")
    pycolmap.set_random_seed(0)
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = 1
    options.ba_refine_principal_point = refine_principal_point
    models = pycolmap.incremental_mapping(db, folder, work / "sparse", options=options)
    t["mapping"] = time.perf_counter()
    if not models:
        raise InputError("no model could be reconstructed (too little overlap or texture?)", images)
    best = max(models.values(), key=lambda r: r.num_reg_images())
    if originals is not None:
        for image in best.images.values():
            image.name = originals[image.name]
    sparse = out / "sparse" / "0"
    if sparse.exists():
        shutil.rmtree(sparse)
    sparse.mkdir(parents=True)
    best.write(sparse)
    summary = {"images": len(names), "registered": best.num_reg_images(), "points": best.num_points3D(),
               "mean_reprojection_error_px": best.compute_mean_reprojection_error(), "sparse": str(sparse),
               "pictures": "decoded values, histogram-equalised" if originals is not None else "the image files",
               "seconds": {"features": t["features"] - t["start"], "matching": t["matching"] - t["features"],
                           "mapping": t["mapping"] - t["matching"]}}
    if mesh == "terrain":
        summary["mesh"] = str(terrain_from_model(sparse, out / "terrain.obj"))
    shutil.rmtree(work, ignore_errors=True)
    return summary


def _feature_pictures(images: Path, names: list[str], folder: Path, progress) -> list[str] | None:
    """8-bit pictures of the decoded values of radiometric frames, written to `folder` as PNG
    (one per name, in order), or None when the images are ordinary pictures (RGB). Equalising
    each frame by rank is invariant to any increasing conversion, so DJI raw counts give the
    very pictures that DJI's (slow) conversion to degrees C would."""
    import cv2

    from ..io.thermal_images import read_thermal

    def decoded(name):
        try:
            return read_thermal(images / name)
        except InputError as exc:
            if any(s in str(exc) for s in ("8-bit", "no DJI thermal data", "single-channel")):
                return None  # an ordinary picture: no radiometric values in it
            raise

    first = decoded(names[0])
    if first is None:
        return None
    progress(f"reconstruct: 8-bit pictures of the {len(names)} decoded frames for the features")
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for k, name in enumerate(names):
        values = first if k == 0 else decoded(name)
        if values is None:
            raise InputError("an ordinary 8-bit picture among radiometric frames: structure from motion takes one "
                             "kind (put the RGB images in a folder of their own)", images / name)
        picture = f"{k:05d}_{Path(name).stem}.png"  # unique even for a.tif beside a.npy
        if not cv2.imwrite(str(folder / picture), equalised_for_features(values)):
            raise InputError("could not write the feature picture (disk full?)", folder / picture)
        out.append(picture)
    return out


def terrain_from_model(sparse: Path, path: Path) -> Path:
    """A 2.5D terrain mesh (OBJ with UVs) over the reliable points of a COLMAP model."""
    from ..io.colmap import read_model
    from .terrain import reliable_points, terrain_mesh, write_obj

    model = read_model(sparse)
    centres = np.array([im.cam_from_world.centre for im in model.images.values()])
    points = reliable_points(model.points.xyz, model.points.error, model.points.track_lengths)
    vertices, faces, uv = terrain_mesh(points, viewer=centres.mean(axis=0))
    write_obj(path, vertices, faces, uv)
    return path


def equalised_for_features(values: np.ndarray) -> np.ndarray:
    """An 8-bit image of a thermal frame for feature extraction: each value replaced by its rank
    (histogram equalisation over the frame, NaN as the coldest). A linear stretch leaves a wall's
    fraction of a degree of texture in one or two grey levels next to a -20 C sky; the ranks spread
    it over the whole range, and SIFT only needs the order of the values locally."""
    flat = np.nan_to_num(np.asarray(values, dtype=np.float64).ravel(), nan=-np.inf)
    rank = np.empty(flat.size, dtype=np.int64)
    rank[np.argsort(flat, kind="stable")] = np.arange(flat.size)
    return (rank * 256 // flat.size).astype(np.uint8).reshape(np.shape(values))
