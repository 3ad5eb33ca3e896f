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

Every function takes dT as (texels, frames) and the times after the flash (frames,).
"""

from __future__ import annotations

import numpy as np

from .errors import InputError

PROCESSES = ("tsr", "ppt", "contrast")
MIN_RISE = 1e-3  # dT is clipped to this before its log (C): noise can take a late sound texel below 0
DEFAULT_TSR_ORDER = 5
EVAL_POINTS = 256  # the fitted curves are smooth: their peaks are looked for at this many frames, log-spaced
TSR_EDGE = 0.1  # the second derivative's peak is looked for inside this fraction of log t from either
# end: a polynomial's derivatives swing at the ends of its fit (Runge), where no peak is real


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
    t = np.asarray(times, np.float64)
    dt = np.diff(t)
    if len(t) < 4 or np.ptp(dt) > 1e-6 * max(dt.mean(), 1e-12):
        raise InputError("pulsed phase thermography needs evenly spaced frames (a frame rate)")
    n = len(t)
    bins = np.fft.rfftfreq(n, dt.mean())
    ks = []
    for f in frequencies_hz:
        k = int(np.argmin(np.abs(bins - f)))
        if k == 0:
            raise InputError(f"PPT frequency {f} Hz is below the record's resolution ({bins[1]:.3g} Hz)")
        ks.append(k)
    basis = np.exp(-2j * np.pi * np.outer(np.arange(n), ks) / n)  # (frames, bins)
    spectrum = np.asarray(rise, np.float64) @ basis
    return {float(f): (np.angle(spectrum[:, j]), np.abs(spectrum[:, j]), float(bins[k]))
            for j, (f, k) in enumerate(zip(frequencies_hz, ks))}


def contrast(reconstructed: np.ndarray, reference: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(peak contrast C, its time s) per texel: C(t) = dT(t) - dT_ref(t)."""
    c = np.asarray(reconstructed) - np.asarray(reference)[None]
    k = np.argmax(c, axis=1)
    return c[np.arange(len(c)), k], np.asarray(times)[k]


def process(rise: np.ndarray, times: np.ndarray, reference: np.ndarray, processes, order: int,
            frequencies_hz) -> dict:
    """The maps (name -> (texels,) float64) of one chunk of texels' post-flash rise."""
    out = {}
    times = np.asarray(times, np.float64)
    tsr = TSR(times, order)
    coefficients = tsr.fit(rise)
    grid = evaluation_frames(len(times))
    if "tsr" in processes:
        d2 = tsr.curves(coefficients, 2, grid)
        x = tsr.x[grid]
        inner = (x >= tsr.x.min() + TSR_EDGE * tsr.span) & (x <= tsr.x.max() - TSR_EDGE * tsr.span)
        k = np.argmax(np.where(inner[None], d2, -np.inf), axis=1)
        out["tsr_d2_max"] = d2[np.arange(len(d2)), k]
        out["tsr_d2_time_s"] = times[grid][k]
        # the late slope: -1/2 over sound material, above it over a defect
        out["tsr_d1_end"] = tsr.curves(coefficients, 1, [len(times) - 1])[:, 0]
    if "ppt" in processes:
        for phase, amplitude, actual in ppt(rise, times, frequencies_hz).values():
            out[f"ppt_phase_{actual:.3g}hz"] = phase
            out[f"ppt_amplitude_{actual:.3g}hz"] = amplitude
    if "contrast" in processes:
        ref_curve = tsr.reconstructed(tsr.fit(np.asarray(reference)[None]), grid)[0]
        peak, when = contrast(tsr.reconstructed(coefficients, grid), ref_curve, times[grid])
        out["peak_contrast_c"] = peak
        out["peak_contrast_time_s"] = when
    return out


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
                 area: np.ndarray, z_threshold: float, min_area_m2: float, seen_by=None) -> list[dict]:
    """Regions of a map (values per covered texel, NaN unseen) beyond z_threshold robust sigmas of
    its median: connected texels in the texture (8-neighbours; a region crossing a UV seam is
    two), each with its centroid (area-weighted, the twin's frame), area, peak z and sign.

    seen_by: how many positions fused each texel. A texel one position sees is noisier than one
    four positions average, so each such group's sigma is its own (a group too small to have a
    robust sigma of its own takes the whole map's)."""
    import cv2

    z = robust_z(values)
    if seen_by is not None:
        median = np.nanmedian(values)
        for k in np.unique(seen_by[np.isfinite(values)]):
            group = np.flatnonzero((seen_by == k) & np.isfinite(values))
            if len(group) >= MIN_GROUP:
                z[group] = robust_z(values[group], median)
    out = []
    for sign in (1, -1):
        mask = np.zeros(resolution * resolution, np.uint8)
        hit = np.isfinite(z) & (sign * z > z_threshold)
        mask[covered[hit]] = 1
        count, labels = cv2.connectedComponents(mask.reshape(resolution, resolution), connectivity=8)
        label_of = labels.reshape(-1)[covered]
        for k in range(1, count):
            rows = np.flatnonzero((label_of == k) & hit)
            a = float(area[rows].sum())
            if a < min_area_m2:
                continue
            centre = (positions[rows] * area[rows, None]).sum(axis=0) / max(a, 1e-30)
            out.append({"centroid": centre.tolist(), "area_m2": a, "texels": int(len(rows)),
                        "peak_z": float(np.max(sign * z[rows])) * sign, "sign": "above" if sign > 0 else "below"})
    out.sort(key=lambda d: -d["area_m2"])
    return out
