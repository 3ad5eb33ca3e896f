"""Radiometric calibration: raw sensor values against contact probes, a least-squares line.

temperature_c = slope * raw + intercept, with R^2, RMSE, residuals, leave-one-out RMSE and
outliers (|residual| > 3 RMSE). Probes come from probes.csv (x,y,z,temperature_c in the
reconstruction frame); the raw value at a probe is the fused value averaged over a surface disk.
"""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..base.errors import InputError


@dataclass
class Probe:
    xyz: tuple
    temperature_c: float
    raw: float = float("nan")
    texels: int = 0


@dataclass
class LineFit:
    slope: float
    intercept: float
    r2: float
    rmse_c: float
    loo_rmse_c: float
    residuals_c: list
    outliers: list
    probes: int

    def apply(self, raw):
        return self.slope * np.asarray(raw) + self.intercept

    def to_dict(self) -> dict:
        return asdict(self)


def read_probes(path) -> list[Probe]:
    path = Path(path)
    if not path.is_file():
        raise InputError("probe file not found", path)
    probes = []
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = {"x", "y", "z", "temperature_c"} - set(reader.fieldnames or [])
        if missing:
            raise InputError(f"probe file needs the columns x,y,z,temperature_c (missing {sorted(missing)})", path)
        for line, row in enumerate(reader, start=2):
            try:
                probes.append(Probe((float(row["x"]), float(row["y"]), float(row["z"])), float(row["temperature_c"])))
            except ValueError:
                raise InputError(f"line {line}: not a number in {row}", path) from None
    return probes


def sample_at_probes(probes, positions, values, radius_m=0.03):
    """Mean fused value of the texels within radius_m of each probe (a surface disk, not one texel)."""
    ok = np.isfinite(values)
    pos, vals = positions[ok], values[ok]
    x = np.ascontiguousarray(pos[:, 0])
    for p in probes:  # a dozen probes: a direct distance test beats building a tree
        xyz = np.asarray(p.xyz, np.float64)
        # the slab |x - x_p| <= r first (one column), the sphere on what is in it: a test of all
        # three coordinates made a texel-sized array per probe (2.3 M x 3 at 2048^2)
        slab = np.flatnonzero(np.abs(x - xyz[0]) <= radius_m)
        near = slab[np.sum((pos[slab] - xyz) ** 2, axis=1) <= radius_m * radius_m]
        p.texels = int(len(near))
        p.raw = float(vals[near].mean()) if p.texels else float("nan")
    return probes


def fit_line(raw, temperature_c) -> LineFit:
    raw = np.asarray(raw, np.float64)
    t = np.asarray(temperature_c, np.float64)
    ok = np.isfinite(raw) & np.isfinite(t)
    raw, t = raw[ok], t[ok]
    if len(raw) < 2:
        raise InputError(f"a radiometric fit needs at least 2 probes seen by the survey, got {len(raw)}")
    if np.ptp(raw) <= 1e-9 * max(1.0, float(np.abs(raw).max())):
        raise InputError("the probes' raw values have no spread; the line is undetermined")
    a = np.column_stack([raw, np.ones_like(raw)])
    (slope, intercept), *_ = np.linalg.lstsq(a, t, rcond=None)
    residuals = t - (slope * raw + intercept)
    rmse = float(np.sqrt(np.mean(residuals**2)))
    ss_tot = float(np.sum((t - t.mean()) ** 2))
    r2 = 1.0 - float(np.sum(residuals**2)) / ss_tot if ss_tot > 0 else 1.0
    loo = []
    if len(raw) >= 3:
        for i in range(len(raw)):
            keep = np.arange(len(raw)) != i
            (s, c), *_ = np.linalg.lstsq(a[keep], t[keep], rcond=None)
            loo.append(t[i] - (s * raw[i] + c))
    loo_rmse = float(np.sqrt(np.mean(np.square(loo)))) if loo else float("nan")
    outliers = [int(i) for i in np.flatnonzero(np.abs(residuals) > 3 * rmse)] if rmse > 0 else []
    return LineFit(float(slope), float(intercept), r2, rmse, loo_rmse, residuals.tolist(), outliers, len(raw))


def calibrate_fused(survey, positions, raw_fused: np.ndarray):
    """Degrees C per covered texel from the survey's radiometry, and the report's radiometry section.

    Values already in C (or K) pass through; a known line is applied; probes are fitted against
    the fused values at their positions; with none of these the values stay raw."""
    if survey.values in ("celsius", "kelvin"):
        return raw_fused, {"source": "values are degrees C", "unit": "C"}
    if survey.slope is not None:
        fit = {"source": "known line", "slope": survey.slope, "intercept": survey.intercept, "unit": "C"}
        return survey.slope * raw_fused + survey.intercept, fit
    if survey.probes is not None:
        probes = sample_at_probes(read_probes(survey.probes), positions, raw_fused)
        line = fit_line([p.raw for p in probes], [p.temperature_c for p in probes])
        fit = {"source": "probes", "unit": "C", **line.to_dict(),
               "probe_readings": [{"xyz": p.xyz, "temperature_c": p.temperature_c, "raw": p.raw, "texels": p.texels}
                                  for p in probes]}
        return line.apply(raw_fused), fit
    return raw_fused, {"source": "none: raw values, no calibration", "unit": "raw"}


