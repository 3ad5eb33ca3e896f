"""Active thermography processing (thermal_addon/sequences/thermography.py) against analytic truth, without
Blender: the TSR peak time over the whole record, lock-in phase against the 1D thermal wave, the
defect regions across a UV seam and against a chosen sound area."""

import cmath
import math

import numpy as np
import pytest

from sample_scenes.plate import generate as plate
from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.sequences.thermography import Stream, find_defects, lockin_design

DEPTHS = (0.0006, 0.0010, 0.0015, 0.0020)  # the plate's delaminations, m


def _exact_peak_time(depth: float) -> float:
    """When d2 log dT / d (log t)^2 of the noise-free 1D curve peaks (dense finite differences)."""
    t = np.geomspace(0.005, 100.0, 20000)
    x, y = np.log(t), np.log(plate.rise(t, np.full_like(t, depth)))
    return float(t[np.argmax(np.gradient(np.gradient(y, x), x))])


def _flash_maps(seconds: float, per_depth: int = 200):
    """TSR maps of texels over each depth (and sound ones) recorded `seconds` after the flash at
    the plate's rate and noise, fed to the stream in blocks of 37 frames."""
    rng = np.random.default_rng(5)
    t = np.arange(1, int(seconds * plate.RATE_HZ) + 1) / plate.RATE_HZ
    depth = np.repeat(list(DEPTHS) + [np.inf], per_depth)
    rise = plate.rise(t[:, None], depth[None]) + rng.normal(0, plate.NOISE_C, (len(t), len(depth)))
    stream = Stream(t, ["tsr"], 5)
    for start in range(0, len(t), 37):
        rows = np.arange(start, min(start + 37, len(t)))
        stream.add(rows, rise[rows])
    maps = stream.maps(plate.rise(t, np.inf))
    return {k: v.reshape(len(DEPTHS) + 1, per_depth) for k, v in maps.items()}


def test_tsr_peak_time_over_the_whole_record_orders_the_depths():
    """12 s after the flash (the plate's record): the peak time of each depth is inside the record,
    in depth order, within 40 % of the exact curve's (0.29, 0.80, 1.79, 3.18 s: 0.318 L^2 / alpha;
    an order-5 fit is biased by that much at either end), and never flagged at the record's end."""
    maps = _flash_maps(12.0)
    times = [float(np.median(maps["tsr_d2_time_s"][k])) for k in range(len(DEPTHS))]
    exact = [_exact_peak_time(d) for d in DEPTHS]
    assert times == sorted(times)
    for got, want in zip(times, exact):
        assert abs(got - want) <= 0.4 * want, (times, exact)
    assert float(np.mean(maps["tsr_d2_at_end"][: len(DEPTHS)])) < 0.05


def test_a_defect_deeper_than_the_record_is_flagged_not_read_off_a_window_edge():
    """A 2.5 s record: the 2.0 mm delamination peaks at 3.18 s, after the record ends. Its d2 is
    still rising at the last frame: flagged at the end (time = the last frame), where a search
    window short of the end would give a time inside the record as if it were the peak. The
    0.6 mm one (0.29 s) is not flagged."""
    maps = _flash_maps(2.5)
    deepest, shallow = maps["tsr_d2_at_end"][3], maps["tsr_d2_at_end"][0]
    assert float(np.mean(deepest)) > 0.9 and float(np.mean(shallow)) < 0.05
    assert float(np.median(maps["tsr_d2_time_s"][3])) == pytest.approx(62 / plate.RATE_HZ, abs=1e-9)  # the last frame


def _surface_phase_lag(depth: float, mu: float) -> float:
    """Phase lag (rad) of the surface temperature behind a heating q cos(w t) over a layer of
    thickness `depth` on an adiabatic delamination: T^ ~ coth((1 + i) L / mu) / (1 + i); a
    semi-infinite body lags by pi / 4."""
    if math.isinf(depth):
        return math.pi / 4
    sigma = (1 + 1j) / mu
    return -cmath.phase(1 / cmath.tanh(sigma * depth) / (1 + 1j))


