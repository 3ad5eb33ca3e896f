"""The report's charts as inline SVG: vector, crisp at any zoom, their text selectable and found by
the browser's search, a <title> tooltip with the value on every bar and point.

Written here rather than taken from a plotting library: three small charts do not justify tens
of MB of wheels per platform in the extension, and SVG is text we can write directly.
"""

from __future__ import annotations

import math
from html import escape

import numpy as np

from .charts import nice_ticks

# Tableau 10 (ten categorical colours told apart in print and by most colour-blind readers), then
# ten more from D3's category20/20b, picked one by one as the farthest (CIELAB) from those already
# in: all twenty at least 22 apart, so a facade's eleven or twelve components get as many colours.
PALETTE = ("#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1", "#ff9da7", "#9c755f",
           "#bab0ac", "#dbdb8d", "#393b79", "#ffbb78", "#9467bd", "#e377c2", "#843c39", "#637939", "#aec7e8",
           "#7b4173", "#98df8a")
# Past twenty components the colours repeat, each round with its own outline dash: colour + dash is unique.
DASHES = ("", "4 2", "1 2", "6 2 1 2")
FONT = 'font-family="system-ui, sans-serif" font-size="12"'


def component_styles(names) -> dict[str, dict]:
    """{component: {"colour", "dash", "index"}}, in report order: the same for a component in every
    chart, table and the 3D view of one report."""
    return {n: {"colour": PALETTE[i % len(PALETTE)], "dash": DASHES[(i // len(PALETTE)) % len(DASHES)], "index": i}
            for i, n in enumerate(names)}


def number(v: float, digits: int = 4) -> str:
    """A number as people write it: `digits` significant digits, no exponent for ordinary sizes,
    no trailing zeros, a real minus sign left to the caller (see signed)."""
    if v is None or not np.isfinite(v):
        return "-"
    if v == 0:
        return "0"
    magnitude = math.floor(math.log10(abs(v)))
    if magnitude >= 6 or magnitude < -4:
        return f"{v:.{digits - 1}e}"
    decimals = max(digits - 1 - magnitude, 0)
    text = f"{v:.{decimals}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def fixed(v: float, decimals: int) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.{decimals}f}"


def line_equation(slope: float, intercept: float) -> str:
    """'T = 0.01007 raw - 100.75': the slope to 4 significant digits, the intercept to 0.01 C."""
    sign = "-" if intercept < 0 else "+"
    return f"T = {number(slope, 4)} raw {sign} {abs(intercept):.2f}"


def _svg(width: int, height: int, body: list[str], label: str) -> str:
    return (f'<svg class="chart" viewBox="0 0 {width} {height}" width="{width}" '
            f'height="{height}" role="img" aria-label="{escape(label)}" {FONT}>' + "".join(body) + "</svg>")


def _axis_x(body, ticks, sx, y, top, label_suffix=""):
    for t in ticks:
        x = sx(t)
        body.append(f'<line x1="{x:.1f}" y1="{top}" x2="{x:.1f}" y2="{y}" stroke="#e3e3e3"/>')
        body.append(f'<text x="{x:.1f}" y="{y + 15}" text-anchor="middle">{number(t, 6)}{label_suffix}</text>')


def distribution_chart(components: dict, units: str, styles: dict) -> str | None:
    """Small multiples: per component a row of its area-weighted histogram on one shared
    temperature axis (bar heights scaled to the row's own largest bin, so a small component is as
    readable as the wall), with its name and median written beside it, the 5-95 % range as a
    whisker below, and every bar's bin and area in its tooltip."""
    rows = [(n, st) for n, st in components.items() if st.get("histogram") and any(st["histogram"]["area_m2"])]
    if not rows:
        return None
    lo = min(st["histogram"]["edges_c"][0] for _, st in rows)
    hi = max(st["histogram"]["edges_c"][-1] for _, st in rows)
    left, right, row_h, top = 130, 150, 38, 28
    width = 860
    plot_w = width - left - right
    height = top + row_h * len(rows) + 36

    def sx(v):
        return left + (v - lo) / max(hi - lo, 1e-12) * plot_w

    body = [f'<text x="{left}" y="16" font-weight="600">Temperature distribution per component '
            f'(area per bin; each row scaled to its largest bin)</text>']
    _axis_x(body, nice_ticks(lo, hi, 8), sx, top + row_h * len(rows), top)
    for k, (name, st) in enumerate(rows):
        style = styles[name]
        base = top + row_h * (k + 1) - 12
        edges = np.asarray(st["histogram"]["edges_c"], float)
        area = np.asarray(st["histogram"]["area_m2"], float)
        scale = (row_h - 16) / max(area.max(), 1e-12)
        body.append(f'<g class="component" data-component="{escape(name)}">')
        body.append(f'<text x="{left - 8}" y="{base - 4}" text-anchor="end">{escape(name)}</text>')
        for a, b, v in zip(edges[:-1], edges[1:], area):
            if v <= 0:
                continue
            h = v * scale
            body.append(f'<rect x="{sx(a):.1f}" y="{base - h:.1f}" width="{max(sx(b) - sx(a), 0.5):.1f}" '
                        f'height="{h:.1f}" fill="{style["colour"]}"'
                        + (f' stroke="#333" stroke-width="0.6" stroke-dasharray="{style["dash"]}"' if style["dash"]
                           else "")
                        + f'><title>{escape(name)}: {number(a)} to {number(b)} {units}, {number(v, 3)} m2</title>'
                          f'</rect>')
        body.append(f'<line x1="{left}" y1="{base}" x2="{left + plot_w}" y2="{base}" stroke="#999"/>')
        p5, p50, p95 = (st.get(key) for key in ("p5_c", "p50_c", "p95_c"))
        if p5 is not None and p95 is not None and np.isfinite(p5) and np.isfinite(p95):
            body.append(f'<line x1="{sx(p5):.1f}" y1="{base + 5}" x2="{sx(p95):.1f}" y2="{base + 5}" '
                        f'stroke="{style["colour"]}" stroke-width="2"><title>{escape(name)}: 5-95 %: {number(p5)} to '
                        f'{number(p95)} {units}</title></line>')
        if p50 is not None and np.isfinite(p50):
            body.append(f'<circle cx="{sx(p50):.1f}" cy="{base + 5}" r="3" fill="#222"><title>{escape(name)}: median '
                        f'{number(p50)} {units}</title></circle>')
            body.append(f'<text x="{left + plot_w + 8}" y="{base - 4}">median {fixed(p50, 2)} {units}</text>')
        body.append("</g>")
    body.append(f'<text x="{left + plot_w / 2}" y="{height - 4}" text-anchor="middle">temperature ({units}); '
                f'whisker: 5-95 %, dot: median</text>')
    return _svg(width, height, body, "temperature distribution per component")


def calibration_chart(radiometry: dict) -> str | None:
    """The probe fit: probes (tooltip: raw, probe temperature, residual) and the fitted line
    above, the residuals below with the +-3 RMSE band; outliers in red."""
    readings = radiometry.get("probe_readings")
    if not readings or "slope" not in radiometry:
        return None
    slope, intercept = radiometry["slope"], radiometry["intercept"]
    raw = np.array([r["raw"] for r in readings], float)
    t = np.array([r["temperature_c"] for r in readings], float)
    ok = np.isfinite(raw) & np.isfinite(t)
    # per reading (the fit's own residuals and outliers count only the probes a view saw)
    res = t - (slope * raw + intercept)
    seen = np.flatnonzero(ok)
    outliers = {int(seen[j]) for j in radiometry.get("outliers", []) if 0 <= j < len(seen)}
    rmse = radiometry.get("rmse_c", float("nan"))
    if not ok.any():
        return None
    width, height, left, right, top, split, bottom = 760, 470, 70, 20, 50, 310, 430
    x0, x1 = float(raw[ok].min()), float(raw[ok].max())
    pad = 0.05 * max(x1 - x0, 1e-9)
    x0, x1 = x0 - pad, x1 + pad
    y0 = min(float(t[ok].min()), slope * x0 + intercept)
    y1 = max(float(t[ok].max()), slope * x1 + intercept)
    ypad = 0.05 * max(y1 - y0, 1e-9)
    y0, y1 = y0 - ypad, y1 + ypad
    rmax = max(float(np.nanmax(np.abs(res))) if res.size else 0.0, 3 * (rmse if np.isfinite(rmse) else 0), 1e-3)
    mid = (split + 20 + bottom) / 2

    def sx(v):
        return left + (v - x0) / (x1 - x0) * (width - left - right)

    def sy(v):
        return split - (v - y0) / (y1 - y0) * (split - top)

    def sr(r):
        return mid - r / rmax * (bottom - split - 20) / 2

    stats = (f"{line_equation(slope, intercept)}; R\u00b2 {fixed(radiometry.get('r2', float('nan')), 4)}; "
             f"RMSE {fixed(rmse, 3)} C; leave-one-out RMSE {fixed(radiometry.get('loo_rmse_c', float('nan')), 3)} C")
    body = [f'<text x="{left}" y="18" font-weight="600">Radiometric calibration: {len(readings)} contact probes</text>',
            f'<text x="{left}" y="36">{escape(stats)}</text>',
            f'<rect x="{left}" y="{top}" width="{width - left - right}" height="{split - top}" fill="none" '
            f'stroke="#999"/>',
            f'<rect x="{left}" y="{split + 20}" width="{width - left - right}" height="{bottom - split - 20}" '
            f'fill="none" stroke="#999"/>']
    for tick in nice_ticks(y0, y1, 6):
        body.append(f'<line x1="{left}" y1="{sy(tick):.1f}" x2="{width - right}" y2="{sy(tick):.1f}" '
                    f'stroke="#eee"/><text x="{left - 6}" y="{sy(tick) + 4:.1f}" text-anchor="end">'
                    f'{number(tick, 6)}</text>')
    _axis_x(body, nice_ticks(x0, x1, 7), sx, bottom, top)
    body.append(f'<line x1="{left}" y1="{sr(0):.1f}" x2="{width - right}" y2="{sr(0):.1f}" stroke="#999"/>')
    if np.isfinite(rmse):
        for k in (-3, 3):
            body.append(f'<line x1="{left}" y1="{sr(k * rmse):.1f}" x2="{width - right}" y2="{sr(k * rmse):.1f}" '
                        f'stroke="#bbb" stroke-dasharray="4 3"/>')
    body.append(f'<text x="{left - 6}" y="{sr(rmax) + 10:.1f}" text-anchor="end">+{number(rmax, 2)}</text>'
                f'<text x="{left - 6}" y="{sr(-rmax):.1f}" text-anchor="end">\u2212{number(rmax, 2)}</text>')
    body.append(f'<line x1="{sx(x0):.1f}" y1="{sy(slope * x0 + intercept):.1f}" x2="{sx(x1):.1f}" '
                f'y2="{sy(slope * x1 + intercept):.1f}" stroke="#4e79a7" stroke-width="2"><title>'
                f'{escape(line_equation(slope, intercept))}</title></line>')
    for i in np.flatnonzero(ok):
        colour = "#d62728" if i in outliers else "#222"
        tip = (f"probe {i + 1}: raw {number(raw[i], 6)}, probe {fixed(t[i], 2)} C, fit "
               f"{fixed(slope * raw[i] + intercept, 2)} C, residual {fixed(res[i], 3)} C"
               + (" (outlier)" if i in outliers else ""))
        body.append(f'<circle class="probe" cx="{sx(raw[i]):.1f}" cy="{sy(t[i]):.1f}" r="4" fill="{colour}">'
                    f'<title>{escape(tip)}</title></circle>')
        body.append(f'<circle cx="{sx(raw[i]):.1f}" cy="{sr(res[i]):.1f}" r="3" fill="{colour}">'
                    f'<title>{escape(tip)}</title></circle>')
    body.append(f'<text x="{left}" y="{height - 12}">raw counts (residuals below: probe minus fit, C; dashed: '
                f'\u00b13 RMSE)</text><text x="14" y="{top + 12}">C</text>')
    return _svg(width, height, body, "radiometric calibration")


def texture_map(png_b64: str, vmin: float, vmax: float, title: str, label: str, stops: list[str],
                size: int = 420) -> str:
    """A raster texture (PNG, already coloured) inside an SVG with a vector colour bar and labels."""
    width, height = size + 120, size + 50
    grad = "".join(f'<stop offset="{k / max(len(stops) - 1, 1):.3f}" stop-color="{c}"/>' for k, c in enumerate(stops))
    body = [f'<text x="10" y="18" font-weight="600">{escape(title)}</text>',
            f'<image x="10" y="30" width="{size}" height="{size}" preserveAspectRatio="none" '
            f'style="image-rendering:pixelated" href="data:image/png;base64,{png_b64}"/>',
            f'<defs><linearGradient id="views-bar" x1="0" y1="1" x2="0" y2="0">{grad}</linearGradient></defs>',
            f'<rect x="{size + 24}" y="30" width="20" height="{size}" fill="url(#views-bar)"/>']
    for t in nice_ticks(vmin, vmax, 5):
        y = 30 + (vmax - t) / max(vmax - vmin, 1e-12) * size
        body.append(f'<text x="{size + 50}" y="{y + 4:.1f}">{number(t, 4)}</text>')
    body.append(f'<text x="{size + 24}" y="{size + 46}">{escape(label)}</text>')
    return _svg(width, height, body, title)