def emissivity_correct(apparent_c, emissivity, reflected_c):
    """Object temperature from an apparent (black-body) reading, broadband approximation:

    T_obj = ((T_app^4 - (1 - e) T_refl^4) / e)^(1/4), temperatures in kelvin. It ignores the
    camera's spectral band and the atmosphere; e = 1 returns the reading unchanged.
    """
    e = np.asarray(emissivity, np.float64)
    if not np.all((e > 0) & (e <= 1)):  # written so that NaN fails too
        raise InputError("emissivity must be in (0, 1]")
    t_app = np.asarray(apparent_c, np.float64) + 273.15
    t_refl = np.asarray(reflected_c, np.float64) + 273.15
    radiance = (t_app**4 - (1 - e) * t_refl**4) / e
    return np.where(radiance > 0, np.abs(radiance) ** 0.25, np.nan) - 273.15


def apparent_from_object(object_c, emissivity, reflected_c):
    """The inverse of emissivity_correct: what a black-body camera reads from a surface at object_c."""
    e = np.asarray(emissivity, np.float64)
    t_obj = np.asarray(object_c, np.float64) + 273.15
    t_refl = np.asarray(reflected_c, np.float64) + 273.15
    return (e * t_obj**4 + (1 - e) * t_refl**4) ** 0.25 - 273.15


def correct_per_texel(apparent_c, emissivity, reflected_c):
    """emissivity_correct where a texel's component has a reflected temperature; unchanged elsewhere."""
    apparent_c = np.asarray(apparent_c, np.float64)
    known = np.isfinite(reflected_c) & (np.asarray(emissivity) < 1.0)
    out = apparent_c.copy()
    if known.any():
        out[known] = emissivity_correct(apparent_c[known], np.asarray(emissivity)[known], reflected_c[known])
    return out


def plot_fit(raw, temperature_c, fit: LineFit, width=640, height=480) -> np.ndarray:
    """The calibration plot as a BGR image: probes and the fitted line above, residuals below.

    Drawn with OpenCV (already a dependency) so the add-on needs no plotting library.
    """
    import cv2

    raw = np.asarray(raw, np.float64)
    t = np.asarray(temperature_c, np.float64)
    ok = np.isfinite(raw) & np.isfinite(t)
    raw, t = raw[ok], t[ok]
    img = np.full((height, width, 3), 255, np.uint8)
    left, right, top, split, bottom = 70, width - 20, 30, int(height * 0.68), height - 40
    x0, x1 = raw.min(), raw.max()
    pad = 0.05 * max(x1 - x0, 1e-9)
    x0, x1 = x0 - pad, x1 + pad
    y0, y1 = min(t.min(), fit.apply(x0)), max(t.max(), fit.apply(x1))
    ypad = 0.05 * max(y1 - y0, 1e-9)
    y0, y1 = y0 - ypad, y1 + ypad
    res = np.asarray(fit.residuals_c, np.float64)
    rmax = max(np.abs(res).max() if res.size else 0.0, 3 * fit.rmse_c, 1e-3)

    def column(x):
        return int(left + (x - x0) / (x1 - x0) * (right - left))

    def px(x, y):
        return column(x), int(split - 20 - (y - y0) / (y1 - y0) * (split - 20 - top))

    def pr(x, r):
        return column(x), int((split + bottom) / 2 - r / rmax * (bottom - split) / 2)

    black, grey, red, blue = (0, 0, 0), (170, 170, 170), (40, 40, 220), (200, 90, 30)
    cv2.rectangle(img, (left, top), (right, split - 20), black, 1)
    cv2.rectangle(img, (left, split), (right, bottom), black, 1)
    cv2.line(img, pr(x0, 0), pr(x1, 0), grey, 1)
    for k in (-3, 3):
        cv2.line(img, pr(x0, k * fit.rmse_c), pr(x1, k * fit.rmse_c), grey, 1, cv2.LINE_AA)
    cv2.line(img, px(x0, fit.apply(x0)), px(x1, fit.apply(x1)), blue, 2, cv2.LINE_AA)
    for i, (x, y) in enumerate(zip(raw, t)):
        colour = red if i in fit.outliers else black
        cv2.circle(img, px(x, y), 4, colour, -1, cv2.LINE_AA)
        cv2.circle(img, pr(x, res[i]), 3, colour, -1, cv2.LINE_AA)
    font = cv2.FONT_HERSHEY_SIMPLEX
    title = (f"T = {fit.slope:.6g} raw + {fit.intercept:.6g}   R2 {fit.r2:.4f}   RMSE {fit.rmse_c:.3f} C"
             f"   LOO {fit.loo_rmse_c:.3f} C")
    cv2.putText(img, title, (10, 20), font, 0.4, black, 1, cv2.LINE_AA)
    for y in (y0 + ypad, (y0 + y1) / 2, y1 - ypad):
        cv2.putText(img, f"{y:.1f}", (8, px(x0, y)[1] + 4), font, 0.38, black, 1, cv2.LINE_AA)
    cv2.putText(img, f"+{rmax:.2f}", (8, pr(x0, rmax)[1] + 12), font, 0.38, black, 1, cv2.LINE_AA)
    cv2.putText(img, f"-{rmax:.2f}", (8, pr(x0, -rmax)[1]), font, 0.38, black, 1, cv2.LINE_AA)
    cv2.putText(img, f"raw {x0 + pad:.5g} .. {x1 - pad:.5g}   (residuals below, +-3 RMSE in grey)", (left, height - 15),
                font, 0.38, black, 1, cv2.LINE_AA)
    return img
