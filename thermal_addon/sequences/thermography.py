"""Active thermography processing of texel-by-time stacks (vectorised over texels, float64).

- Cold-image subtraction: the rise dT = T - T_cold.
- TSR (thermographic signal reconstruction, Shepard): a polynomial of `order` in log t fitted to
  log dT per texel; its first and second derivatives in log-log are smooth, and a subsurface
  defect shows as a peak of the second derivative (a sound, semi-infinite laminate has a slope of
  -1/2 and a second derivative of 0), at a time that grows with the square of its depth.
- PPT (pulsed phase thermography, Maldague): the phase and amplitude of the FFT of dT at chosen
  frequencies (the nearest bins of the post-flash record).
- Contrast: dT of the texel minus the sound-area reference, on the TSR reconstruction (noise
  free); its peak and the time of the peak. Over a defect that conducts some heat the contrast
  peaks and falls; over an adiabatic one (a clean delamination, the 1D model of the plate sample)
  it grows to the end of the record, and the depth shows in the TSR peak time instead.
- Lock-in (periodic heating at a modulation frequency): the amplitude and phase of the response
  at that frequency. A thermal wave decays over the diffusion length mu = sqrt(2 alpha / omega)
  and lags by z / mu at depth z; a defect at depth L reflects it, which shifts the surface phase by
  arg coth((1 + i) L / mu): the phase orders depths below about 1.5 mu.

Every function takes dT as (texels, frames) and the times after the flash (frames,).
"""

from __future__ import annotations

import numpy as np

from ..base.errors import InputError

PROCESSES = ("tsr", "ppt", "contrast", "lockin")
MIN_RISE = 1e-3  # dT is clipped to this before its log (C): noise can take a late sound texel below 0
DEFAULT_TSR_ORDER = 5
EVAL_POINTS = 256  # the fitted curves are smooth: their peaks are looked for at this many frames, log-spaced
LOCKIN_TREND = 3  # the degree of the polynomial the lock-in fit takes the mean heating's rise with
TSR_EDGE = 0.1  # the detection map's d2 peak is looked for inside this fraction of log t from either end


def checked_processes(names, where: str, path=None) -> list:
    """The process names, each one of PROCESSES, at least one: else an InputError saying where."""
    names = list(names or [])
    bad = [p for p in names if p not in PROCESSES]
    if bad or not names:
        raise InputError(f"{where} takes {', '.join(PROCESSES)}, got {names}", path)
    return names


def post_flash(times: np.ndarray) -> np.ndarray:
    """Indices of the frames after the flash (t > 0)."""
    return np.flatnonzero(np.asarray(times) > 0)


class TSR:
    """The least-squares fit of every texel's log dT against log t, sharing one design matrix."""

    def __init__(self, times: np.ndarray, order: int = DEFAULT_TSR_ORDER):
        t = np.asarray(times, np.float64)
        if len(t) < order + 2:
            raise InputError(f"TSR of order {order} needs at least {order + 2} frames after the flash, got {len(t)}")
        self.order = order
        self.x = np.log(t)
        self.x0, self.span = self.x.mean(), max(np.ptp(self.x), 1e-12)  # centred and scaled: a well-posed fit
        self.design = np.vander((self.x - self.x0) / self.span, order + 1, increasing=True)
        self.solve = np.linalg.pinv(self.design)

    def fit(self, rise: np.ndarray) -> np.ndarray:
        """(texels, order + 1) coefficients in the scaled log t."""
        y = np.log(np.maximum(np.asarray(rise, np.float64), MIN_RISE))
        return y @ self.solve.T

    def curves(self, coefficients: np.ndarray, derivative: int = 0, rows=slice(None)) -> np.ndarray:
        """log dT (derivative 0), d log dT / d log t (1) or d2 log dT / d (log t)^2 (2) at the fitted
        frames (or those `rows` picks), (texels, frames)."""
        c = np.asarray(coefficients, np.float64)
        for _ in range(derivative):
            c = c[:, 1:] * np.arange(1, c.shape[1])[None] / self.span
        return c @ self.design[rows, :c.shape[1]].T

    def reconstructed(self, coefficients: np.ndarray, rows=slice(None)) -> np.ndarray:
        """dT of the fit, (texels, frames)."""
        return np.exp(self.curves(coefficients, 0, rows))


