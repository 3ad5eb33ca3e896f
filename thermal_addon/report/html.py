"""The inspection report: components.csv and a self-contained report.html beside report.json.

report.html embeds everything: the preview render (PNG), the charts as inline SVG drawn by
svg_charts (the calibration fit, the temperature distribution per component, the views-per-texel
map), the component table, the anomaly list and the twin in 3D (report_viewer). No plotting
library and no network: the installed extension writes the same report as the command line.
"""

from __future__ import annotations

import base64
import csv
import html
from pathlib import Path

import numpy as np

from ..inspection.validation import residual_file
from ..io.outputs import atomic_path
from .charts import png_base64
from .svg_charts import calibration_chart, component_styles, distribution_chart, line_equation, texture_map
from .viewer import VIEWER_CSS, viewer_section

CSV_COLUMNS = ("component", "id", "type", "area_m2", "observed_fraction", "mean_c", "std_c", "min_c", "max_c",
               "p5_c", "p50_c", "p95_c", "min_all_c", "max_all_c", "mean_views", "anomalies", "anomaly_area_m2")


CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 24px auto; max-width: 1100px; color: #222; }
h1 { font-size: 22px; margin-bottom: 2px; }
h2 { font-size: 17px; border-bottom: 1px solid #ddd; margin-top: 28px; }
table { border-collapse: collapse; font-size: 13px; }
td, th { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
td:first-child, th:first-child { text-align: left; }
th { background: #f2f2f2; }
.grid { display: flex; flex-wrap: wrap; gap: 16px; align-items: flex-start; }
img { max-width: 100%; }
.note { color: #777; }
.kv span { margin-right: 22px; }
svg.chart { max-width: 100%; height: auto; }
.swatch { display: inline-block; width: 11px; height: 11px; margin-right: 6px; vertical-align: -1px;
  border: 1px solid #0003; }
""" + VIEWER_CSS


def write_components_csv(path, report: dict):
    types = {c["name"]: c["type"] for c in report.get("component_table", [])}
    anomalies = report.get("anomalies", [])
    with atomic_path(Path(path)) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(CSV_COLUMNS)
        for name, st in report["components"].items():
            mine = [a for a in anomalies if a["component"] == name]
            row = {"component": name, "type": types.get(name, ""), "anomalies": len(mine),
                   "anomaly_area_m2": sum(a["area_m2"] for a in mine), **st}
            writer.writerow([_cell(row.get(k, "")) for k in CSV_COLUMNS])


def _cell(v):
    return f"{v:.6g}" if isinstance(v, float) else v


def calibration_plot(radiometry: dict) -> str | None:
    """The probe fit of the report as inline SVG (None: no probes)."""
    return calibration_chart(radiometry)


def texture_plot(texture: np.ndarray, title: str, label: str) -> str:
    """A count texture (Blender row order) shown upright, texels no view saw white, as an SVG with
    the texture as a PNG inside (it is a raster) and a vector colour bar."""
    from ..io.colormaps import false_colour, table

    values = np.where(np.asarray(texture, float) > 0, texture, np.nan)[::-1]
    finite = values[np.isfinite(values)]
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    vmax = vmax if vmax > vmin else vmin + 1.0
    step = max(1, int(np.ceil(max(values.shape) / 512)))  # the picture is 420 px wide: 512 texels are plenty
    values = values[::step, ::step]
    rgb = false_colour(values, vmin, vmax, "viridis")
    rgb[~np.isfinite(values)] = 1.0
    b64 = png_base64(np.rint(np.ascontiguousarray(rgb[..., ::-1]) * 255).astype(np.uint8))
    stops = np.rint(table("viridis")[[*range(0, 256, 32), 255]] * 255).astype(int)
    stops = [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in stops]
    return texture_map(b64, vmin, vmax, title, label, stops)


def validation_section(validation: dict | None, folder: Path) -> str:
    """Held-out views (thermal validate): the error table and each view's residual picture."""
    if not validation:
        return ""
    u = validation.get("units", "C")
    keys = (("twin", "twin"), ("predicted", "with predicted offset"), ("own_offset_removed", "own offset removed"),
            ("in_bake", "view in the bake"))

    def row(name, figures):
        errors = [figures[k].get("mean_abs", float("nan")) for k, _ in keys]
        return [name, figures["predicted"].get("pixels", 0), *errors, figures["predicted"].get("rmse", float("nan")),
                figures["twin"].get("offset", float("nan"))]

    columns = ["view", "pixels"] + [f"mean |e| {u}: {label}" for _, label in keys] + [f"RMSE {u}", "offset"]
    table = _table([row(r["view"], r) for r in validation["per_view"]] + [row("pooled", validation["pooled"])], columns)
    pictures = []
    for r in validation["per_view"]:
        png = folder / residual_file(r["view"])
        if png.is_file():
            pictures.append(f"<figure>{_img(base64.b64encode(png.read_bytes()).decode(), r['view'])}"
                            f"<figcaption>{html.escape(r['view'])}</figcaption></figure>")
    limit = validation.get("residual_limit", 5)
    return (f"<h2>Validation: held-out views</h2>{table}<p class=\"note\">Each held-out view against the twin fused "
            f"from the other views (harmonise: {html.escape(str(validation.get('harmonise')))}), over the pixels both "
            f"cover. Twin minus view: blue below, red above, saturating at &plusmn;{limit:g} {u}; grey: not covered."
            f"</p><div class=\"grid\">{''.join(pictures)}</div>")


def _table(rows, columns, first_html=None) -> str:
    """first_html: the first column's cells as markup (already escaped), e.g. a colour swatch."""
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    cells = [[html.escape(str(_fmt(v))) for v in row] for row in rows]
    for row, first in zip(cells, first_html or []):
        row[0] = first
    body = "".join("<tr>" + "".join(f"<td>{v}</td>" for v in row) + "</tr>" for row in cells)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _fmt(v):
    if isinstance(v, float):
        return "-" if not np.isfinite(v) else f"{v:.2f}" if abs(v) >= 0.01 or v == 0 else f"{v:.2g}"
    return v


def _figure(svg: str | None, alt: str) -> str:
    return f"<figure>{svg}</figure>" if svg else f"<p class=note>{html.escape(alt)}: nothing to show.</p>"


def _swatch(name: str, styles: dict) -> str:
    style = styles.get(name)
    if style is None:
        return html.escape(name)
    dash = "; border: 1px dashed #333" if style["dash"] else ""
    return f'<span class="swatch" style="background: {style["colour"]}{dash}"></span>{html.escape(name)}'


def _img(b64: str | None, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}">' if b64 else \
        f"<p class=note>{html.escape(alt)}: nothing to show.</p>"


def write_html(path, report: dict, preview_png: Path | None, views_texture: np.ndarray | None,
               twin_3d: dict | None = None):
    """report.html: one file, no external resources. twin_3d: report_viewer.viewer_payload's."""
    units = report.get("units", "C")
    comps = report["components"]
    styles = component_styles(comps)
    table = _table([[n, s.get("area_m2", 0.0), s.get("observed_fraction", 0.0), s.get("mean_c", float("nan")),
                     s.get("std_c", float("nan")), s.get("min_c", float("nan")), s.get("max_c", float("nan")),
                     s.get("p95_c", float("nan")), s.get("mean_views", float("nan"))] for n, s in comps.items()],
                   ["component", "area m2", "observed", f"mean {units}", "std", "min", "max", "p95", "views"],
                   [_swatch(n, styles) for n in comps])
    anomalies = report.get("anomalies", [])
    geo = report.get("georeference") or {}
    in_crs = bool(anomalies) and all("centroid_crs" in a for a in anomalies)
    where = (f"centroid (E, N, H) {geo.get('crs', '')} m" if in_crs else "centroid (x, y, z) reconstruction units")
    anomaly_table = _table([[a["name"], a["kind"], a["area_m2"], a["peak_c"], a["peak_delta_c"],
                             ", ".join(f"{c:.2f}" for c in a["centroid_crs" if in_crs else "centroid"])]
                            for a in anomalies],
                           ["anomaly", "kind", "area m2", f"peak {units}", "peak - median", where]) \
        if anomalies else "<p>No anomalies beyond the component thresholds.</p>"
    radiometry = report.get("radiometry", {})
    preview = base64.b64encode(Path(preview_png).read_bytes()).decode() if preview_png and Path(preview_png).is_file() \
        else None
    views_map = None if views_texture is None else texture_plot(views_texture, "Views fused per texel (UV layout)",
                                                                 "views")
    cov = report.get("coverage", {})
    used = report.get("views", {}).get("used", [])
    rejected = report.get("views", {}).get("rejected", [])
    name = html.escape(str(report.get("name", "")))
    seen = 100 * cov.get("area_seen_m2", 0) / max(cov.get("area_m2", 1e-12), 1e-12)
    points = report.get("target") == "points"
    facts = [f"survey: {html.escape(str(report.get('survey', '')))}",
             f"fusion: {html.escape(str(report.get('fusion', '')))}",
             f"points: {cov.get('points', 0):,}" if points else f"texture: {report.get('resolution', '')}&sup2;",
             f"views used: {len(used)}, rejected: {len(rejected)}",
             f"points seen: {100 * cov.get('fraction_seen', 0):.1f} %" if points else
             f"surface seen: {seen:.1f} % of {cov.get('area_m2', 0):.1f} m2",
             f"survey date: {html.escape(str(report.get('survey_date', '')))}"]
    harmonisation = report.get("harmonisation") or {}
    for c in harmonisation.get("flat_field", {}).get("cameras", []):  # the lens flat field (flat_field.py)
        facts.append(f"flat field ({html.escape(str(c['camera']))}): "
                     f"{'estimated' if c['estimated'] else 'left out'}, corner {c['corner']:+.2f}")
    if radiometry.get("probe_readings"):
        calibration = _figure(calibration_plot(radiometry), "calibration plot")
    elif "slope" in radiometry:
        calibration = (f"<p>{html.escape(str(radiometry.get('source', '')))}: "
                       f"{html.escape(line_equation(radiometry['slope'], radiometry['intercept']))}</p>")
    else:
        calibration = f"<p>{html.escape(str(radiometry.get('source', 'none')))}</p>"
    margin_cm = report.get("boundary_margin_m", 0) * 100
    doc = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Thermal Twin report: {name}</title>
<style>{CSS}</style></head><body>
<h1>Thermal inspection: {name}</h1>
<p class="kv">{"".join(f"<span>{f}</span>" for f in facts)}</p>
<h2>Preview</h2>{_img(preview, "preview render")}
{viewer_section(twin_3d)}
<h2>Components</h2>{table}
<p class="note">Area-weighted over the true surface area of each texel. Min/max come from texels fused from at
least {report.get("extremes_min_views", 1)} views and farther than {margin_cm:.1f} cm from another component.</p>
<h2>Anomalies</h2>{anomaly_table}
<h2>Calibration</h2>{calibration}
{validation_section(report.get("validation"), Path(path).parent)}
<h2>Distributions and coverage</h2>
{_figure(distribution_chart(comps, units, styles), "temperature distribution")}
{_figure(views_map, "views per texel")}
<p class="note">Thermal Twin {html.escape(str(report.get("versions", {}).get("thermal_twin", "")))}</p>
</body></html>
"""
    with atomic_path(Path(path)) as tmp:
        tmp.write_text(doc, encoding="utf-8")
