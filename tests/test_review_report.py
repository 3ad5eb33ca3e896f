"""What a reviewer looks at: preview.png shows the twin's false colours and nothing else, and
report.html opened in a real browser (Debian's Chromium, headless, driven over its DevTools
protocol): no console error, the 3D view draws the twin, and the temperature under the pointer
is the texel's value in temperature.exr, found by casting the pointer's ray into mesh.obj with
trimesh (nothing of the page's own code)."""

import json
import math

import numpy as np
import pytest
from conftest import ROOT, tiny_survey_copy

pytestmark = pytest.mark.blender  # one bake of the tiny survey (about 25 s)


@pytest.fixture(scope="module")
def tiny_twin(tmp_path_factory, addon):
    import bpy

    from thermal_twin.thermal_addon.app.cli import main

    bpy.ops.wm.read_homefile(use_empty=True)
    tmp = tmp_path_factory.mktemp("review_twin")
    survey = tiny_survey_copy(tmp)
    assert main(["bake", str(survey), "--out", str(tmp / "out")]) == 0
    yield tmp / "out"
    bpy.ops.wm.read_homefile(use_empty=True)


def test_preview_shows_only_the_ramp_over_the_twin(tiny_twin):
    """Every pixel of the twin in preview.png (the render, left of the legend), away from the edges
    between surfaces (its 3x3 neighbourhood spans at most 12/255: a cube edge blends two colours),
    is within 2/255 of one of the colour map's 256 colours: the COLMAP sparse points (grey discs)
    and the anomaly markers are not in it. At least 90 % of the twin's pixels are tested."""
    import cv2

    from thermal_twin.thermal_addon.io import colormaps

    rgb = cv2.imread(str(tiny_twin / "preview.png"))[..., ::-1]
    render = np.ascontiguousarray(rgb[:, :800])  # preview_image renders 800 x 600, then adds the legend
    background = (render == 0).all(axis=-1)  # no world: black
    twin = cv2.erode((~background).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)  # not the silhouette
    k = np.ones((3, 3), np.uint8)
    spread = (cv2.dilate(render, k).astype(int) - cv2.erode(render, k).astype(int)).max(axis=-1)
    tested = twin & (spread <= 12)
    assert twin.sum() > 100_000 and tested.sum() >= 0.9 * twin.sum(), (twin.sum(), tested.sum())
    ramp = np.rint(colormaps.table(colormaps.DEFAULT) * 255)
    pixels = render[tested].astype(int)
    off_ramp = np.abs(pixels[:, None, :] - ramp[None]).max(axis=-1).min(axis=-1)
    assert off_ramp.max() <= 2, (int(off_ramp.max()), int((off_ramp > 2).sum()))
    report = json.loads((tiny_twin / "report.json").read_text())
    assert report["views"]["used"]  # a real twin, baked from the views


def _obj_triangles(path):
    """(vertices, triangles, per-corner UVs) of an OBJ, polygons fanned into triangles."""
    v, vt, tris, uvs = [], [], [], []
    for line in open(path):
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            v.append([float(x) for x in parts[1:4]])
        elif parts[0] == "vt":
            vt.append([float(x) for x in parts[1:3]])
        elif parts[0] == "f":
            corners = [[int(i) - 1 for i in c.split("/")[:2]] for c in parts[1:]]
            for k in range(1, len(corners) - 1):
                tri = [corners[0], corners[k], corners[k + 1]]
                tris.append([c[0] for c in tri])
                uvs.append([vt[c[1]] for c in tri])
    return np.array(v), np.array(tris), np.array(uvs)


def _pixel_ray(mvp, width, height, px, py):
    """The ray through the centre of canvas pixel (px, py) (top-left origin), from the page's
    column-major model-view-projection matrix."""
    inverse = np.linalg.inv(np.array(mvp, float).reshape(4, 4).T)
    ndc = [(px + 0.5) / width * 2 - 1, 1 - (py + 0.5) / height * 2]
    near, far = (inverse @ np.array([*ndc, z, 1.0]) for z in (-1.0, 1.0))
    near, far = near[:3] / near[3], far[:3] / far[3]
    return near, (far - near) / np.linalg.norm(far - near)