def ppt(rise: np.ndarray, times: np.ndarray, frequencies_hz) -> dict:
    """{f: (phase rad, amplitude, the bin's frequency)} per texel at the DFT bins nearest to the
    frequencies. The frames must be evenly spaced (the transform's premise): else an InputError.
    Only the chosen bins are computed (a matrix product with their complex exponentials): the same
    numbers as numpy's rfft at those bins, without the rest of the spectrum."""
    bins, basis = ppt_basis(times, frequencies_hz)
    spectrum = np.asarray(rise, np.float64) @ basis
    return {asked: (np.angle(spectrum[:, j]), np.abs(spectrum[:, j]), actual)
            for j, (actual, asked) in enumerate(bins)}


def contrast(reconstructed: np.ndarray, reference: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(peak contrast C, its time s) per texel: C(t) = dT(t) - dT_ref(t)."""
    c = np.asarray(reconstructed) - np.asarray(reference)[None]
    k = np.argmax(c, axis=1)
    return c[np.arange(len(c)), k], np.asarray(times)[k]


def process(rise: np.ndarray, times: np.ndarray, reference: np.ndarray, processes, order: int,
            frequencies_hz, modulation_hz=None) -> dict:
    """The maps (name -> (texels,) float64) of texels' post-flash rise (texels, frames) at once."""
    stream = Stream(times, processes, order, frequencies_hz, modulation_hz)
    stream.add(np.arange(len(times)), np.asarray(rise, np.float64).T)
    return stream.maps(reference)


class Stream:
    """The processing of a stack fed frame block by frame block: every process is a linear
    functional of the record (TSR: least squares of log dT; PPT: DFT bins; lock-in: least squares
    of a sinusoid), so each block adds its share and no texel's whole record is held at once.

    times: the post-flash times of the frames (add's `rows` index them)."""

    def __init__(self, times, processes, order: int, frequencies_hz=None, modulation_hz=None):
        self.times = np.asarray(times, np.float64)
        self.processes = list(processes)
        self.order = order
        self.tsr = TSR(self.times, order) if {"tsr", "contrast"} & set(self.processes) else None
        self.bins = []
        if "ppt" in self.processes:
            self.bins, basis = ppt_basis(self.times, frequencies_hz)
            self.ppt_basis = np.hstack([basis.real, basis.imag])  # real products: no complex copy of a block
        if "lockin" in self.processes:
            if modulation_hz is None:
                raise InputError("lock-in processing needs the sequence's modulation_frequency_hz")
            self.lockin_rows, self.lockin_solve = lockin_design(self.times, modulation_hz)
        self.sums = {}

    def _add(self, key, value):
        if key in self.sums:
            self.sums[key] += value
        else:
            self.sums[key] = value

    def add(self, rows: np.ndarray, rise: np.ndarray):
        """rise (len(rows), texels): the post-flash frames `rows` of every texel."""
        rows = np.asarray(rows)
        rise = np.asarray(rise, np.float64)
        if self.tsr is not None:
            y = np.log(np.maximum(rise, MIN_RISE))  # np.maximum keeps NaN: no data stays no data
            self._add("tsr", y.T @ self.tsr.solve[:, rows].T)
        if self.bins:
            self._add("ppt", rise.T @ self.ppt_basis[rows])  # (texels, [real bins, imaginary bins])
        if "lockin" in self.processes:
            self._add("lockin", rise.T @ self.lockin_solve[:, rows].T)

    def maps(self, reference: np.ndarray) -> dict:
        """The maps, once every frame was added; reference: the sound-area rise at every frame."""
        out = {}
        times = self.times
        if self.tsr is not None:
            tsr, coefficients = self.tsr, self.sums["tsr"]
            grid = evaluation_frames(len(times))
        if "tsr" in self.processes:
            out.update(tsr_peak(tsr, coefficients, grid, times))
            # the late slope: -1/2 over sound material, above it over a defect
            out["tsr_d1_end"] = tsr.curves(coefficients, 1, [len(times) - 1])[:, 0]
        if self.bins:
            half = len(self.bins)
            spectrum = self.sums["ppt"][:, :half] + 1j * self.sums["ppt"][:, half:]
            for j, (actual, _) in enumerate(self.bins):
                out[f"ppt_phase_{actual:.3g}hz"] = np.angle(spectrum[:, j])
                out[f"ppt_amplitude_{actual:.3g}hz"] = np.abs(spectrum[:, j])
        if "lockin" in self.processes:
            c, s = self.sums["lockin"][:, 0], self.sums["lockin"][:, 1]
            out["lockin_amplitude"] = np.hypot(c, s)
            out["lockin_phase"] = np.arctan2(s, c)  # the lag behind the heating's cos(w t), radians
        if "contrast" in self.processes:
            ref_curve = tsr.reconstructed(tsr.fit(np.asarray(reference)[None]), grid)[0]
            peak, when = contrast(tsr.reconstructed(coefficients, grid), ref_curve, times[grid])
            out["peak_contrast_c"] = peak
            out["peak_contrast_time_s"] = when
        return out


def tsr_peak(tsr: TSR, coefficients: np.ndarray, grid: np.ndarray, times: np.ndarray) -> dict:
    """The second log-log derivative's peak (the detection map) and its time (the depth indicator).

    The time is that of d2's highest local maximum up to the record's last frame (past the fit's
    early end, where the polynomial swings). Where d2 still rises at the last frame above every
    such maximum, the time is that frame's and tsr_d2_at_end = 1: the indicator is only a lower
    bound ("deeper than this record can tell"). A search window short of the record's end reads
    its own edge for every defect deeper than it, and for the sound texels, whose d2 is flat.

    The map's value is d2's maximum away from the fit's ends (TSR_EDGE of log t each side): a
    polynomial's derivatives swing at the ends of its fit (Runge), and there a texel's noise would
    pass for a defect."""
    d2 = tsr.curves(coefficients, 2, grid)
    x = tsr.x[grid]
    window = (x >= tsr.x.min() + TSR_EDGE * tsr.span) & (x <= tsr.x.max() - TSR_EDGE * tsr.span)
    peak = np.max(np.where(window[None], d2, -np.inf), axis=1) if window.any() else np.max(d2, axis=1)
    # candidates: d2's local maxima past the fit's early end, and the last frame where d2 still rises
    candidate = np.zeros(d2.shape, bool)
    candidate[:, 1:-1] = (d2[:, 1:-1] > d2[:, :-2]) & (d2[:, 1:-1] >= d2[:, 2:])
    candidate[:, x < tsr.x.min() + TSR_EDGE * tsr.span] = False
    last = len(grid) - 1
    if last:
        candidate[:, last] = d2[:, last] > d2[:, last - 1]
    k = np.argmax(np.where(candidate, d2, -np.inf), axis=1)
    k = np.where(candidate.any(axis=1), k, 0)
    ok = np.isfinite(peak)
    return {"tsr_d2_max": np.where(ok, peak, np.nan), "tsr_d2_time_s": np.where(ok, times[grid][k], np.nan),
            "tsr_d2_at_end": np.where(ok, (candidate.any(axis=1) & (k == last)).astype(np.float64), np.nan)}


def ppt_basis(times: np.ndarray, frequencies_hz) -> tuple[list, np.ndarray]:
    """([(the bin's frequency, f asked)], the complex exponentials (frames, bins)) of the DFT bins
    nearest to the frequencies (the first three above zero when None)."""
    t = np.asarray(times, np.float64)
    dt = np.diff(t)
    if len(t) < 4 or np.ptp(dt) > 1e-6 * max(dt.mean(), 1e-12):
        raise InputError("pulsed phase thermography needs evenly spaced frames (a frame rate)")
    n = len(t)
    bins = np.fft.rfftfreq(n, dt.mean())
    if frequencies_hz is None:
        frequencies_hz = list(bins[1:4])
    ks = []
    for f in frequencies_hz:
        k = int(np.argmin(np.abs(bins - f)))
        if k == 0:
            raise InputError(f"PPT frequency {f} Hz is below the record's resolution ({bins[1]:.3g} Hz)")
        ks.append(k)
    basis = np.exp(-2j * np.pi * np.outer(np.arange(n), ks) / n)
    return [(float(bins[k]), float(f)) for f, k in zip(frequencies_hz, ks)], basis


def lockin_design(times: np.ndarray, modulation_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Lock-in: the least-squares fit of dT = c cos(w t) + d sin(w t) + a cubic in t over the whole
    periods after the first (the first is the transient of switching the heating on). The cubic
    takes the mean heating's rise (sqrt t over sound material), which a plain FFT bin or the
    four-point method would let leak into the phase; on a flat record over whole periods the fit
    is the FFT bin. Valid for uneven frames. Returns (the rows used, the solve matrix (6, frames),
    zero outside the rows)."""
    t = np.asarray(times, np.float64)
    if not modulation_hz > 0:
        raise InputError(f"the modulation frequency must be positive, got {modulation_hz}")
    period = 1.0 / modulation_hz
    whole = int(np.floor((t[-1] - period) / period)) if len(t) else 0
    rows = np.flatnonzero((t >= period) & (t < period * (1 + whole)))
    if whole < 1 or len(rows) < 8:
        raise InputError(f"lock-in at {modulation_hz:g} Hz needs at least two periods of frames after the heating "
                         f"starts ({2 * period:g} s), the record has {t[-1] if len(t) else 0:g} s")
    w = 2 * np.pi * modulation_hz
    tt = t[rows]
    tau = (tt - tt.mean()) / max(np.ptp(tt), 1e-12)
    design = np.column_stack([np.cos(w * tt), np.sin(w * tt)] + [tau ** p for p in range(LOCKIN_TREND + 1)])
    solve = np.zeros((len(design[0]), len(t)))
    solve[:, rows] = np.linalg.pinv(design)
    return rows, solve


def evaluation_frames(count: int) -> np.ndarray:
    """Indices of at most EVAL_POINTS frames, log-spaced in time order (first and last included)."""
    if count <= EVAL_POINTS:
        return np.arange(count)
    return np.unique(np.rint(np.geomspace(1, count, EVAL_POINTS)).astype(np.int64) - 1)


MIN_GROUP = 1000  # texels a robust sigma of their own needs (find_defects)


def robust_z(values: np.ndarray, centre: float | None = None) -> np.ndarray:
    """(v - centre) / (1.4826 MAD about it) over the finite values; centre: their median by default."""
    v = np.asarray(values, np.float64)
    finite = v[np.isfinite(v)]
    if not finite.size:
        return np.full(v.shape, np.nan)
    med = np.median(finite) if centre is None else centre
    mad = 1.4826 * np.median(np.abs(finite - med))
    return (v - med) / max(mad, 1e-12)


def find_defects(values: np.ndarray, covered: np.ndarray, resolution: int, positions: np.ndarray,
                 area: np.ndarray, z_threshold: float, min_area_m2: float, seen_by=None, sound=None) -> list[dict]:
    """Regions of a map (values per covered texel, NaN unseen) beyond z_threshold robust sigmas of
    its sound reference: connected texels in the texture (8-neighbours), and regions that touch
    on the surface across a UV seam joined into one, each with its centroid (area-weighted, the
    twin's frame), area, peak z and sign.

    sound: the texels (a boolean mask over the covered texels) of the sound area the user chose:
    the median and the robust sigma are then theirs, not the whole map's.
    seen_by: how many positions fused each texel. A texel one position sees is noisier than one
    four positions average, so each such group's sigma is its own (a group too small to have a
    robust sigma of its own takes the whole map's)."""
    import cv2

    reference = np.isfinite(values) if sound is None else (np.asarray(sound, bool) & np.isfinite(values))
    if sound is not None and not reference.any():
        raise InputError("[thermography] sound_area holds none of the texels this map has values for")
    median = float(np.median(values[reference]))
    z = _robust_z(values, values[reference], median)
    if seen_by is not None:
        for k in np.unique(seen_by[np.isfinite(values)]):
            group = (seen_by == k) & np.isfinite(values)
            ref = group & reference
            if ref.sum() >= MIN_GROUP:
                z[group] = _robust_z(values[group], values[ref], median)
    spacing = float(np.sqrt(np.median(area))) if len(area) else 0.0
    out = []
    for sign in (1, -1):
        mask = np.zeros(resolution * resolution, np.uint8)
        hit = np.isfinite(z) & (sign * z > z_threshold)
        mask[covered[hit]] = 1
        count, labels = cv2.connectedComponents(mask.reshape(resolution, resolution), connectivity=8)
        label_of = np.where(hit, labels.reshape(-1)[covered], 0)
        grid = mask.reshape(resolution, resolution)
        edge = (grid - cv2.erode(grid, np.ones((3, 3), np.uint8), borderValue=0)).reshape(-1)[covered] > 0
        label_of = _join_across_seams(label_of, positions, 1.5 * spacing, edge)
        for k in np.unique(label_of[label_of > 0]):
            rows = np.flatnonzero(label_of == k)
            a = float(area[rows].sum())
            if a < min_area_m2:
                continue
            centre = (positions[rows] * area[rows, None]).sum(axis=0) / max(a, 1e-30)
            out.append({"centroid": centre.tolist(), "area_m2": a, "texels": int(len(rows)),
                        "peak_z": float(np.max(sign * z[rows])) * sign, "sign": "above" if sign > 0 else "below"})
    out.sort(key=lambda d: -d["area_m2"])
    return out


def _robust_z(values, reference, centre) -> np.ndarray:
    """(v - centre) / (1.4826 MAD of the reference values about the centre)."""
    mad = 1.4826 * np.median(np.abs(np.asarray(reference) - centre))
    return (np.asarray(values, np.float64) - centre) / max(mad, 1e-12)


def _join_across_seams(label_of: np.ndarray, positions: np.ndarray, radius: float, edge=None) -> np.ndarray:
    """Labels (0: none) with the regions whose texels lie within `radius` of each other on the
    surface merged (one label each): a region that a UV seam cuts is two in the texture and one on
    the part. Two regions meet at their edges in the texture (edge: those texels), so only those
    are compared: hashed into cells of `radius`, labels in neighbouring cells texel by texel
    (numpy only: Blender's Python has no scipy)."""
    if not radius > 0 or len(np.unique(label_of[label_of > 0])) < 2:
        return label_of
    rows = np.flatnonzero((label_of > 0) & (True if edge is None else edge))
    cells = np.floor(positions[rows] / radius).astype(np.int64)
    by_cell = {}
    for i, key in enumerate(map(tuple, cells)):
        by_cell.setdefault(key, []).append(i)
    parent = {int(k): int(k) for k in np.unique(label_of[label_of > 0])}

    def root(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    offsets = [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)]
    labels = label_of[rows]
    for key, members in by_cell.items():
        here = np.asarray(members)
        near = [j for d in offsets for j in by_cell.get((key[0] + d[0], key[1] + d[1], key[2] + d[2]), [])]
        near = np.asarray(near)
        if len(np.unique(labels[near])) < 2:
            continue
        dist = np.linalg.norm(positions[rows[here]][:, None] - positions[rows[near]][None], axis=2)
        a, b = np.nonzero(dist <= radius)
        for la, lb in {(int(labels[here[i]]), int(labels[near[j]])) for i, j in zip(a, b)}:
            ra, rb = root(la), root(lb)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    out = label_of.copy()
    every = np.flatnonzero(label_of > 0)
    out[every] = [root(int(k)) for k in label_of[every]]
    return out
