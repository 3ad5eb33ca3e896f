"""Raster charts drawn with OpenCV (already a dependency) for Blender images: the rise curves of
a sequence's surface point (curve_chart), and the helpers the report's SVG charts share
(nice_ticks, png_base64). report.html's own charts are SVG (svg_charts.py)."""

from __future__ import annotations

import math

import numpy as np

FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX
BLACK, GREY, WHITE = (0, 0, 0), (190, 190, 190), (255, 255, 255)
# distinct line colours (BGR), Okabe-Ito: readable for colour-blind readers
PALETTE = [(0, 114, 178), (213, 94, 0), (0, 158, 115), (204, 121, 167), (86, 180, 233), (230, 159, 0),
           (0, 0, 0), (240, 228, 66)]
PALETTE = [(b, g, r) for r, g, b in PALETTE]


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    """Round tick values (1, 2, 5 x 10^k steps) covering [lo, hi]."""
    span = max(hi - lo, 1e-12)
    raw = span / max(count - 1, 1)
    power = 10 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= raw)
    first = math.ceil(lo / step) * step
    return [first + k * step for k in range(int(math.floor((hi - first) / step + 1e-9)) + 1)]


def _text(img, text, org, scale=0.4, colour=BLACK):
    import cv2

    cv2.putText(img, text, (int(org[0]), int(org[1])), FONT, scale, colour, 1, cv2.LINE_AA)


def png_base64(bgr: np.ndarray | None) -> str | None:
    import base64

    from ..io.outputs import png_bytes

    if bgr is None:
        return None
    return base64.b64encode(png_bytes(bgr)).decode("ascii")


def curve_chart(curves: dict, title: str, units: str = "C", width: int = 760, height: int = 420) -> np.ndarray:
    """Log-log rise curves of one surface point: per position its raw rise (dots), the TSR
    reconstruction (line) and the sound-area reference (dashed), as BGR uint8."""
    import cv2

    img = np.full((height, width, 3), 255, np.uint8)
    left, right, top, bottom = 70, width - 150, 30, height - 50
    series = []
    for k, (name, c) in enumerate(curves.items()):
        t = np.asarray(c["times"])
        after = t > 0
        series.append((name, PALETTE[k % len(PALETTE)], t[after], np.asarray(c["rise"])[after],
                       np.asarray(c["fitted_times"]), np.asarray(c["fitted"]), np.asarray(c["reference"])[after]))
    values = np.concatenate([np.r_[s[3], s[5], s[6]] for s in series]) if series else np.ones(1)
    times = np.concatenate([s[2] for s in series]) if series else np.ones(1)
    positive = values[np.isfinite(values) & (values > 0)]
    y_lo, y_hi = (math.log10(positive.min()), math.log10(positive.max())) if positive.size else (0.0, 1.0)
    x_lo, x_hi = math.log10(times.min()), math.log10(times.max())
    y_hi, x_hi = max(y_hi, y_lo + 1e-3), max(x_hi, x_lo + 1e-3)

    def xy(t, v):
        x = left + (np.log10(t) - x_lo) / (x_hi - x_lo) * (right - left)
        y = bottom - (np.log10(np.maximum(v, 10 ** y_lo)) - y_lo) / (y_hi - y_lo) * (bottom - top)
        return np.column_stack([x, y]).astype(np.int32)

    cv2.rectangle(img, (left, top), (right, bottom), GREY, 1)
    for e in range(math.floor(x_lo), math.ceil(x_hi) + 1):
        for m in (1, 2, 5):
            v = m * 10.0 ** e
            if x_lo <= math.log10(v) <= x_hi:
                x = int(left + (math.log10(v) - x_lo) / (x_hi - x_lo) * (right - left))
                cv2.line(img, (x, bottom), (x, bottom + 4), BLACK, 1)
                _text(img, f"{v:g}", (x - 8, bottom + 18))
    for e in range(math.floor(y_lo), math.ceil(y_hi) + 1):
        for m in (1, 2, 5):
            v = m * 10.0 ** e
            if y_lo <= math.log10(v) <= y_hi:
                y = int(bottom - (math.log10(v) - y_lo) / (y_hi - y_lo) * (bottom - top))
                cv2.line(img, (left - 4, y), (left, y), BLACK, 1)
                _text(img, f"{v:g}", (8, y + 4))
    for k, (name, colour, t, rise, ft, fitted, ref) in enumerate(series):
        for p in xy(t, rise):
            cv2.circle(img, tuple(int(c) for c in p), 1, colour, -1, cv2.LINE_AA)
        cv2.polylines(img, [xy(ft, fitted)], False, colour, 2, cv2.LINE_AA)
        pts = xy(t, ref)
        for a, b in zip(pts[:-1:2], pts[1::2]):  # dashed
            cv2.line(img, tuple(int(c) for c in a), tuple(int(c) for c in b), colour, 1, cv2.LINE_AA)
        y = top + 16 * k
        cv2.line(img, (right + 10, y + 10), (right + 30, y + 10), colour, 2)
        _text(img, name, (right + 36, y + 14))
    _text(img, "dots: rise; line: TSR fit; dashes: sound reference", (left, height - 8), 0.38)
    _text(img, title, (left, 20), 0.45)
    _text(img, f"rise ({units})", (8, top - 10))
    _text(img, "t after the flash (s)", (right - 130, bottom + 34))
    return img
