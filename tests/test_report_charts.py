"""report.html's own charts (inline SVG) and the 3D view's data, without Blender: numbers as people
write them, one distinct colour per component everywhere in the page, a tooltip on every bar and
point, and a twin over budget decimated with a note."""

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from thermal_twin.thermal_addon.report import html as report_html
from thermal_twin.thermal_addon.report import svg_charts
from thermal_twin.thermal_addon.report import viewer as report_viewer


def test_numbers_as_people_write_them():
    assert svg_charts.line_equation(0.0100651, -100.75) == "T = 0.01007 raw - 100.75"
    assert svg_charts.line_equation(0.04, 273.15) == "T = 0.04 raw + 273.15"
    assert [svg_charts.number(v) for v in (12.3456, -0.5, 20.0, 0.000123456, 1234.6)] == \
        ["12.35", "-0.5", "20", "0.0001235", "1235"]


def test_component_colours_are_distinct_and_unique_with_the_dash():
    """Twenty components: twenty colours at least 20 apart in CIELAB (OpenCV's conversion; the
    issue's repeats were 0 apart), none dashed; 45 components: every (colour, dash) pair different."""
    import cv2

    styles = svg_charts.component_styles([f"c{k}" for k in range(45)])
    first = [styles[f"c{k}"]["colour"] for k in range(20)]
    assert not any(styles[f"c{k}"]["dash"] for k in range(20))
    rgb = np.array([[int(c[i:i + 2], 16) for i in (1, 3, 5)] for c in first], np.float32)[None] / 255
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2Lab)[0]
    gaps = np.linalg.norm(lab[:, None] - lab[None], axis=-1)[np.triu_indices(20, 1)]
    assert gaps.min() > 20, gaps.min()
    assert len({(s["colour"], s["dash"]) for s in styles.values()}) == 45


def _report():
    rng = np.random.default_rng(1)
    comps = {}
    for name, mean in (("wall", 10.0), ("window_1", 14.0), ("roof", 6.0)):
        edges = np.arange(0.0, 20.5, 0.5)
        area = np.histogram(rng.normal(mean, 1.0, 5000), edges)[0] * 0.01
        comps[name] = {"area_m2": float(area.sum()), "observed_fraction": 1.0, "mean_c": mean, "std_c": 1.0,
                       "min_c": mean - 3, "max_c": mean + 3, "p5_c": mean - 1.6, "p50_c": mean, "p95_c": mean + 1.6,
                       "mean_views": 5.0, "histogram": {"edges_c": edges.tolist(), "area_m2": area.tolist()}}
    raw = np.linspace(10000, 12500, 12)
    t = 0.0100651 * raw - 100.75 + rng.normal(0, 0.05, 12)
    radiometry = {"source": "probes", "unit": "C", "slope": 0.0100651, "intercept": -100.75, "r2": 0.999,
                  "rmse_c": 0.05, "loo_rmse_c": 0.06, "residuals_c": (t - (0.0100651 * raw - 100.75)).tolist(),
                  "outliers": [3], "probe_readings": [{"raw": float(r), "temperature_c": float(v)}
                                                      for r, v in zip(raw, t)]}
    return {"name": "synthetic", "units": "C", "components": comps, "radiometry": radiometry, "anomalies": [],
            "coverage": {"area_m2": 1.0, "area_seen_m2": 1.0}}


def test_distribution_chart_has_a_bar_with_its_value_per_bin_in_the_components_colour():
    report = _report()
    styles = svg_charts.component_styles(report["components"])
    svg = ET.fromstring(svg_charts.distribution_chart(report["components"], "C", styles))
    groups = {g.get("data-component"): g for g in svg.iter("g")}
    assert set(groups) == set(report["components"])
    for name, st in report["components"].items():
        area = np.array(st["histogram"]["area_m2"])
        bars = groups[name].findall("rect")
        assert len(bars) == (area > 0).sum()
        assert {b.get("fill") for b in bars} == {styles[name]["colour"]}
        heights = np.array([float(b.get("height")) for b in bars])
        assert np.allclose(heights / heights.max(), area[area > 0] / area.max(), atol=0.06)  # 0.1 px of ~22
        tips = [b.find("title").text for b in bars]
        k = int(np.argmax(area))
        lo = st["histogram"]["edges_c"][k]
        assert f"{name}: {svg_charts.number(lo)} to {svg_charts.number(lo + 0.5)} C, " \
               f"{svg_charts.number(area[k], 3)} m2" in tips
        assert any(t.text == name for t in groups[name].findall("text"))  # labelled directly


