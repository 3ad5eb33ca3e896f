"""Is there lens vignetting (a flat-field error) in the real DJI survey? The samples of every view
against the twin of all views, by distance from the image centre.

    .venv/bin/python bench/vignetting.py [--resolution 1024]

Bakes ../shared/datasets/dji_m2ea_nadir (the demo's terrain and survey, projection engine), takes
each sample's residual against the median twin after its view's own offset (harmonise.view_offsets),
and prints the median and mean residual per tenth of the normalised image radius (0: the centre,
1: a corner). A flat field that darkens or brightens towards the border shows as a trend; what is
flat is not vignetting. Then the survey-wide flat field the harmonisation fits (flat_field.py:
a r^2 + b r^4, with the offsets, from the shared texels) and what its rule decides.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))

from demo_real import DATA, SURVEY, make_terrain  # noqa: E402  (the demo's terrain and survey)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=1024)
    args = parser.parse_args()
    import bpy

    import thermal_twin
    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.radiometry.flat_field import FIT_SAMPLES, flat_field_line, survey_flat_field
    from thermal_twin.thermal_addon.radiometry.harmonise import harmonisation_terms
    from thermal_twin.thermal_addon.radiometry.offsets import (
        OffsetSolver,
        fill_offsets,
        fuse,
        kept_samples,
        view_offsets,
    )
    from thermal_twin.thermal_addon.survey.schema import load_survey

    thermal_twin.register()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        make_terrain(tmp)
        (tmp / "survey.toml").write_text(SURVEY.format(colmap=DATA / "colmap_sparse", images=DATA / "images",
                                                       resolution=args.resolution, harmonise="none"))
        survey = load_survey(tmp / "survey.toml").with_bake(engine="projection")
        bpy.ops.wm.read_homefile(use_empty=True)
        scene_data = survey_scene.load_survey_scene(survey, progress=None)
        samples = []
        result = bake_run.bake_survey(scene_data, on_view=lambda view, seen, idx, value, weight, cos: samples.append(
            kept_samples(idx, value, weight, cos)))
    views = [v for v, _ in scene_data.views]
    n = len(result.covered)
    twin = fuse(samples, np.zeros(len(samples)), n, ("median",)).result("median", 1).value
    offsets = fill_offsets("offset", view_offsets(samples, n))
    radius, residual = [], []
    for view, (idx, value, _, _), offset in zip(views, samples, offsets):
        cam = view.camera
        xy = cam.img_from_cam(view.thermal_from_world.apply(result.positions[idx]))
        centre = np.array([cam.width, cam.height]) / 2
        ok = np.isfinite(twin[idx])
        radius.append(np.linalg.norm(xy - centre, axis=1)[ok] / np.hypot(*centre))
        residual.append((value - offset - twin[idx])[ok])
    radius, residual = np.concatenate(radius), np.concatenate(residual)
    print(f"real DJI survey, {len(views)} views, {args.resolution}^2: sample minus twin (C), own offset removed")
    print(f"{'radius':>10} {'samples':>9} {'median':>8} {'mean':>8}")
    for lo in np.arange(0.0, 1.0, 0.1):
        m = (radius >= lo) & (radius < lo + 0.1)
        if m.any():
            print(f"{lo:.1f}-{lo + 0.1:.1f} {m.sum():>9} {np.median(residual[m]):>+8.3f} {np.mean(residual[m]):>+8.3f}")
    t0 = time.perf_counter()
    _, radial = harmonisation_terms("offset", views, result.positions, samples)
    t1 = time.perf_counter()
    solver = OffsetSolver(samples, n)
    t2 = time.perf_counter()
    flat = survey_flat_field(samples, radial, n, solver)
    t3 = time.perf_counter()
    print(flat_field_line(flat.to_dict()))
    print(f"seconds: the samples' radial terms {t1 - t0:.1f}, the offsets' solver {t2 - t1:.1f} (built once per bake "
          f"either way), the flat field's fit {t3 - t2:.1f} (of a subset of about {FIT_SAMPLES:,} samples)")
    print("per view, the corner it shows:", " ".join(f"{c:+.2f}" for c in flat.view_corners()))


if __name__ == "__main__":
    main()
