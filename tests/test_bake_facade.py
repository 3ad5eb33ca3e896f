"""Facade acceptance: accuracy against the analytic truth, occlusion, and what fusion removes."""

import numpy as np
import pytest
from conftest import ROOT

from sample_scenes.facade import generate as facade
from sample_scenes.reference import near_edge, reference_view, texel_truth

pytestmark = pytest.mark.blender
RESOLUTION = 1024  # texels of 2.4 cm: the 3 cm interior margin still excludes every boundary texel
HIGH_VIEWS = {f"IMG_{k:04d}_T" for k in range(27, 33)}  # from 9.5 m, above the balcony


# Every facade acceptance holds for both engines. The Cycles bake at 1024^2 (two of them, about
# 110 s each) is left to `make test-all`: `make test` holds the projection engine to the same
# bounds, and test_projection_engine.py holds the two engines to 0.002 C of each other, view by
# view, on the tiny survey and on the facade's views past the balcony (occlusion).
ENGINES = [pytest.param("cameralight", marks=pytest.mark.slow), "projection"]


def _bake(survey_file, on_view=None, engine="cameralight"):
    import bpy

    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(ROOT / "sample_scenes" / "facade" / survey_file).with_bake(resolution=RESOLUTION,
                                                                                  engine=engine)
    bpy.ops.wm.read_homefile(use_empty=True)
    scene_data = survey_scene.build_scene(survey, progress=None)
    return scene_data, bake_run.bake_survey(scene_data, on_view=on_view)


@pytest.fixture(scope="module")
def truth():
    return texel_truth(facade, RESOLUTION)


@pytest.fixture(scope="module", params=ENGINES)
def noisy(addon, request):
    seen = {}

    def keep(view, seen_cov, idx, value, weight, cos):
        if view.name in HIGH_VIEWS:
            seen[view.name] = seen_cov.copy()

    scene_data, result = _bake("survey_known_line.toml", keep, request.param)
    return scene_data, result, seen


@pytest.fixture(scope="module")
def inspected(noisy):
    """Statistics and anomalies of the noisy median bake in degrees C (the known line)."""
    import bpy

    from thermal_twin.thermal_addon.scene.components import records
    from thermal_twin.thermal_addon.scene.inspect_scene import inspect_texels

    scene_data, result, _ = noisy
    fused = result.fusion.result("median")
    celsius = fused.value.astype(np.float64) * facade.SLOPE + facade.INTERCEPT
    found = inspect_texels(bpy.context.scene, scene_data.target, result.resolution, result.covered, result.positions,
                           result.component, celsius, fused.count, "C", 1.0)
    return found, records(bpy.context.scene), result


@pytest.fixture(scope="module", params=ENGINES)
def clean(addon, request):
    return _bake("survey_clean.toml", engine=request.param)[1]


def _errors(result, truth, mode, raw=True):
    fused = result.fusion.result(mode)
    value = fused.value * facade.SLOPE + facade.INTERCEPT if raw else fused.value
    t = result.texture(value)
    views = result.texture(fused.count.astype(np.float32), 0.0)
    return t - truth["truth"], np.isfinite(t) & truth["on"], views


def _rmse(e):
    return float(np.sqrt(np.mean(e**2)))


def test_noise_free_accuracy(clean, truth):
    err, seen, views = _errors(clean, truth, "mean")
    interior = seen & truth["interior"] & (views >= 3)
    assert interior.sum() > 300000
    assert _rmse(err[interior]) <= 0.02
    assert np.percentile(np.abs(err[interior]), 99) <= 0.15
    assert _rmse(err[seen]) <= 0.15  # component boundaries included


def test_noisy_accuracy_with_median(noisy, truth):
    _, result, _ = noisy
    err, seen, views = _errors(result, truth, "median")
    interior = seen & truth["interior"] & (views >= 3)
    assert _rmse(err[interior]) <= 0.04
    assert np.percentile(np.abs(err[interior]), 99) <= 0.15
    assert _rmse(err[seen]) <= 0.15


def _reflection_region(truth):
    region = np.zeros(truth["on"].shape, bool)
    pts = np.nan_to_num(truth["points"])
    for blobs in facade.REFLECTION_VIEWS.values():
        for centre, _, sigma in blobs:
            region |= np.linalg.norm(pts - np.array(centre), axis=2) < 2 * sigma
    return region & truth["interior"]


def test_robust_fusion_removes_reflections_and_mean_does_not(noisy, truth):
    _, result, _ = noisy
    region = _reflection_region(truth)
    worst = {}
    for mode in ("median", "min", "mean"):
        err, seen, _ = _errors(result, truth, mode)
        worst[mode] = float(np.abs(err[seen & region]).max())
    assert worst["median"] <= 0.3 and worst["min"] <= 0.3
    assert worst["mean"] > 0.5  # the blobs visibly survive a plain mean


def test_wall_under_the_balcony_is_not_painted_from_above(noisy, truth):
    scene_data, result, seen = noisy
    res = RESOLUTION
    pts = truth["points"]
    under = (truth["component"] == "wall") & (pts[..., 0] > 4.2) & (pts[..., 0] < 7.8) & (pts[..., 2] > 1.8) & (
        pts[..., 2] < 2.95) & truth["interior"]
    assert under.sum() > 1000
    views = {v.name: v for v, _ in scene_data.views}
    assert set(seen) == HIGH_VIEWS
    for name, seen_cov in seen.items():
        baked = np.zeros(res * res, bool)
        baked[result.covered[seen_cov]] = True
        ref_seen, _ = reference_view(truth, views[name], 75.0)
        edge = near_edge(ref_seen.reshape(res, res), truth["on"]).ravel()
        hidden = under.ravel() & ~ref_seen  # rays from this view to these texels hit the slab
        assert hidden.sum() > 0.5 * under.sum()
        assert not baked[hidden & ~edge].any(), f"{name} painted wall that the balcony hides from it"
        # and the light did reach the wall above the slab wherever the reference sees it
        above = ((truth["component"] == "wall") & (pts[..., 2] > 3.6) & (pts[..., 2] < 3.9)).ravel()
        reached = above & ref_seen & ~edge
        assert reached.sum() > 1000 and baked[reached].all()