def test_calibration_chart_has_every_probe_with_its_residual_and_the_equation():
    radiometry = _report()["radiometry"]
    svg = ET.fromstring(svg_charts.calibration_chart(radiometry))
    probes = [c for c in svg.iter("circle") if c.get("class") == "probe"]
    assert len(probes) == 12
    tip = probes[3].find("title").text
    assert "(outlier)" in tip and f"residual {radiometry['residuals_c'][3]:.3f} C" in tip
    assert probes[3].get("fill") != probes[0].get("fill")
    assert any("T = 0.01007 raw - 100.75" in (t.text or "") for t in svg.iter("text"))


def test_report_uses_one_colour_per_component_in_table_chart_and_3d_view(tmp_path):
    report = _report()
    texture = np.full((64, 64), 12.0, np.float32)
    vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    triangles = np.array([[0, 1, 2], [0, 2, 3]])
    uvs = vertices[triangles][..., :2]
    payload = report_viewer.viewer_payload(vertices, triangles, uvs, [1, 2], texture, {1: "wall", 2: "roof"},
                                           svg_charts.component_styles(report["components"]), [], "C", 5.0, 15.0,
                                           np.linspace(0, 1, 768).reshape(256, 3))
    report_html.write_html(tmp_path / "report.html", report, None, None, payload)
    page = (tmp_path / "report.html").read_text()
    swatch = dict((n, c) for c, n in re.findall(r'<span class="swatch" style="background: (#[0-9a-f]{6})[^"]*">'
                                                r'</span>([\w]+)', page))
    for name in report["components"]:
        bars = re.findall(rf'fill="(#[0-9a-f]{{6}})"[^>]*><title>{name}: ', page)
        assert set(bars) == {swatch[name]}, name
    assert {g["name"]: g["colour"] for g in payload["meta"]["groups"]} == {n: swatch[n] for n in ("wall", "roof")}
    assert "http" not in page.split("</style>")[1]  # nothing to fetch


