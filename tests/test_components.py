"""Components without Blender: voxel connectivity, area-weighted statistics, anomalies, the table."""

import numpy as np
import pytest

from sample_scenes import kit
from sample_scenes.facade import generate as facade
from thermal_twin.thermal_addon.bake.voxels import connected_cells, connected_components, near_other_label
from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.inspection.anomalies import find_anomalies
from thermal_twin.thermal_addon.inspection.components import Component, apply_settings, emissivity_per_texel
from thermal_twin.thermal_addon.inspection.statistics import (
    component_statistics,
    interior_mask,
    texel_area_m2,
    weighted_percentiles,
)
from thermal_twin.thermal_addon.radiometry.probe_fit import apparent_from_object, correct_per_texel, emissivity_correct


def test_connected_components_match_scipy():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as scipy_cc

    rng = np.random.default_rng(3)
    for n, m in ((1, 0), (50, 20), (2000, 1500), (5000, 9000)):
        a, b = rng.integers(0, n, m), rng.integers(0, n, m)
        ours = connected_components(n, a, b)
        k, theirs = scipy_cc(coo_matrix((np.ones(m), (a, b)), shape=(n, n)), directed=False)
        assert ours.max() + 1 == k
        # same partition: a bijection between the two labelings
        pairs = set(zip(ours.tolist(), theirs.tolist()))
        assert len(pairs) == k


def test_a_long_chain_is_one_component():
    n = 100000
    labels = connected_components(n, np.arange(n - 1), np.arange(1, n))
    assert np.all(labels == 0)


def test_connected_cells_joins_across_a_gap_smaller_than_a_cell_only():
    x = np.r_[np.arange(0, 1, 0.01), np.arange(1.015, 2, 0.01), np.arange(2.2, 3, 0.01)]
    pts = np.c_[x, np.zeros_like(x), np.zeros_like(x)]
    labels = connected_cells(pts, 0.02)
    assert len(np.unique(labels)) == 2  # the 1.5 cm gap is bridged, the 20 cm gap is not
    assert labels[0] == labels[150] != labels[-1]


def test_near_other_label_flags_the_band_along_a_boundary():
    g = np.arange(-0.5, 0.5, 0.005) + 0.0025
    x, y = np.meshgrid(g, g)
    pts = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    labels = (pts[:, 0] > 0).astype(int) + 1
    size = 0.03
    flagged = near_other_label(pts, labels, size)
    d = np.abs(pts[:, 0])
    assert flagged[d < size].all()  # everything closer than one cell
    assert not flagged[d > 2 * np.sqrt(3) * size].any()  # nothing beyond the 27-cell neighbourhood
    assert np.array_equal(interior_mask(pts, labels, 0.0), np.ones(len(pts), bool))


def test_near_other_label_compiled_is_the_definition():
    """The compiled merge (kernels.near_other_cells) flags what the definition does, checked by brute
    force on random clouds of several labels and cell sizes: every sample whose own or neighbouring
    cell (the same floor(x / size) cells, by integer arithmetic) holds another label; and the numpy
    passes flag the same."""
    from thermal_twin.thermal_addon.base.compiled import compiled_kernels

    assert compiled_kernels() is not None  # numba runs on this machine: the compiled path is under test
    rng = np.random.default_rng(3)
    for trial in range(6):
        n = int(rng.integers(200, 1500))
        pts = rng.uniform(-2, 2, (n, 3)) * rng.uniform(0.1, 10)
        # components as slabs along a random direction, a few samples of another label strewn in
        direction = rng.normal(size=3)
        along = pts @ (direction / np.linalg.norm(direction))
        labels = np.digitize(along, np.quantile(along, np.sort(rng.uniform(0, 1, int(rng.integers(1, 5))))))
        stray = rng.random(n) < 0.02
        labels[stray] = rng.integers(0, 6, stray.sum())
        size = float(rng.uniform(0.02, 0.08)) * np.ptp(pts)
        ijk = np.floor(pts / size).astype(np.int64)
        near = np.all(np.abs(ijk[:, None, :] - ijk[None, :, :]) <= 1, axis=2)
        truth = np.any(near & (labels[:, None] != labels[None, :]), axis=1)
        got = near_other_label(pts, labels, size)
        assert np.array_equal(got, truth), trial
        assert np.array_equal(near_other_label(pts, labels, size, compiled=False), truth), trial
        assert 0 < truth.sum() < n  # the trial tells flagged from not
    # tens of thousands of cells: the merge runs in blocks, each starting its merges mid-way
    pts = rng.uniform(0, 1, (60_000, 3))
    labels = (pts[:, 0] > 0.5).astype(np.int64) + 2 * (rng.random(len(pts)) < 0.01)
    got = near_other_label(pts, labels, 0.02)
    assert np.array_equal(got, near_other_label(pts, labels, 0.02, compiled=False))
    assert 0.01 < got.mean() < 0.9


