"""harmonise = "shading": each view's offset varying across its frame, estimated against the other
views and predicted for a held-out view from its neighbours in capture time (shading.py)."""

import numpy as np
import pytest

from thermal_twin.thermal_addon.radiometry.offsets import fuse, predicted_offset, view_offsets
from thermal_twin.thermal_addon.radiometry.shading import (
    WARM_PASSES,
    fill_shading,
    shaded,
    shading_at,
    shading_basis,
    shading_image,
    view_shading,
)

WIDTH, HEIGHT = 64, 48


def _survey(seed=5, n_views=14):
    """A flat site on a 90 x 40 grid flown by two lines of nadir views (the second turned by 180
    degrees), 3 s apart; each view reads the truth plus its offset plus its shading (drifting
    linearly in time, with a reset half-way) plus 0.05 C of noise."""
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(90.0), np.arange(40.0))
    positions = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    truth = rng.uniform(10, 20, len(positions))
    seconds = 3.0 * np.arange(n_views)
    half = n_views // 2
    shading = np.zeros((n_views, 5))
    for k in range(n_views):
        age = k % half  # shots since the last shutter correction
        shading[k] = [0.1 + 0.03 * age, 0.5 + 0.05 * age, 0.2, -0.1, 0.3 - 0.02 * age]
    offsets = np.where(np.arange(n_views) < half, -0.2 * np.arange(n_views), 1.0 - 0.15 * (np.arange(n_views) - half))
    samples, bases = [], []
    for k in range(n_views):
        line = k // half
        cx = 20.0 + 50.0 * (k % half) / (half - 1)
        cy = 14.0 + 12.0 * line
        sign = 1.0 if line == 0 else -1.0  # the second line flies back: its frame is turned round
        u = sign * (positions[:, 0] - cx) / 20.0
        v = sign * (positions[:, 1] - cy) / 15.0
        inside = (np.abs(u) < 1) & (np.abs(v) < 1)
        idx = np.flatnonzero(inside)
        xy = np.column_stack([(u[idx] + 1) / 2 * WIDTH, (v[idx] + 1) / 2 * HEIGHT])
        basis = shading_basis(xy, WIDTH, HEIGHT)
        value = truth[idx] + offsets[k] + basis @ shading[k] + rng.normal(0, 0.05, idx.size)
        samples.append((idx, value.astype(np.float32), np.ones(idx.size, np.float32), np.ones(idx.size, np.float32)))
        bases.append(basis)
    return positions, truth, seconds, offsets, shading, samples, bases


def _minus_site_quadratic(d, positions):
    """d less its least-squares quadratic across the site (what the views cannot tell)."""
    x, y = positions[:, 0] / 90.0, positions[:, 1] / 40.0
    design = np.column_stack([np.ones_like(x), x, y, x * x, x * y, y * y])
    return d - design @ np.linalg.lstsq(design, d, rcond=None)[0]


def test_shading_terms_and_image():
    basis = shading_basis(np.array([[0.0, 0.0], [64.0, 48.0], [32.0, 24.0]]), WIDTH, HEIGHT)
    assert basis.tolist() == [[-1, -1, 1, 1, 1], [1, 1, 1, 1, 1], [0, 0, 0, 0, 0]]
    image = shading_image([1.0, 0, 0, 0, 0], WIDTH, HEIGHT)  # u at the pixel centres
    assert image.shape == (HEIGHT, WIDTH)
    assert image[0, 0] == pytest.approx(0.5 / WIDTH * 2 - 1) and image[0, -1] == pytest.approx(1 - 1 / WIDTH)


def test_the_shaded_twin_is_the_truth_where_the_offsets_alone_leave_seams():
    positions, truth, seconds, offsets, shading, samples, bases = _survey()
    n = len(positions)
    off, found = view_shading(samples, bases, positions)
    assert np.isfinite(off).all() and np.isfinite(found).all()
    twin = fuse(shaded(samples, bases, found), off, n, ("mean",)).result("mean", 1).value
    plain = fuse(samples, view_offsets(samples, n), n, ("mean",)).result("mean", 1).value
    seen = np.isfinite(twin)
    err = _minus_site_quadratic((twin - truth)[seen], positions[seen])
    err_plain = _minus_site_quadratic((plain - truth)[seen], positions[seen])
    assert np.sqrt(np.mean(err ** 2)) < 0.05  # the noise of a mean of a few views
    assert np.sqrt(np.mean(err_plain ** 2)) > 3 * np.sqrt(np.mean(err ** 2))  # seams of 0.16 C against 0.04
    # (the coefficients themselves are not compared: a quadratic across the site moves every
    # view's terms by what that view sees of it, differently per view and flight line)