def test_viewer_keeps_the_temperatures_and_decimates_a_large_twin_with_a_note():
    """A 640 x 320 grid (409,600 triangles) and a 2048^2 texture: the page gets at most
    MAX_TRIANGLES triangles and a 1024^2 texture of 2x2 means, says so, and stays under 8 MB;
    the embedded 16-bit values decode to the means within 0.001 C."""
    n, m = 640, 320
    x, y = np.meshgrid(np.linspace(0, 12, n + 1), np.linspace(0, 6, m + 1))
    vertices = np.column_stack([x.ravel(), y.ravel(), np.sin(x.ravel())])
    idx = np.arange((n + 1) * (m + 1)).reshape(m + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    triangles = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    uvs = (vertices[:, :2] / [12, 6])[triangles]
    rng = np.random.default_rng(2)
    texture = rng.uniform(-5, 25, (2048, 2048)).astype(np.float32)
    texture[:8, :8] = np.nan
    payload = report_viewer.viewer_payload(vertices, triangles, uvs, np.zeros(len(triangles), int), texture,
                                           {0: "wall"}, {}, [], "C", 0.0, 20.0, np.zeros((256, 3)))
    meta, blob = payload["meta"], payload["blob"]
    assert meta["full_triangles"] == 2 * n * m and meta["triangles"] <= report_viewer.MAX_TRIANGLES
    assert meta["triangles"] > 0.3 * report_viewer.MAX_TRIANGLES
    assert len(meta["notes"]) == 2 and "decimated" in meta["notes"][0] and "1/2" in meta["notes"][1]
    assert len(blob) < 8e6
    layout = meta["layout"]["texture"]
    q = np.frombuffer(blob, np.uint16, layout["length"], layout["offset"]).reshape(1024, 1024)
    decoded = np.where(q > 0, meta["texture"]["min"] + (q.astype(float) - 1) * meta["texture"]["step"], np.nan)
    means = texture.reshape(1024, 2, 1024, 2).astype(float)
    with np.errstate(invalid="ignore"), pytest.warns(RuntimeWarning):
        means = np.nanmean(means, axis=(1, 3))
    assert np.isnan(decoded[:4, :4]).all()
    ok = np.isfinite(means)
    assert np.abs(decoded[ok] - means[ok]).max() < 0.001


def test_report_screenshot_names_a_missing_report(tmp_path, capsys):
    from tools.report_screenshot import main

    assert main([str(tmp_path / "nowhere.html"), str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "nowhere.html" in err and "not found" in err and not (tmp_path / "x.png").exists()


def test_a_mesh_whose_uv_charts_split_every_vertex_still_fits_the_page():
    """Every triangle its own UV island (a photogrammetry atlas at worst: three vertices a
    triangle in the page): 300,000 triangles and a 1024^2 texture come out under MAX_BYTES, with
    the decimation said."""
    rng = np.random.default_rng(4)
    n = 300_000
    centres = rng.uniform(0, 30, (n, 2))
    vertices = np.concatenate([np.column_stack([centres + d, np.zeros(n)]) for d in ([0, 0], [0.05, 0], [0, 0.05])])
    triangles = np.arange(3 * n).reshape(3, n).T
    uvs = rng.uniform(0, 1, (n, 3, 2))
    texture = rng.uniform(0, 20, (1024, 1024)).astype(np.float32)
    payload = report_viewer.viewer_payload(vertices, triangles, uvs, np.zeros(n, int), texture, {0: "wall"}, {}, [],
                                           "C", 0.0, 20.0, np.zeros((256, 3)))
    assert len(payload["blob"]) <= report_viewer.MAX_BYTES
    assert payload["meta"]["triangles"] > 50_000 and "decimated" in payload["meta"]["notes"][0]


def test_a_large_point_twin_is_a_said_subset_whose_values_decode():
    """400,000 points: MAX_POINTS of them in the page (under MAX_BYTES), said so, each shown
    point's value decoding to its own within 0.001 C (16-bit steps over a 30 C span)."""
    rng = np.random.default_rng(6)
    n = 400_000
    xyz = rng.uniform(0, 10, (n, 3))
    values = rng.uniform(-5, 25, n).astype(np.float32)
    payload = report_viewer.point_payload(xyz, values, np.zeros(n, int), {0: "points"}, {}, [], "C", 0.0, 20.0,
                                          np.zeros((256, 3)))
    meta, blob, shown = payload["meta"], payload["blob"], payload["point_index"]
    assert meta["kind"] == "points" and meta["points"] == len(shown) == report_viewer.MAX_POINTS
    assert len(blob) <= report_viewer.MAX_BYTES and "400,000" in meta["notes"][0]
    layout = meta["layout"]["texture"]
    q = np.frombuffer(blob, np.uint16, layout["length"], layout["offset"])[:len(shown)]
    decoded = meta["texture"]["min"] + (q.astype(float) - 1) * meta["texture"]["step"]
    assert np.abs(decoded - values[shown]).max() < 0.001


def test_calibration_chart_with_a_probe_no_view_saw():
    """A probe no view saw has no raw value and no residual of the fit: the chart draws the seen
    ones, each with its own residual, and marks the fit's outlier on the right probe."""
    radiometry = _report()["radiometry"]
    readings = [dict(r) for r in radiometry["probe_readings"]]
    readings[1]["raw"] = float("nan")  # not seen: the fit was made of the other 11
    fit = {**radiometry, "probe_readings": readings, "outliers": [2],
           "residuals_c": [r for k, r in enumerate(radiometry["residuals_c"]) if k != 1]}
    svg = ET.fromstring(svg_charts.calibration_chart(fit))
    probes = [c for c in svg.iter("circle") if c.get("class") == "probe"]
    assert len(probes) == 11
    (red,) = [p for p in probes if "(outlier)" in p.find("title").text]
    assert red.find("title").text.startswith("probe 4:")  # the fit's 3rd seen probe is reading 4
    t, raw = readings[3]["temperature_c"], readings[3]["raw"]
    assert f"residual {t - (fit['slope'] * raw + fit['intercept']):.3f} C" in red.find("title").text