def _plane_texels(res, size_m):
    """A square of size_m mapped onto the whole texture: analytic texel area (size/res)^2."""
    j, i = np.meshgrid(np.arange(res), np.arange(res))
    covered = (i * res + j).ravel()
    pos = np.c_[(j.ravel() + 0.5) / res * size_m, np.zeros(res * res), (i.ravel() + 0.5) / res * size_m]
    return covered, pos


def test_texel_area_is_the_true_surface_area():
    covered, pos = _plane_texels(64, 2.0)
    area = texel_area_m2(64, covered, pos)
    assert np.allclose(area, (2.0 / 64) ** 2)
    assert area.sum() == pytest.approx(4.0)
    # a non-uniform mapping (x stretched): area follows the surface, not the texel count
    pos2 = pos.copy()
    pos2[:, 0] = pos[:, 0] ** 2
    assert texel_area_m2(64, covered, pos2).sum() == pytest.approx(8.0, rel=2e-3)


def test_texel_area_compiled_is_the_numpy_passes():
    """The compiled loop over the covered texels (kernels.texel_areas) and the numpy passes over
    the texture give the same areas on charts with holes, seams (a jump in position from one texel
    to the next) and creases, and the same analytic area on a curved sheet."""
    from thermal_twin.thermal_addon.base.compiled import compiled_kernels

    assert compiled_kernels() is not None
    rng = np.random.default_rng(9)
    res = 96
    j, i = np.meshgrid(np.arange(res), np.arange(res))
    u, v = (j.ravel() + 0.5) / res, (i.ravel() + 0.5) / res
    # a cylinder's quarter (radius 1.5, height 2): its area is 1.5 x pi/2 x 2
    pos = np.c_[1.5 * np.cos(u * np.pi / 2), 1.5 * np.sin(u * np.pi / 2), 2.0 * v]
    every = np.arange(res * res)
    for compiled in (True, False):
        assert texel_area_m2(res, every, pos, compiled).sum() == pytest.approx(1.5 * np.pi, rel=1e-3)
    for trial in range(4):
        keep = np.sort(rng.choice(res * res, int(rng.uniform(0.3, 0.9) * res * res), replace=False))
        charts = pos[keep] + np.where((u[keep] > rng.uniform(0.2, 0.8))[:, None], [[5.0, 0.0, 0.0]], 0.0)  # a seam
        charts[:, 2] += np.where(v[keep] > 0.5, 3 * (v[keep] - 0.5), 0.0)  # a crease
        a = texel_area_m2(res, keep, charts, compiled=True)
        b = texel_area_m2(res, keep, charts, compiled=False)
        assert np.allclose(a, b, rtol=1e-12, atol=0), trial


