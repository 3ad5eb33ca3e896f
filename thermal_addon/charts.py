"""The report's charts drawn with OpenCV (already a dependency): a temperature histogram per
component on a log axis, and a texture map with a colour bar. Written here so the installed
extension needs no plotting library (matplotlib is 40 MB of wheels per platform for three
pictures); the calibration plot is radiometry.plot_fit, drawn the same way."""

from __future__ import annotations

import math

import numpy as np

from .colormaps import false_colour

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


def histogram_chart(components: dict, units: str, width: int = 760, height: int = 420) -> np.ndarray | None:
    """Area per temperature bin for every component with a histogram, as BGR uint8 (None: none)."""
    import cv2

    series = [(name, np.asarray(st["histogram"]["edges_c"], float), np.asarray(st["histogram"]["area_m2"], float))
              for name, st in components.items() if st.get("histogram")]
    series = [s for s in series if np.any(s[2] > 0)]
    if not series:
        return None
    img = np.full((height, width, 3), 255, np.uint8)
    left, right, top, bottom = 70, width - 170, 34, height - 46
    x0 = min(e[0] for _, e, _ in series)
    x1 = max(e[-1] for _, e, _ in series)
    positive = np.concatenate([a[a > 0] for _, _, a in series])
    y0, y1 = math.floor(math.log10(positive.min())), math.ceil(math.log10(positive.max()))
    y1 = max(y1, y0 + 1)

    def px(x, log_area):
        return (int(left + (x - x0) / max(x1 - x0, 1e-12) * (right - left)),
                int(bottom - (log_area - y0) / (y1 - y0) * (bottom - top)))

    for x in nice_ticks(x0, x1, 7):
        cv2.line(img, px(x, y0), px(x, y1), GREY, 1)
        _text(img, f"{x:g}", (px(x, y0)[0] - 10, bottom + 16))
    for k in range(y0, y1 + 1):
        cv2.line(img, px(x0, k), px(x1, k), GREY, 1)
        _text(img, f"1e{k}", (8, px(x0, k)[1] + 4))
    cv2.rectangle(img, (left, top), (right, bottom), BLACK, 1)
    for i, (name, edges, area) in enumerate(series):
        colour = PALETTE[i % len(PALETTE)]
        logs = np.where(area > 0, np.log10(np.maximum(area, 1e-300)), y0)
        points = []
        for a, b, v in zip(edges[:-1], edges[1:], logs):  # stairs: flat over each bin
            points += [px(a, v), px(b, v)]
        cv2.polylines(img, [np.array(points, np.int32)], False, colour, 2, cv2.LINE_AA)
        ly = top + 14 + 18 * i
        cv2.line(img, (right + 14, ly - 4), (right + 36, ly - 4), colour, 2, cv2.LINE_AA)
        _text(img, name[:18], (right + 42, ly))
    _text(img, "Temperature distribution by component (area weighted)", (left + 110, 20), 0.45)
    _text(img, f"temperature ({units})", ((left + right) // 2 - 50, height - 12))
    _text(img, "m2 per bin", (8, 20))
    return img


def texture_chart(texture: np.ndarray, title: str, label: str, cmap: str = "viridis",
                  size: int = 480) -> np.ndarray:
    """A texture (Blender row order) shown upright, texels <= 0 or NaN white, with a colour bar."""
    import cv2

    values = np.where(np.asarray(texture, float) > 0, texture, np.nan)[::-1]
    finite = values[np.isfinite(values)]
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    vmax = vmax if vmax > vmin else vmin + 1.0
    rgb = false_colour(values, vmin, vmax, cmap)
    rgb[~np.isfinite(values)] = 1.0
    shown = cv2.resize(np.ascontiguousarray(rgb[..., ::-1]), (size, size), interpolation=cv2.INTER_NEAREST)
    img = np.full((size + 50, size + 110, 3), 255, np.uint8)
    img[30:30 + size, 10:10 + size] = np.rint(shown * 255).astype(np.uint8)
    bar = np.linspace(vmax, vmin, size)[:, None].repeat(22, 1)
    img[30:30 + size, size + 24:size + 46] = np.rint(false_colour(bar, vmin, vmax, cmap)[..., ::-1] * 255)
    for t in nice_ticks(vmin, vmax, 5):
        y = int(30 + (vmax - t) / (vmax - vmin) * (size - 1))
        _text(img, f"{t:g}", (size + 52, y + 4))
    _text(img, title, (10, 20), 0.45)
    _text(img, label, (size + 24, size + 44))
    return img


def png_base64(bgr: np.ndarray | None) -> str | None:
    import base64

    import cv2

    if bgr is None:
        return None
    ok, data = cv2.imencode(".png", bgr)
    if not ok:
        raise OSError("could not encode a chart as PNG")
    return base64.b64encode(data.tobytes()).decode("ascii")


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