def test_probe_fit_recovers_the_radiometric_line(noisy):
    """The same thermal images as survey.toml (probes): the fit on fused raw values at the probes."""
    from thermal_twin.thermal_addon.radiometry.probe_fit import fit_line, read_probes, sample_at_probes

    _, result, _ = noisy
    raw = result.fusion.result("median").value.astype(np.float64)
    probes = sample_at_probes(read_probes(ROOT / "sample_scenes" / "facade" / "probes.csv"), result.positions, raw)
    assert all(p.texels >= 3 for p in probes)
    fit = fit_line([p.raw for p in probes], [p.temperature_c for p in probes])
    assert fit.slope == pytest.approx(facade.SLOPE, rel=0.01)
    assert fit.intercept == pytest.approx(facade.INTERCEPT, rel=0.01)
    assert fit.rmse_c == pytest.approx(0.1, rel=0.2)  # the probes' own noise is 0.1 C
    assert np.isfinite(fit.loo_rmse_c) and fit.loo_rmse_c >= fit.rmse_c
    assert fit.probes == 12 and fit.r2 > 0.98


def test_fusion_share_of_bake_time_is_recorded(noisy):
    _, result, _ = noisy
    timings = result.timings
    assert timings["bake_s"] > 0 and timings["fusion_s"] > 0
    assert len(result.views) == 42 and all(v.seen_texels > 0 for v in result.views)


def _truth_json():
    import json

    return json.loads((ROOT / "sample_scenes" / "facade" / "truth.json").read_text())


def test_component_statistics_match_the_truth(inspected, truth):
    """Area, mean, min, max per component within 0.1 C: against truth.json where the survey saw
    (almost) all of the component, and against the analytic truth of the same texels elsewhere
    (nobody can measure the back half of the ground)."""
    found, comps, result = inspected
    truth_json = _truth_json()["components"]
    from thermal_twin.thermal_addon.inspection.statistics import interior_mask

    t_true = truth["truth"].reshape(-1)[result.covered]
    counts = result.fusion.result("median").count
    interior = interior_mask(result.positions, result.component, found.boundary_margin_m)
    interior &= counts >= found.extremes_min_views  # min/max come from cross-checked texels (statistics.py)
    assert {c.name for c in comps} == set(truth_json)
    for c in comps:
        st = found.statistics[c.name]
        tj = truth_json[c.name]
        assert st["area_m2"] == pytest.approx(tj["area_m2"], rel=0.01), c.name
        seen = (result.component == c.id) & np.isfinite(found.temperature)
        core = seen & interior
        true_mean = np.average(t_true[seen], weights=found.area[seen])
        assert abs(st["mean_c"] - true_mean) <= 0.1, c.name
        assert abs(st["min_c"] - t_true[core].min()) <= 0.1, c.name
        assert abs(st["max_c"] - t_true[core].max()) <= 0.1, c.name
        if st["observed_fraction"] >= 0.98:
            for key in ("mean_c", "min_c", "max_c"):
                assert abs(st[key] - tj[key]) <= 0.1, (c.name, key, st[key], tj[key])


def test_anomalies_are_where_the_truth_puts_them(inspected):
    import bpy

    found, _, _ = inspected
    truth_anomalies = _truth_json()["anomalies"]
    wall = [a for a in found.anomalies if a.component == "wall"]
    assert len(wall) == 3, [a.name for a in found.anomalies]
    for name, ta in truth_anomalies.items():
        a = min(wall, key=lambda f: np.linalg.norm(np.array(f.centroid) - ta["centroid"]))
        assert np.linalg.norm(np.array(a.centroid) - ta["centroid"]) <= 0.3, name
        assert a.area_m2 == pytest.approx(ta["area_m2"], rel=0.15), name
        assert a.kind == ta["kind"], name
    # the scene lists them, each with a named marker at its centroid
    items = bpy.context.scene.thermal.anomalies
    assert len(items) == len(found.anomalies)
    for item in items:
        assert item.marker is not None and item.marker.name.startswith(item.name)
        assert np.allclose(item.marker.location, item.centroid)


def test_point_profile_gives_the_reflection_away(noisy, inspected):
    """At the centre of the reflection in IMG_0003, that view reads far above the views that have
    no reflection (IMG_0010's reflection nearby shows too)."""
    import bpy

    from thermal_twin.thermal_addon.scene.point_profile import profile_at

    scene_data, _, _ = noisy
    point, amplitude, _ = facade.REFLECTION_VIEWS[3][0]
    bpy.context.scene.thermal.max_incidence_deg = 75.0
    entries = profile_at(bpy.context.scene, scene_data.target, point, unit="raw")
    used = {e.view: e.value * facade.SLOPE + facade.INTERCEPT for e in entries if e.used}
    glint = {f"Projector IMG_{k:04d}_T" for k in facade.REFLECTION_VIEWS}
    others = [v for k, v in used.items() if k not in glint]
    assert len(others) >= 5
    assert used["Projector IMG_0003_T"] - np.median(others) > 0.5 * amplitude
    assert np.ptp(others) < 0.5  # views without a reflection agree (noise 0.05 C)
    assert all(e.reason for e in entries if not e.used)
    assert "Thermal Point Profile" in bpy.data.images