def test_statistics_are_area_weighted():
    rng = np.random.default_rng(0)
    t = rng.normal(10, 2, 4000)
    area = rng.uniform(0.5, 1.5, 4000)
    ids = np.ones(4000, int)
    ids[:1000] = 2
    comps = [Component(1, "wall"), Component(2, "roof")]
    stats = component_statistics(ids, t, area, np.full(4000, 3.0), comps)
    m = ids == 1
    assert stats["wall"]["mean_c"] == pytest.approx(np.average(t[m], weights=area[m]))
    assert stats["wall"]["area_m2"] == pytest.approx(area[m].sum())
    assert stats["wall"]["std_c"] == pytest.approx(np.sqrt(np.cov(t[m], aweights=area[m], ddof=0)))
    assert sum(stats["roof"]["histogram"]["area_m2"]) == pytest.approx(area[~m].sum())
    assert stats["roof"]["min_c"] == t[~m].min() and stats["roof"]["max_c"] == t[~m].max()
    # equal weights: numpy's inverted-CDF percentile
    p = weighted_percentiles(t, np.ones_like(t), [5, 50, 95])
    assert p == pytest.approx(np.percentile(t, [5, 50, 95], method="inverted_cdf"))
    # unseen texels count in the area, not in the values
    roof = np.flatnonzero(ids == 2)
    t2 = t.copy()
    t2[roof[:500]] = np.nan
    s2 = component_statistics(ids, t2, area, np.ones(4000), comps)["roof"]
    assert s2["observed_fraction"] == pytest.approx(area[roof[500:]].sum() / area[roof].sum())
    assert s2["area_m2"] == pytest.approx(area[roof].sum())


def _wall_samples(step=0.01):
    """Texel-like samples of the facade wall (its openings cut out) with the generator's field."""
    xs = np.arange(step / 2, facade.WALL_W, step)
    zs = np.arange(step / 2, facade.WALL_H, step)
    x, z = np.meshgrid(xs, zs)
    cells = kit.wall_cells(facade.WALL_W, facade.WALL_H,
                           list(facade.WINDOWS.values()) + [facade.DOOR, facade.BALCONY[:4]])
    on = kit.quad("w", "wall", (0, 0, 0), (facade.WALL_W, 0, 0), (0, 0, facade.WALL_H), cells).inside(
        x / facade.WALL_W, z / facade.WALL_H)
    x, z = x[on], z[on]
    t = 15.0 + sum(facade.wall_terms(x, z).values())
    return np.c_[x, np.zeros_like(x), z], t, np.full(len(x), step * step)


def test_anomalies_of_the_facade_wall_field_match_the_truth():
    """The generator's own wall field (bridge + leak + damp, summed as the camera sees them): the
    bridge and the leak touch above threshold and must still come out as two anomalies."""
    import json

    from conftest import ROOT

    truth = json.loads((ROOT / "sample_scenes" / "facade" / "truth.json").read_text())["anomalies"]
    pos, t, area = _wall_samples()
    wall = Component(1, "wall", warm_delta_c=facade.ANOMALY_THRESHOLD_C, cold_delta_c=facade.ANOMALY_THRESHOLD_C)
    found = find_anomalies(pos, np.ones(len(t), int), t, area, [wall], min_area_m2=0.05)
    assert len(found) == 3
    for a in truth.values():
        best = min(found, key=lambda f: np.linalg.norm(np.array(f.centroid) - a["centroid"]))
        assert best.kind == a["kind"]
        assert np.linalg.norm(np.array(best.centroid) - a["centroid"]) < 0.3
        assert best.area_m2 == pytest.approx(a["area_m2"], rel=0.15)
        # the truth peak is of each field alone; the camera sees the sum (the bridge adds 0.08 C at the leak)
        assert best.peak_delta_c == pytest.approx(a["peak_delta_c"], abs=0.1)


def test_the_split_between_spots_is_the_same_compiled_and_in_numpy(monkeypatch):
    """The facade wall's region of bridge and leak, split between its two spots: the compiled
    nearest-spot loop (kernels.nearest_set) and the numpy passes give every texel the same spot."""
    from thermal_twin.thermal_addon.base.compiled import compiled_kernels
    from thermal_twin.thermal_addon.inspection import anomalies

    assert compiled_kernels() is not None
    pos, t, area = _wall_samples()
    wall = Component(1, "wall", warm_delta_c=facade.ANOMALY_THRESHOLD_C, cold_delta_c=facade.ANOMALY_THRESHOLD_C)
    calls = []
    nearest = anomalies._nearest_spot
    monkeypatch.setattr(anomalies, "_nearest_spot", lambda *a: calls.append(len(a[0])) or nearest(*a))
    compiled = find_anomalies(pos, np.ones(len(t), int), t, area, [wall], min_area_m2=0.05)
    monkeypatch.setattr("thermal_twin.thermal_addon.base.compiled.compiled_kernels", lambda: None)
    plain = find_anomalies(pos, np.ones(len(t), int), t, area, [wall], min_area_m2=0.05)
    assert calls and min(calls) > 100 and [a.to_dict() for a in compiled] == [a.to_dict() for a in plain]


