"""The multi-view profile of one surface point: what every view says there, and why views are out.

A reflection or a drifting view gives itself away here: one view far from the others at a point
all of them see. Each view is tested as the bake tests it (in front, inside the image, not
occluded, incidence below the limit, sample weight, no-data) and, when it passes, its value is
read with the same bilinear, weight-normalised lookup the projector uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_WEIGHT = 1e-4


@dataclass
class ProfileEntry:
    view: str
    value: float | None
    weight: float
    incidence_deg: float | None
    pixel: tuple | None
    reason: str  # "" when the view is used

    @property
    def used(self) -> bool:
        return not self.reason


def bilinear(values: np.ndarray, weights: np.ndarray, xy) -> tuple[float, float]:
    """Weight-normalised bilinear lookup at COLMAP pixel coordinates (pixel centres at +0.5)."""
    h, w = values.shape
    x, y = xy[0] - 0.5, xy[1] - 0.5
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - x0, y - y0
    num = den = wsum = 0.0
    for dx, dy, b in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        c, r = min(max(x0 + dx, 0), w - 1), min(max(y0 + dy, 0), h - 1)
        v, wt = values[r, c], weights[r, c] if np.isfinite(values[r, c]) else 0.0
        if wt > 0:
            num += b * wt * v
        den += b * wt
        wsum += b
    return (num / den if den > 0 else float("nan")), den / wsum if wsum else 0.0


def point_profile(point, normal, views, images, occluded, max_incidence_deg=60.0) -> list[ProfileEntry]:
    """views: ThermalView list; images(view) -> (values, weights, valid), HxW top-down (values NaN where
    the weight is 0 or there is no data, valid False where there is no data);
    occluded(centre, point) -> True when something lies between the camera and the point."""
    point = np.asarray(point, np.float64)
    normal = np.asarray(normal, np.float64)
    normal = normal / max(np.linalg.norm(normal), 1e-12)
    out = []
    for view in views:
        cam = view.thermal_from_world.apply(point[None])[0]
        centre = view.thermal_from_world.centre
        to_cam = centre - point
        cos = float(to_cam @ normal / max(np.linalg.norm(to_cam), 1e-12))
        inc = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        if cam[2] <= 0:
            out.append(ProfileEntry(view.name, None, 0.0, inc, None, "behind the camera"))
            continue
        xy = view.camera.img_from_cam(cam[None])[0]
        if not (np.all(np.isfinite(xy)) and 0 <= xy[0] < view.camera.width and 0 <= xy[1] < view.camera.height):
            out.append(ProfileEntry(view.name, None, 0.0, inc, None, "outside the image"))
            continue
        pixel = (float(xy[0]), float(xy[1]))
        if cos <= 0:
            out.append(ProfileEntry(view.name, None, 0.0, inc, pixel, "sees the back of the surface"))
            continue
        if occluded(centre, point):
            out.append(ProfileEntry(view.name, None, 0.0, inc, pixel, "occluded"))
            continue
        if inc > max_incidence_deg:
            reason = f"grazing ({inc:.0f} > {max_incidence_deg:.0f} deg)"
            out.append(ProfileEntry(view.name, None, 0.0, inc, pixel, reason))
            continue
        values, weights, valid = images(view)
        value, weight = bilinear(values, weights, xy)
        if not np.isfinite(value):
            reason = "no data at this pixel" if not _patch(valid, xy).any() else \
                "on a depth or component edge, or the image border"
            out.append(ProfileEntry(view.name, None, weight, inc, pixel, reason))
        elif weight < MIN_WEIGHT:
            out.append(ProfileEntry(view.name, None, weight, inc, pixel, "on a depth or component edge"))
        else:
            out.append(ProfileEntry(view.name, float(value), float(weight), inc, pixel, ""))
    return out


def _patch(values, xy):
    h, w = values.shape
    c, r = int(min(max(xy[0] - 0.5, 0), w - 2)), int(min(max(xy[1] - 0.5, 0), h - 2))
    return values[r:r + 2, c:c + 2]


def profile_chart(entries: list[ProfileEntry], width=640, height=320, unit="C") -> np.ndarray:
    """A bar per used view (value), grey ticks for rejected ones; BGR uint8 (OpenCV drawing)."""
    import cv2

    img = np.full((height, width, 3), 255, np.uint8)
    used = [e for e in entries if e.used]
    left, right, top, bottom = 60, 12, 24, 60
    cv2.putText(img, f"{len(used)} views use this point, {len(entries) - len(used)} rejected", (left, 16),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (40, 40, 40), 1, cv2.LINE_AA)
    if not used:
        return img
    vals = np.array([e.value for e in used])
    lo, hi = float(vals.min()), float(vals.max())
    pad = max(0.5, 0.1 * (hi - lo))
    lo, hi = lo - pad, hi + pad
    n = len(entries)
    bar = max(2, (width - left - right) // max(n, 1))
    med = float(np.median(vals))

    def y_of(v):
        return int(top + (hi - v) / (hi - lo) * (height - top - bottom))

    for k, e in enumerate(entries):
        x = left + k * bar
        if e.used:
            colour = (60, 60, 200) if abs(e.value - med) > 1.0 else (180, 120, 40)
            cv2.rectangle(img, (x + 1, y_of(e.value)), (x + bar - 1, height - bottom), colour, -1)
        else:
            cv2.line(img, (x + bar // 2, height - bottom), (x + bar // 2, height - bottom + 6), (160, 160, 160), 1)
    ym = y_of(med)
    cv2.line(img, (left, ym), (width - right, ym), (0, 0, 0), 1)
    cv2.putText(img, f"median {med:.2f} {unit}", (left + 4, max(ym - 4, top + 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (0, 0, 0), 1, cv2.LINE_AA)
    for v in (lo + pad, hi - pad):
        cv2.putText(img, f"{v:.1f}", (4, y_of(v) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.putText(img, "views (in survey order); grey ticks: rejected", (left, height - 20), cv2.FONT_HERSHEY_SIMPLEX,
                0.4, (60, 60, 60), 1, cv2.LINE_AA)
    return img