def test_report_in_chromium_draws_the_twin_and_reads_the_texel_under_the_pointer(tiny_twin, tmp_path):
    """report.html in headless Chromium: no console error or exception; the 3D canvas shows the
    twin (over 10 % of its pixels not the background); the pointer over 48 drawn pixels of the
    canvas (40 anywhere on the twin, 8 on the warm cube) reads, where trimesh's ray through that
    pixel hits mesh.obj more than 0.05 texel from a texel edge, that texel, and its temperature.exr
    value within 0.05 C (at least 30 such readings); with the cube toggled off, no pixel of it
    reads the cube, and some read the ground behind; a full-page screenshot is a PNG as tall as
    the page."""
    import cv2
    import trimesh

    from tools.report_screenshot import Chromium

    temperature = cv2.imread(str(tiny_twin / "temperature.exr"), cv2.IMREAD_UNCHANGED)  # OpenCV: top row first
    height, width = temperature.shape
    vertices, triangles, uvs = _obj_triangles(tiny_twin / "mesh.obj")
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    with Chromium(1200, 900) as browser:
        browser.open(tiny_twin / "report.html")
        assert browser.evaluate("window.thermalViewer && window.thermalViewer.ready") is True
        box = browser.evaluate("(() => { const c = document.getElementById('twin-canvas'); c.scrollIntoView();"
                               " const r = c.getBoundingClientRect(); return [r.left + c.clientLeft,"
                               " r.top + c.clientTop, c.width, c.height, window.scrollX, window.scrollY]; })()")
        left, top, cw, ch, scroll_x, scroll_y = box  # the pointer in the viewport, the clip in the page
        canvas_png = tmp_path / "canvas.png"
        shot = browser.call("Page.captureScreenshot", format="png",
                            clip={"x": left + scroll_x, "y": top + scroll_y, "width": cw, "height": ch, "scale": 1})
        import base64

        canvas_png.write_bytes(base64.b64decode(shot["data"]))
        drawn = cv2.imread(str(canvas_png))[..., ::-1].astype(int)
        background = np.abs(drawn - 30).max(axis=-1) <= 2  # the page's clear colour, 0.118 * 255
        assert drawn.shape[:2] == (ch, cw) and (~background).mean() > 0.10, (~background).mean()
        meta = browser.evaluate("(() => { const m = window.thermalViewer.meta;"
                                " return {centre: m.centre, w: m.texture.width, h: m.texture.height}; })()")
        assert (meta["w"], meta["h"]) == (width, height)  # 256^2: the page holds every texel
        mvp = browser.evaluate("window.thermalViewer.mvp")
        checked, cube_pixels = [], []
        rng = np.random.default_rng(35)
        twin_rows, twin_cols = np.nonzero(~background)
        warm_rows, warm_cols = np.nonzero((drawn[..., 0] > 200) & (drawn[..., 1] > 120))  # the cube, 17-26 C
        assert len(warm_rows) > 100
        picks = [*rng.choice(len(twin_rows), 40, replace=False)]
        places = [(twin_cols[k], twin_rows[k]) for k in picks]
        places += [(warm_cols[k], warm_rows[k]) for k in rng.choice(len(warm_rows), 8, replace=False)]
        for col, row in places:
            browser.move_mouse(left + col + 0.5, top + row + 0.5)
            shown = browser.evaluate("Object.assign({}, document.getElementById('twin-readout').dataset)")
            px, py = (int(c) for c in shown["pixel"].split(","))
            origin, direction = _pixel_ray(mvp, cw, ch, px, py)
            hits, _, tri = mesh.ray.intersects_location([origin + meta["centre"]], [direction],
                                                        multiple_hits=False)
            if not len(hits):
                assert "texel" not in shown, shown  # nothing under the pointer: nothing read
                continue
            bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], hits)[0]
            u, v = bary @ uvs[tri[0]]
            tx, ty = u * width, v * height
            if min(tx % 1, 1 - tx % 1, ty % 1, 1 - ty % 1) < 0.05:
                continue  # on a texel edge: either texel is right
            assert shown.get("texel") == f"{math.floor(tx)},{math.floor(ty)}", (shown, tx, ty)
            truth = float(temperature[height - 1 - math.floor(ty), math.floor(tx)])  # EXR rows run top-down
            if np.isfinite(truth):
                assert abs(float(shown["temperature"]) - truth) <= 0.05, (shown, truth)
                checked.append(truth)
            else:
                assert shown["temperature"] == "NaN"
            if "cube" in browser.evaluate("document.getElementById('twin-readout').textContent"):
                cube_pixels.append((col, row))
        assert len(checked) >= 30 and cube_pixels, (len(checked), len(cube_pixels))
        browser.evaluate("document.querySelector('#twin-components input[data-component=cube]').click()")
        behind = []
        for col, row in cube_pixels:  # with the cube hidden, the pointer reads what lies behind it
            browser.move_mouse(left + col + 0.5, top + row + 0.5)
            behind.append(browser.evaluate("document.getElementById('twin-readout').textContent"))
        assert not any("cube" in text for text in behind) and any("ground" in text for text in behind), behind
        browser.screenshot(tmp_path / "page.png")
        page_height = browser.evaluate("document.documentElement.scrollHeight")
        assert browser.errors == [], browser.errors
    page = cv2.imread(str(tmp_path / "page.png"))
    assert page is not None and abs(page.shape[0] - page_height) <= 2 and page.shape[1] == 1200