def test_absolute_limits_and_off():
    pos, t, area = _wall_samples(0.02)
    hot = Component(1, "wall", warm_above_c=18.0, cold_delta_c=None)
    found = find_anomalies(pos, np.ones(len(t), int), t, area, [hot], min_area_m2=0.0)
    assert found and all(a.kind == "warm" and a.peak_c > 18.0 for a in found)
    assert all(a.limit_c == 18.0 for a in found)
    off = Component(1, "wall", warm_delta_c=None, cold_delta_c=None)
    assert find_anomalies(pos, np.ones(len(t), int), t, area, [off]) == []


def test_component_settings_from_the_survey_tables():
    c = apply_settings(Component(3, "wall"), {"emissivity": 0.9}, {"wall": {"warm_delta_c": 1, "type": "wall"}})
    assert (c.emissivity, c.warm_delta_c, c.cold_delta_c, c.type) == (0.9, 1.0, 3.0, "wall")
    with pytest.raises(InputError, match="emissivity"):
        apply_settings(Component(1, "x"), {"emissivity": 1.5}, {})
    with pytest.raises(InputError, match="type must be one of"):
        apply_settings(Component(1, "x"), {}, {"x": {"type": "chimney"}})


def test_emissivity_per_texel_and_its_inverse():
    comps = [Component(1, "glass", emissivity=0.84, reflected_c=-5.0), Component(2, "brick", emissivity=0.93)]
    ids = np.array([0, 1, 2, 1])
    e, refl = emissivity_per_texel(ids, comps)
    assert e.tolist() == [1.0, 0.84, 0.93, 0.84]
    apparent = np.array([10.0, 10.0, 10.0, 20.0])
    out = correct_per_texel(apparent, e, refl)
    assert out[0] == 10.0 and out[2] == 10.0  # untagged: e = 1; brick: no reflected temperature known
    assert out[1] == pytest.approx(emissivity_correct(10.0, 0.84, -5.0))
    # apparent_from_object is the exact inverse (what the probe fit uses)
    t_obj = np.linspace(-20, 80, 11)
    assert np.allclose(emissivity_correct(apparent_from_object(t_obj, 0.84, 3.0), 0.84, 3.0), t_obj, atol=1e-9)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_nearest_spot_of_a_grid_search_is_brute_forces(seed, monkeypatch):
    """kernels.nearest_set searches grid cells outwards from each texel; on texel lattices (ties
    everywhere, a flat roof and a tilted one) between random spots, every texel gets brute force's
    spot, the first on a tie."""
    from thermal_twin.thermal_addon.base import compiled
    from thermal_twin.thermal_addon.inspection import anomalies

    assert compiled.compiled_kernels() is not None  # else both sides would be the numpy passes
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(160.0), np.arange(90.0)), -1).reshape(-1, 2) * 0.05
    for tilt in (0.0, rng.uniform(0.2, 2.0)):
        pts = np.column_stack([g, tilt * g[:, 0]])
        spots = np.full(len(pts), -1)
        for k, c in enumerate(rng.uniform(0, [8, 4.5], (int(rng.integers(2, 7)), 2))):
            spots[np.linalg.norm(g - c, axis=1) < rng.uniform(0.2, 1.0)] = k
        ids = np.unique(spots[spots >= 0])
        query = pts[rng.permutation(len(pts))[:5000]] + rng.normal(0, 0.01, (5000, 3)) * (seed == 3)
        grid = anomalies._nearest_spot(query, pts, spots, ids)
        monkeypatch.setattr(compiled, "compiled_kernels", lambda: None)
        brute = anomalies._nearest_spot(query, pts, spots, ids)
        monkeypatch.undo()
        assert len(ids) >= 2 and np.array_equal(grid, brute), (tilt, np.sum(grid != brute))