def test_a_held_out_views_shading_is_predicted_from_its_neighbours():
    positions, truth, seconds, offsets, shading, samples, bases = _survey()
    n = len(positions)
    k = 3  # inside the first line's ramp
    keep = [j for j in range(len(samples)) if j != k]
    others, other_bases = [samples[j] for j in keep], [bases[j] for j in keep]
    off, found = view_shading(others, other_bases, positions)
    twin = fuse(shaded(others, other_bases, found), off, n, ("mean",)).result("mean", 1).value
    idx, value = samples[k][0], samples[k][1].astype(np.float64)
    p = predicted_offset(off, seconds[keep], seconds[k])
    c = shading_at(found, seconds[keep], seconds[k])
    with_shading = value - p - bases[k] @ c - twin[idx]
    plain_twin = fuse(others, view_offsets(others, n), n, ("mean",)).result("mean", 1).value
    offset_only = value - predicted_offset(view_offsets(others, n), seconds[keep], seconds[k]) - plain_twin[idx]
    ok = np.isfinite(with_shading) & np.isfinite(offset_only)
    mae = np.mean(np.abs(with_shading[ok] - np.median(with_shading[ok])))
    assert mae < 0.1  # the noise, twice: 0.05 C in the view, less in the twin
    assert np.mean(np.abs(offset_only[ok] - np.median(offset_only[ok]))) > 3 * mae


def test_fill_and_predict_shading_in_capture_time():
    shading = np.array([[0.0, 1, 0, 0, 0], [np.nan] * 5, [2.0, 3, 0, 0, 0], [4.0, 5, 0, 0, 0]])
    seconds = np.array([0.0, 3.0, 6.0, 9.0])
    filled = fill_shading(shading, seconds)
    assert filled[1].tolist() == pytest.approx([1.0, 2.0, 0, 0, 0])  # half way between its neighbours
    assert np.array_equal(filled[[0, 2, 3]], shading[[0, 2, 3]])
    assert shading_at(shading, seconds, 100.0).tolist() == [4.0, 5.0, 0, 0, 0]  # held, not extrapolated
    assert shading_at(np.full((2, 5), np.nan), seconds[:2], 1.0).tolist() == [0.0] * 5


def test_a_held_out_fit_started_from_the_fit_of_all_views_predicts_as_well():
    """validate starts each held-out view's shading passes from the fit of all views (less that
    view) and runs WARM_PASSES of them, instead of up to 8 from no shading. The passes do not
    reach one fixed point from both starts (they creep along what the views cannot tell), so the
    twins differ by a few hundredths; judged by the truth, the held-out view's residual is as
    small from either (here 0.0442 to 0.0480 C warm against 0.0444 to 0.0481 C cold, five views)."""
    positions, truth, seconds, offsets, shading, samples, bases = _survey()
    n = len(positions)
    all_offsets, all_shading = view_shading(samples, bases, positions)
    for k in (1, 3, 5, 9, 12):
        keep = [j for j in range(len(samples)) if j != k]
        others, other_bases = [samples[j] for j in keep], [bases[j] for j in keep]
        error = []
        for start in (None, (all_offsets[keep], all_shading[keep])):
            # from the start, validate's WARM_PASSES passes (from no shading, up to 8)
            off, found = (view_shading(others, other_bases, positions) if start is None else
                          view_shading(others, other_bases, positions, passes=WARM_PASSES, start=start))
            twin = fuse(shaded(others, other_bases, found), off, n, ("mean",)).result("mean", 1).value
            idx, value = samples[k][0], samples[k][1].astype(np.float64)
            residual = (value - predicted_offset(off, seconds[keep], seconds[k])
                        - bases[k] @ shading_at(found, seconds[keep], seconds[k]) - twin[idx])
            error.append(np.mean(np.abs(residual[np.isfinite(residual)])))
        cold, warm = error
        assert warm < 0.1 and warm <= cold + 0.002, (k, cold, warm)  # the noise (0.05 C), twice at most


def test_a_twin_fused_only_where_a_view_looks_is_the_whole_twin_there():
    """validate fuses each held-out twin only at the texels the held-out view sees (texels=): the
    same estimates (they come from the fit's samples, not the fused ones) and, at those texels,
    the same values as the fusion of every texel."""
    from thermal_twin.thermal_addon.radiometry.harmonise import harmonise_samples

    positions, truth, seconds, offsets, shading, samples, bases = _survey()
    wanted = np.unique(samples[3][0])[::3]  # a third of one view's texels
    whole = harmonise_samples("shading", samples, positions, ("median",), seconds, bases)
    part = harmonise_samples("shading", samples, positions, ("median",), seconds, bases, texels=wanted)
    assert np.array_equal(whole.offsets, part.offsets) and np.array_equal(whole.shading, part.shading)
    assert part.fusion.n == len(wanted)
    np.testing.assert_allclose(part.fusion.result("median", 1).value, whole.fusion.result("median", 1).value[wanted],
                               rtol=0, atol=1e-6)