@pytest.fixture(scope="module")
def tiny_point_twin(tmp_path_factory, addon):
    import bpy
    from point_surveys import tiny_point_survey

    from thermal_twin.thermal_addon.app.cli import main

    bpy.ops.wm.read_homefile(use_empty=True)
    tmp = tmp_path_factory.mktemp("review_points")
    (tmp / "survey.toml").write_text(tiny_point_survey(ROOT / "sample_scenes" / "tiny" / "pinhole"))
    assert main(["bake", str(tmp / "survey.toml"), "--out", str(tmp / "out")]) == 0
    yield tmp / "out"
    bpy.ops.wm.read_homefile(use_empty=True)


def test_point_twin_report_shows_points_and_reads_the_point_under_the_pointer(tiny_point_twin):
    """A point twin's report.html in Chromium: no console error; the pointer over 30 drawn pixels
    reads a point whose position in points.ply (read with plyfile) projects, through the page's
    own camera, within the drawn disc's radius of that pixel, and whose temperature_c there it
    shows within 0.05 C."""
    import base64

    import cv2
    from plyfile import PlyData

    from tools.report_screenshot import Chromium

    ply = PlyData.read(str(tiny_point_twin / "points.ply"))["vertex"]
    xyz = np.column_stack([ply["x"], ply["y"], ply["z"]]).astype(float)
    truth = np.asarray(ply["temperature_c"], float)
    with Chromium(1200, 900) as browser:
        browser.open(tiny_point_twin / "report.html")
        assert browser.evaluate("window.thermalViewer && window.thermalViewer.ready") is True
        left, top, cw, ch, sx, sy = browser.evaluate(
            "(() => { const c = document.getElementById('twin-canvas'); c.scrollIntoView();"
            " const r = c.getBoundingClientRect(); return [r.left + c.clientLeft, r.top + c.clientTop,"
            " c.width, c.height, window.scrollX, window.scrollY]; })()")
        shot = browser.call("Page.captureScreenshot", format="png",
                            clip={"x": left + sx, "y": top + sy, "width": cw, "height": ch, "scale": 1})
        drawn = cv2.imdecode(np.frombuffer(base64.b64decode(shot["data"]), np.uint8), cv2.IMREAD_COLOR)
        rows, cols = np.nonzero(np.abs(drawn.astype(int) - 30).max(axis=-1) > 2)
        assert len(rows) > 2000  # the points are drawn
        meta = browser.evaluate("(() => { const m = window.thermalViewer.meta;"
                                " return {centre: m.centre, kind: m.kind, px: m.point_px, n: m.points}; })()")
        assert meta["kind"] == "points" and meta["n"] == len(xyz)
        mvp = np.array(browser.evaluate("window.thermalViewer.mvp"), float).reshape(4, 4).T
        read = 0
        for k in np.random.default_rng(5).choice(len(rows), 30, replace=False):
            browser.move_mouse(left + cols[k] + 0.5, top + rows[k] + 0.5)
            shown = browser.evaluate("Object.assign({}, document.getElementById('twin-readout').dataset)")
            if "index" not in shown:
                continue  # an edge pixel of a disc, blended with the background
            i = int(shown["index"])
            clip = mvp @ np.r_[xyz[i] - meta["centre"], 1.0]
            at = ((clip[0] / clip[3] + 1) / 2 * cw, (1 - clip[1] / clip[3]) / 2 * ch)
            assert np.hypot(at[0] - cols[k] - 0.5, at[1] - rows[k] - 0.5) <= meta["px"] / 2 + 1, (i, at, cols[k])
            if np.isfinite(truth[i]):
                assert abs(float(shown["temperature"]) - truth[i]) <= 0.05, (shown, truth[i])
                read += 1
        assert read >= 20, read
        assert browser.errors == [], browser.errors


def _page_meta(html_path):
    import re

    text = html_path.read_text()
    return json.loads(re.search(r'<script type="application/json" id="twin-meta">(.*?)</script>', text, re.S)
                      .group(1).replace("<\\/", "</"))


def test_a_georeferenced_twins_3d_view_has_its_anomalies_where_the_crs_puts_them(blender, tmp_path):
    """The tiny survey moved by test_georeference's TRUTH similarity: the page's mesh is in the CRS
    (less the local offset), so its anomaly markers are each centroid moved by TRUTH, to 1 mm."""
    from test_georeference import TRUTH

    from thermal_twin.thermal_addon.app.cli import main

    fixed = TRUTH.matrix().tolist()
    survey = tiny_survey_copy(tmp_path, f'\n[georeference]\ncrs = "EPSG:25832"\ntransform = {fixed}\n')
    out = tmp_path / "twin"
    assert main(["bake", str(survey), "--out", str(out), "--resolution", "32", "--engine", "projection"]) == 0
    report = json.loads((out / "report.json").read_text())
    offset = np.array(report["georeference"]["local_offset"])
    meta = _page_meta(out / "report.html")
    assert len(meta["anomalies"]) == len(report["anomalies"]) > 0
    for shown, a in zip(meta["anomalies"], report["anomalies"]):
        where = np.array(shown["centroid"]) + meta["centre"] + offset
        assert np.abs(where - TRUTH.apply(np.array([a["centroid"]]))[0]).max() < 1e-3, (where, a["centroid"])