def test_lockin_phase_follows_the_thermal_wave_and_orders_the_depths():
    """A modulated plate (0.1 Hz: diffusion length mu = sqrt(2 alpha / omega) = 1.13 mm) with
    delaminations 0.3 to 1.5 mm deep: the surface's response at the modulation frequency on top of
    the mean heating's sqrt(t) rise, with the plate's noise. The lock-in phase lag of each depth is
    the analytic one within 0.01 rad, and the lags order the depths (shallower lags more)."""
    f, rate, seconds = 0.1, 10.0, 100.0
    omega = 2 * math.pi * f
    mu = math.sqrt(2 * plate.ALPHA / omega)
    depths = [0.0003, 0.0006, 0.0010, 0.0015, math.inf]
    t = np.arange(1, int(seconds * rate) + 1) / rate
    rng = np.random.default_rng(7)
    per = 100
    lags, amplitudes = [], []
    for depth in depths:
        sigma = (1 + 1j) / mu
        response = (1 / cmath.tanh(sigma * depth) if math.isfinite(depth) else 1.0) / (1 + 1j)
        periodic = abs(response) * np.cos(omega * t - _surface_phase_lag(depth, mu))
        lags.append(_surface_phase_lag(depth, mu))
        amplitudes.append(abs(response))
        block = 2.0 * np.sqrt(t)[:, None] + 0.5 * periodic[:, None] + rng.normal(0, plate.NOISE_C, (len(t), per))
        if depth == depths[0]:
            rise = block
        else:
            rise = np.hstack([rise, block])
    stream = Stream(t, ["lockin"], 5, modulation_hz=f)
    stream.add(np.arange(len(t)), rise)
    maps = stream.maps(np.zeros(len(t)))
    phase = maps["lockin_phase"].reshape(len(depths), per)
    amplitude = maps["lockin_amplitude"].reshape(len(depths), per)
    got = np.median(phase, axis=1)
    assert np.all(np.abs(got - lags) < 0.01), (got, lags)  # here 0.002 to 0.008 rad
    assert list(np.argsort(-got)) == list(range(len(depths)))  # the lag falls with the depth
    assert np.allclose(np.median(amplitude, axis=1), 0.5 * np.array(amplitudes), rtol=0.02)


def test_lockin_needs_two_periods():
    with pytest.raises(InputError, match="two periods"):
        lockin_design(np.arange(1, 30) / 10.0, 0.1)


def _strip_texture(resolution=32):
    """A strip of the surface 0 <= x < 2.4 m (y = 0, 0 <= z < 0.8 m) cut by a UV seam at x = 1.2:
    its two halves are two charts at opposite sides of the texture. (covered, positions, area)."""
    covered, positions = [], []
    spacing = 0.1
    for half, col0 in ((0, 1), (1, 18)):
        for j in range(12):
            for i in range(8):
                covered.append((2 + i) * resolution + col0 + j)
                positions.append((half * 1.2 + (j + 0.5) * spacing, 0.0, (i + 0.5) * spacing))
    return np.array(covered), np.array(positions), np.full(len(covered), spacing * spacing)


def test_a_defect_across_a_uv_seam_is_one_region():
    """A disc of radius 0.25 m at the seam (x = 1.2 m): two regions in the texture, one on the part,
    with every texel of the disc and its true centroid."""
    covered, positions, area = _strip_texture()
    rng = np.random.default_rng(3)
    values = rng.normal(0.0, 1.0, len(covered))
    disc = np.hypot(positions[:, 0] - 1.2, positions[:, 2] - 0.4) < 0.25
    values[disc] += 40.0
    found = find_defects(values, covered, 32, positions, area, 6.0, 0.0)
    assert len(found) == 1
    assert found[0]["texels"] == int(disc.sum())
    assert np.allclose(found[0]["centroid"], positions[disc].mean(axis=0), atol=1e-9)


def test_the_sound_area_sets_the_reference():
    """A warm band covers 60 % of the strip: against the map's own median the band is the norm and
    the sound rest is flagged 'below'; against a sound area chosen in the rest, the band is the one
    region above, with its true area."""
    covered, positions, area = _strip_texture()
    rng = np.random.default_rng(4)
    values = rng.normal(0.0, 1.0, len(covered))
    band = positions[:, 0] > 0.96
    values[band] += 30.0
    own = find_defects(values, covered, 32, positions, area, 6.0, 0.0)
    assert [d["sign"] for d in own] == ["below"]
    sound = positions[:, 0] < 0.9
    chosen = find_defects(values, covered, 32, positions, area, 6.0, 0.0, sound=sound)
    assert [d["sign"] for d in chosen] == ["above"]
    assert chosen[0]["area_m2"] == pytest.approx(float(area[band].sum()), rel=1e-12)
    with pytest.raises(InputError, match="sound_area"):
        find_defects(values, covered, 32, positions, area, 6.0, 0.0, sound=np.zeros(len(covered), bool))


def test_ppt_streamed_in_blocks_is_numpys_fft_at_the_bins():
    """PPT phase and amplitude, fed in blocks of frames, against numpy.fft.rfft of the whole record."""
    rng = np.random.default_rng(9)
    t = np.arange(1, 201) / 25.0
    rise = plate.rise(t[:, None], np.array([0.0006, 0.0015, np.inf])[None]) + rng.normal(0, 0.02, (200, 3))
    stream = Stream(t, ["ppt"], 5, [0.17, 0.5])
    for start in range(0, 200, 64):
        rows = np.arange(start, min(start + 64, 200))
        stream.add(rows, rise[rows])
    maps = stream.maps(np.zeros(200))
    spectrum = np.fft.rfft(rise, axis=0)
    bins = np.fft.rfftfreq(200, 1 / 25.0)
    for f in (0.17, 0.5):
        k = int(np.argmin(np.abs(bins - f)))
        assert np.allclose(maps[f"ppt_phase_{bins[k]:.3g}hz"], np.angle(spectrum[k]), atol=1e-9)
        assert np.allclose(maps[f"ppt_amplitude_{bins[k]:.3g}hz"], np.abs(spectrum[k]), rtol=1e-9)