def test_the_fit_takes_whole_texels_and_tells_the_same_twin():
    """Beyond FIT_SAMPLES_PER_VIEW a view, the offsets and shading are fitted from a fixed subset
    of whole texels (every view's sample of a kept texel is kept, the same texels in every run),
    and the fused twin is as close to the truth as from all samples: here a third of them, 0.0414
    C against 0.0416 C (the noise of a mean of a few views), beyond what the views cannot tell."""
    from thermal_twin.thermal_addon.radiometry.harmonise import fit_samples, harmonise_samples

    positions, truth, seconds, offsets, shading, samples, bases = _survey()
    total = sum(len(s[0]) for s in samples)
    per_view = total // (3 * len(samples))
    fit = fit_samples(samples, positions, bases, per_view=per_view)
    again = fit_samples(samples, positions, bases, per_view=per_view)
    kept = sum(len(s[0]) for s in fit.samples)
    assert 0.25 * total < kept < 0.42 * total
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(fit.samples, again.samples))
    # whole texels: a kept texel keeps every view's sample of it (indices renumbered to the subset)
    seen_by = np.bincount(np.concatenate([s[0] for s in samples]), minlength=len(positions))
    kept_by = np.bincount(np.concatenate([s[0] for s in fit.samples]), minlength=len(fit.positions))
    index_of = {tuple(p): i for i, p in enumerate(positions)}  # the grid's points are distinct
    original = np.array([index_of[tuple(p)] for p in fit.positions])
    assert np.array_equal(kept_by, seen_by[original])
    for s, b, full, full_b in zip(fit.samples, fit.bases, samples, bases):  # each sample with its own basis
        at = np.searchsorted(full[0], original[s[0]])
        assert np.array_equal(full[1][at], s[1]) and np.array_equal(full_b[at], b)

    errors = []
    for done in (harmonise_samples("shading", samples, positions, ("mean",), seconds, bases, fit=fit),
                 harmonise_samples("shading", samples, positions, ("mean",), seconds, bases,
                                   fit=fit_samples(samples, positions, bases, per_view=total))):
        twin = done.fusion.result("mean", 1).value
        seen = np.isfinite(twin)
        errors.append(np.sqrt(np.mean(_minus_site_quadratic((twin - truth)[seen], positions[seen]) ** 2)))
    cut, whole = errors
    assert whole < 0.05 and cut < 0.05 and cut < whole + 0.005, errors


def test_a_view_the_subset_leaves_few_samples_is_told_as_from_all():
    """A view that overlaps the others little (a flight's last frame, here one that sees 450 of
    the site's texels against the others' 1,200) keeps only its share of the fit's subset (under
    120 samples here), and what the fit takes off its samples (its offset and shading) is within
    0.02 C of the fit of every sample (0.011 C here). (Keeping all of such a view's texels for
    every view instead was tried: the subset is then denser there, which pulls the other views'
    shading towards that corner, and the edge view's correction moved by 0.17 C.)"""
    from thermal_twin.thermal_addon.radiometry.harmonise import fit_samples, harmonise_samples

    positions, truth, seconds, offsets, shading, samples, bases = _survey()
    rng = np.random.default_rng(9)
    edge = np.flatnonzero((positions[:, 0] >= 75) & (positions[:, 1] < 30))
    value = truth[edge] + 0.7 + rng.normal(0, 0.05, edge.size)  # offset 0.7 C, no shading
    samples = samples + [(edge, value.astype(np.float32), np.ones(edge.size, np.float32),
                          np.ones(edge.size, np.float32))]
    xy = np.column_stack([(positions[edge, 0] - 75) / 15 * WIDTH, positions[edge, 1] / 30 * HEIGHT])
    bases = bases + [shading_basis(xy, WIDTH, HEIGHT)]
    seconds = np.r_[seconds, seconds[-1] + 3.0]
    fit = fit_samples(samples, positions, bases, per_view=300)  # about a quarter of every view's samples
    assert edge.size == 450 and 100 <= len(fit.samples[-1][0]) < 200

    def edge_correction(fit):  # what the fit takes off the edge view's samples: its offset and shading
        done = harmonise_samples("shading", samples, positions, ("mean",), seconds, bases, fit=fit)
        return done.offsets[-1] + bases[-1] @ done.shading[-1]

    whole = edge_correction(fit_samples(samples, positions, bases, per_view=10 ** 9))
    assert np.mean(np.abs(edge_correction(fit) - whole)) < 0.02
