"""The twin in 3D inside report.html: a small WebGL 2 viewer of our own (no third-party code: the
project writes what it ships), with the mesh, its temperature texture and the anomalies embedded
in the page, so it opens offline from the one file.

The page holds the temperatures themselves (16-bit steps over the texture's range: 1/65534 of
it, under 0.001 C for a 30 C span), not only their colours: the reading under the pointer comes
from a pick pass that renders each texel's index into an offscreen framebuffer, read back one
pixel at the pointer and looked up in those values. Meshes over MAX_TRIANGLES are decimated for
the page by vertex clustering (the statistics stay the full twin's), and textures over
MAX_TEXTURE are averaged down; the page says so when it happens.
"""

from __future__ import annotations

import base64
import json
import warnings
from html import escape

import numpy as np

MAX_TRIANGLES = 150_000  # indices and vertices stay under ~4 MB in the page
MAX_TEXTURE = 1024  # 2 MB of 16-bit temperatures
MAX_POINTS = 250_000  # a point twin: 26 bytes a point (position, texel UV, draw order, value), 6.5 MB
MAX_BYTES = 7_000_000  # the page's data: 9.3 MB as base64, the report under 10 MB


def _rows_unique(rows: np.ndarray):
    """np.unique(rows, axis=0, return_inverse=True) for int64 rows, through one void view (several
    times faster than the axis=0 path on a million rows)."""
    rows = np.ascontiguousarray(rows, np.int64)
    view = rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()
    _, first, inverse = np.unique(view, return_index=True, return_inverse=True)
    return rows[first], inverse.reshape(-1)


def _indexed(vertices: np.ndarray, triangles: np.ndarray, uvs: np.ndarray):
    """One vertex per distinct (position, UV) corner: UV seams split vertices, nothing else does."""
    corners = np.column_stack([triangles.reshape(-1), np.round(uvs.reshape(-1, 2) * 2 ** 20).astype(np.int64)])
    unique, inverse = _rows_unique(corners)
    positions = vertices[unique[:, 0]]
    uv = unique[:, 1:].astype(np.float64) / 2 ** 20
    return positions, uv, inverse.reshape(-1, 3)


def decimate(vertices: np.ndarray, triangles: np.ndarray, budget: int):
    """(cell vertices (k, 3), kept triangles (m, 3) as indices of them, kept triangles mask, cell
    size) with at most `budget` triangles: the vertices of each cell of a grid merged into one
    at their mean (so the decimated surface is welded: one vertex a cell, not one per original
    vertex at the same place), collapsed triangles dropped. The first cell is the one that leaves
    a surface of this area about budget / 2 vertices; it grows by 1.25 until it fits."""
    vertices = np.asarray(vertices, np.float64)
    triangles = np.asarray(triangles, np.int64)
    corners = vertices[triangles]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1).sum()
    cell = max(np.sqrt(area / (budget / 2)), float(np.ptp(vertices, axis=0).max()) / 4096 or 1.0)
    origin = vertices.min(axis=0)
    while True:
        cluster = _cells(vertices, origin, cell)
        t = cluster[triangles]
        keep = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
        if keep.sum() <= budget:
            break
        cell *= 1.25
    used, index = np.unique(t[keep], return_inverse=True)
    sums = np.zeros((cluster.max() + 1, 3))
    np.add.at(sums, cluster, vertices)
    means = sums / np.bincount(cluster)[:, None]
    return means[used], index.reshape(-1, 3), keep, cell


def _cells(vertices: np.ndarray, origin: np.ndarray, cell: float) -> np.ndarray:
    """Each vertex's grid cell as one id, 0..k-1 (k the cells with a vertex), from one int64 key a
    cell (several times faster than unique rows of three indices; decimate's cell spans at most
    4097 cells a side, so the key fits easily)."""
    index = np.floor((vertices - origin) / cell).astype(np.int64)
    ny, nz = int(index[:, 1].max()) + 1, int(index[:, 2].max()) + 1
    _, cluster = np.unique((index[:, 0] * ny + index[:, 1]) * nz + index[:, 2], return_inverse=True)
    return cluster.reshape(-1)


def _reduce_texture(texture: np.ndarray, limit: int):
    """A NaN-aware block mean down to at most `limit` texels a side (factor 1: unchanged)."""
    h, w = texture.shape
    factor = max(1, int(np.ceil(max(h, w) / limit)))
    if factor == 1:
        return texture, 1
    hh, ww = h // factor * factor, w // factor * factor
    blocks = texture[:hh, :ww].reshape(hh // factor, factor, ww // factor, factor)
    with warnings.catch_warnings():  # a block no view saw is NaN, as its texels are
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(blocks, axis=(1, 3)).astype(np.float32), factor


def viewer_payload(vertices, triangles, uvs, components, texture, component_names: dict, styles: dict,
                   anomalies: list, units: str, vmin: float, vmax: float, cmap_rgb: np.ndarray) -> dict:
    """What the page needs, as {"meta": json-able dict, "blob": bytes}.

    vertices (n, 3) world; triangles (m, 3); uvs (m, 3, 2) per corner; components (m,) ids;
    texture (h, w) in Blender row order (row 0 at v = 0), NaN where no view saw the texel;
    component_names {id: name}; styles from svg_charts.component_styles; cmap_rgb (256, 3) in 0..1.
    """
    vertices = np.asarray(vertices, np.float64)
    triangles = np.asarray(triangles, np.int64)
    uvs = np.asarray(uvs, np.float64)
    components = np.asarray(components, np.int64)
    texture, factor = _reduce_texture(np.asarray(texture, np.float32), MAX_TEXTURE)
    texture_note = [f"The temperature texture is shown at 1/{factor} of its resolution (means of {factor}x{factor} "
                    f"texels), {texture.shape[1]}x{texture.shape[0]}; temperature.exr has every texel."] \
        if factor > 1 else []
    full, budget = len(triangles), MAX_TRIANGLES
    while True:  # a mesh whose UV charts split most vertices needs fewer triangles for the same bytes
        v, t, u, c, notes = vertices, triangles, uvs, components, []
        if full > budget:
            v, t, keep, cell = decimate(vertices, triangles, budget)
            u, c = uvs[keep], components[keep]
            notes.append(f"The mesh is shown decimated, {len(t):,} of its {full:,} triangles (vertices merged on a "
                         f"{cell * 100:.1f} cm grid); the statistics above come from the full twin.")
        order = np.argsort(c, kind="stable")
        t, u, c = t[order], u[order], c[order]
        positions, uv, index = _indexed(v, t, u)
        payload = _pack("mesh", positions, uv, index.ravel(), np.repeat(c, 3), texture, component_names, styles,
                        anomalies, units, vmin, vmax, cmap_rgb, notes + texture_note)
        if len(payload["blob"]) <= MAX_BYTES or len(t) < 1000:
            break
        mesh_bytes = len(payload["blob"]) - texture.size * 2
        budget = int(min(budget, len(t)) * 0.9 * (MAX_BYTES - texture.size * 2) / mesh_bytes)
    payload["meta"].update(triangles=int(len(t)), full_triangles=int(full))
    return payload


def point_payload(xyz, values, components, component_names: dict, styles: dict, anomalies: list, units: str,
                  vmin: float, vmax: float, cmap_rgb: np.ndarray, budget: int = MAX_POINTS) -> dict:
    """A point twin for the page: the points (a seeded random subset over `budget`, with a note)
    drawn as round points, each point's value in a texel of its own (the mesh's pick pass and
    lookup serve both: the texel index is the point's)."""
    xyz = np.asarray(xyz, np.float64)
    values = np.asarray(values, np.float32)
    components = np.asarray(components, np.int64)
    notes, full = [], len(xyz)
    keep = np.arange(full)
    if full > budget:
        keep = np.sort(np.random.default_rng(0).choice(full, budget, replace=False))
        notes.append(f"{budget:,} of the twin's {full:,} points are shown (a random subset); the statistics above "
                     f"and points.ply have them all.")
    xyz, values, components = xyz[keep], values[keep], components[keep]
    order = np.argsort(components, kind="stable")
    width = int(min(len(xyz), 4096))
    height = int(np.ceil(len(xyz) / width))
    texture = np.full(width * height, np.nan, np.float32)
    texture[:len(xyz)] = values
    k = np.arange(len(xyz))
    uv = np.column_stack([(k % width + 0.5) / width, (k // width + 0.5) / height])
    payload = _pack("points", xyz, uv, order, components[order], texture.reshape(height, width), component_names,
                    styles, anomalies, units, vmin, vmax, cmap_rgb, notes)
    payload["meta"].update(points=int(len(xyz)), full_points=int(full))
    payload["point_index"] = keep  # shown point k is the twin's point keep[k]
    return payload


def _pack(kind, positions, uv, index, index_components, texture, component_names, styles, anomalies, units, vmin,
          vmax, cmap_rgb, notes) -> dict:
    """The page's bytes (positions, UVs, the draw order, the 16-bit temperatures) and their layout,
    with the draw ranges of each component (index sorted by component)."""
    centre = (positions.min(axis=0) + positions.max(axis=0)) / 2
    local = (positions - centre).astype(np.float32)  # float32 in the GPU: large CRS coordinates would lose cm
    finite = np.isfinite(texture)
    t_lo = float(texture[finite].min()) if finite.any() else 0.0
    t_hi = float(texture[finite].max()) if finite.any() else 1.0
    step = max(t_hi - t_lo, 1e-6) / 65534
    quantised = np.zeros(texture.shape, np.uint16)  # 0: no data
    quantised[finite] = np.rint((texture[finite] - t_lo) / step).astype(np.uint16) + 1
    groups = []
    ids, starts = np.unique(index_components, return_index=True)
    ends = list(starts[1:]) + [len(index_components)]
    for cid, a, b in zip(ids, starts, ends):
        name = component_names.get(int(cid), f"component {int(cid)}")
        style = styles.get(name, {"colour": "#888888"})
        groups.append({"name": name, "first": int(a), "count": int(b - a), "colour": style["colour"]})
    parts = [("positions", local.ravel()), ("uvs", np.asarray(uv, np.float32).ravel()),
             ("indices", np.asarray(index, np.uint32).ravel()), ("texture", quantised.ravel())]
    blob, layout, offset = bytearray(), {}, 0
    for name, arr in parts:
        data = arr.tobytes()
        pad = (-offset) % 4
        blob += b"\0" * pad
        offset += pad
        layout[name] = {"offset": offset, "length": int(arr.size)}
        blob += data
        offset += len(data)
    meta = {"kind": kind, "layout": layout, "groups": groups,
            "texture": {"width": int(texture.shape[1]), "height": int(texture.shape[0]), "min": t_lo, "step": step},
            "centre": [float(c) for c in centre], "radius": float(np.linalg.norm(local, axis=1).max() or 1.0),
            "point_px": 6 if len(local) < 20_000 else 3 if len(local) < 200_000 else 2,
            "units": units, "range": [float(vmin), float(vmax)],
            "colormap": [f"#{int(r):02x}{int(g):02x}{int(b):02x}"
                         for r, g, b in np.rint(np.clip(cmap_rgb, 0, 1) * 255)],
            "anomalies": [{"name": a["name"], "kind": a["kind"], "component": a["component"],
                           "centroid": [float(c) - float(o) for c, o in zip(a["centroid"], centre)],
                           "peak": a["peak_c"], "area": a["area_m2"]} for a in anomalies],
            "notes": notes}
    return {"meta": meta, "blob": bytes(blob)}


def viewer_section(payload: dict | None) -> str:
    """The report's 3D section: canvas, legend, component toggles, anomaly list, and the script."""
    if payload is None:
        return ""
    meta = payload["meta"]
    notes = "".join(f"<p class=\"note\">{escape(n)}</p>" for n in meta["notes"])
    data = base64.b64encode(payload["blob"]).decode("ascii")
    meta_json = json.dumps(meta).replace("</", "<\\/")
    return f"""<h2>The twin in 3D</h2>
<div id="twin3d"><div class="viewer-wrap"><canvas id="twin-canvas" width="760" height="520"></canvas>
<div id="twin-readout" class="readout">Point at the twin to read its temperature.</div>
<div id="twin-legend"></div></div>
<div class="viewer-side"><h3>Components</h3><div id="twin-components"></div>
<h3>Anomalies</h3><ol id="twin-anomalies"></ol></div></div>
<p class="note">Drag to turn, wheel to zoom, shift-drag (or right-drag) to pan, double-click to reset. The reading
is the fused temperature of the {"point" if meta["kind"] == "points" else "texel"} under the pointer, from the
values embedded in this page (not from the colours). Anomalies: numbered markers; click one in the list to centre
on it.</p>{notes}
<script type="application/json" id="twin-meta">{meta_json}</script>
<script type="application/octet-stream" id="twin-data">{data}</script>
<script>{VIEWER_JS}</script>"""


VIEWER_CSS = """
#twin3d { display: flex; gap: 16px; align-items: flex-start; flex-wrap: wrap; }
.viewer-wrap { position: relative; }
#twin-canvas { border: 1px solid #ccc; background: #1e1e1e; cursor: grab; touch-action: none; display: block; }
.readout { font: 13px/1.4 ui-monospace, monospace; margin-top: 4px; min-height: 1.4em; }
#twin-legend { margin-top: 4px; }
.viewer-side { flex: 1 1 200px; min-width: 0; font-size: 13px; }
.marker { position: absolute; font: 600 11px/1 system-ui, sans-serif; color: #fff; background: #0a7fa8;
  border-radius: 8px; padding: 2px 5px; pointer-events: none; transform: translate(8px, -50%); }
.viewer-side h3 { font-size: 14px; margin: 4px 0; }
.viewer-side label { display: block; }
.swatch { display: inline-block; width: 11px; height: 11px; margin-right: 6px; vertical-align: -1px;
  border: 1px solid #0003; }
#twin-anomalies li { cursor: pointer; }
"""

VIEWER_JS = r"""
(function () {
  "use strict";
  const meta = JSON.parse(document.getElementById("twin-meta").textContent);
  const canvas = document.getElementById("twin-canvas");
  const readout = document.getElementById("twin-readout");
  const api = { ready: false, meta: meta };
  window.thermalViewer = api;
  const gl = canvas.getContext("webgl2", { antialias: true, preserveDrawingBuffer: true });
  if (!gl) { readout.textContent = "This browser has no WebGL 2: the 3D view is not available."; return; }

  const raw = atob(document.getElementById("twin-data").textContent.trim());
  const bytes = new Uint8Array(raw.length);
  for (let i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
  const L = meta.layout;
  const positions = new Float32Array(bytes.buffer, L.positions.offset, L.positions.length);
  const uvs = new Float32Array(bytes.buffer, L.uvs.offset, L.uvs.length);
  const indices = new Uint32Array(bytes.buffer, L.indices.offset, L.indices.length);
  const q = new Uint16Array(bytes.buffer, L.texture.offset, L.texture.length);
  const TW = meta.texture.width, TH = meta.texture.height;
  const POINTS = meta.kind === "points";  // a point twin: each point's value has a texel of its own
  // the temperatures themselves, as Float32Array: what the pointer reads
  const temperature = new Float32Array(q.length);
  for (let i = 0; i < q.length; i++) temperature[i] = q[i] ? meta.texture.min + (q[i] - 1) * meta.texture.step : NaN;
  api.temperature = temperature;

  const hex = (h) => [parseInt(h.slice(1, 3), 16), parseInt(h.slice(3, 5), 16), parseInt(h.slice(5, 7), 16)];
  const ramp = meta.colormap.map(hex);
  const [vmin, vmax] = meta.range;
  const colours = new Uint8Array(TW * TH * 4);
  for (let i = 0; i < temperature.length; i++) {
    const t = temperature[i];
    let c = [128, 128, 128];
    if (!Number.isNaN(t)) {
      const k = Math.min(255, Math.max(0, Math.floor((t - vmin) / (vmax - vmin) * 256)));
      c = ramp[k];
    }
    colours.set([c[0], c[1], c[2], 255], i * 4);
  }

  function shader(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }
  function program(vs, fs) {
    const p = gl.createProgram();
    gl.attachShader(p, shader(gl.VERTEX_SHADER, vs));
    gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    return p;
  }
  const VS = `#version 300 es
  in vec3 position; in vec2 uv; uniform mat4 mvp; uniform float pointSize; out vec2 vuv;
  void main() { vuv = uv; gl_Position = mvp * vec4(position, 1.0); gl_PointSize = pointSize; }`;
  const ROUND = `uniform bool roundPoints;
  void disc() { if (roundPoints) { vec2 d = gl_PointCoord - 0.5; if (dot(d, d) > 0.25) discard; } }`;
  const colourProgram = program(VS, `#version 300 es
  precision highp float; in vec2 vuv; uniform sampler2D tex; out vec4 colour; ${ROUND}
  void main() { disc(); colour = texture(tex, vuv); }`);
  // the pick pass: the texel index in RGB (24 bits), 1 + the component's group in alpha (0: nothing)
  const pickProgram = program(VS, `#version 300 es
  precision highp float; precision highp int; in vec2 vuv; uniform ivec2 size; uniform int group; out vec4 colour;
  ${ROUND}
  void main() {
    disc();
    ivec2 t = clamp(ivec2(floor(vuv * vec2(size))), ivec2(0), size - 1);
    int i = t.y * size.x + t.x;
    colour = vec4(float(i & 255), float((i >> 8) & 255), float((i >> 16) & 255), float(group + 1)) / 255.0;
  }`);
  const markerProgram = program(`#version 300 es
  in vec3 position; uniform mat4 mvp; void main() { gl_Position = mvp * vec4(position, 1.0); gl_PointSize = 14.0; }`,
  `#version 300 es
  precision highp float; out vec4 colour;
  void main() { vec2 d = gl_PointCoord - 0.5; float r = length(d); if (r > 0.5) discard;
    colour = r > 0.32 ? vec4(1.0) : vec4(0.1, 0.8, 1.0, 1.0); }`);

  const vao = gl.createVertexArray();
  gl.bindVertexArray(vao);
  function attribute(name, data, size) {
    const b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    for (const p of [colourProgram, pickProgram]) {
      const loc = gl.getAttribLocation(p, name);
      if (loc >= 0) { gl.enableVertexAttribArray(loc); gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0); }
    }
  }
  // both programs are linked with the same attribute order: position 0, uv 1
  for (const p of [colourProgram, pickProgram, markerProgram]) {  // one attribute layout for every program
    gl.bindAttribLocation(p, 0, "position");
    gl.bindAttribLocation(p, 1, "uv");
    gl.linkProgram(p);
  }
  attribute("position", positions, 3);
  attribute("uv", uvs, 2);
  const ebo = gl.createBuffer();
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ebo);
  gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, indices, gl.STATIC_DRAW);
  gl.bindVertexArray(null);

  const tex = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_2D, tex);
  gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
  gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, TW, TH, 0, gl.RGBA, gl.UNSIGNED_BYTE, colours);  // row 0 at v = 0
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);

  const markerVao = gl.createVertexArray();
  gl.bindVertexArray(markerVao);
  const markerBuf = gl.createBuffer();
  gl.bindBuffer(gl.ARRAY_BUFFER, markerBuf);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(meta.anomalies.flatMap((a) => a.centroid)), gl.STATIC_DRAW);
  gl.enableVertexAttribArray(0);
  gl.vertexAttribPointer(0, 3, gl.FLOAT, false, 0, 0);
  gl.bindVertexArray(null);

  // the pick target: same size as the canvas
  const fbo = gl.createFramebuffer(), pickColour = gl.createRenderbuffer(), pickDepth = gl.createRenderbuffer();
  gl.bindRenderbuffer(gl.RENDERBUFFER, pickColour);
  gl.renderbufferStorage(gl.RENDERBUFFER, gl.RGBA8, canvas.width, canvas.height);
  gl.bindRenderbuffer(gl.RENDERBUFFER, pickDepth);
  gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT24, canvas.width, canvas.height);
  gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
  gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.RENDERBUFFER, pickColour);
  gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, pickDepth);
  gl.bindFramebuffer(gl.FRAMEBUFFER, null);

  // orbit camera around a target, z up (the reconstruction's up after georeferencing; else the mesh's)
  const R = meta.radius;
  const home = { azimuth: -Math.PI / 2, elevation: 0.25, distance: 2.6 * R, target: [0, 0, 0] };
  if (meta.home_from) {  // from where the thermal cameras were, on average (the preview's view)
    const [hx, hy, hz] = meta.home_from, l = Math.hypot(hx, hy, hz);
    if (l > 0) {
      home.azimuth = Math.atan2(hy, hx);
      home.elevation = Math.max(0.2, Math.min(1.4, Math.asin(hz / l)));  // a little from above: roof and ground show
    }
  }
  let view = JSON.parse(JSON.stringify(home));
  const visible = meta.groups.map(() => true);

  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function eye() {
    const ce = Math.cos(view.elevation);
    return [view.target[0] + view.distance * ce * Math.cos(view.azimuth),
            view.target[1] + view.distance * ce * Math.sin(view.azimuth),
            view.target[2] + view.distance * Math.sin(view.elevation)];
  }
  function matrices() {  // column-major, as WebGL takes them
    const e = eye(), f = norm(sub(view.target, e));
    const s = norm(cross(f, [0, 0, 1])), u = cross(s, f);
    const viewM = [s[0], u[0], -f[0], 0, s[1], u[1], -f[1], 0, s[2], u[2], -f[2], 0,
                   -dot(s, e), -dot(u, e), dot(f, e), 1];
    const near = Math.max(view.distance - 2 * R, view.distance * 0.01), far = view.distance + 2 * R;
    const fy = 1 / Math.tan((40 * Math.PI / 180) / 2), aspect = canvas.width / canvas.height;
    const proj = [fy / aspect, 0, 0, 0, 0, fy, 0, 0, 0, 0, (far + near) / (near - far), -1,
                  0, 0, 2 * far * near / (near - far), 0];
    const m = new Array(16).fill(0);
    for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++)
      for (let k = 0; k < 4; k++) m[c * 4 + r] += proj[k * 4 + r] * viewM[c * 4 + k];
    return { mvp: m, eye: e };
  }

  function drawMesh(p, pick) {
    const { mvp } = matrices();
    gl.useProgram(p);
    gl.uniformMatrix4fv(gl.getUniformLocation(p, "mvp"), false, new Float32Array(mvp));
    gl.uniform1f(gl.getUniformLocation(p, "pointSize"), meta.point_px);
    gl.uniform1i(gl.getUniformLocation(p, "roundPoints"), POINTS ? 1 : 0);
    if (pick) gl.uniform2i(gl.getUniformLocation(p, "size"), TW, TH);
    else {
      gl.activeTexture(gl.TEXTURE0);
      gl.bindTexture(gl.TEXTURE_2D, tex);
      gl.uniform1i(gl.getUniformLocation(p, "tex"), 0);
    }
    gl.bindVertexArray(vao);
    meta.groups.forEach((g, i) => {
      if (!visible[i]) return;
      if (pick) gl.uniform1i(gl.getUniformLocation(p, "group"), i);
      gl.drawElements(POINTS ? gl.POINTS : gl.TRIANGLES, g.count, gl.UNSIGNED_INT, g.first * 4);
    });
    gl.bindVertexArray(null);
    return mvp;
  }
  function draw() {
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(0.118, 0.118, 0.118, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    const mvp = drawMesh(colourProgram, false);
    if (meta.anomalies.length) {
      gl.disable(gl.DEPTH_TEST);  // markers stay visible behind the surface they sit on
      gl.useProgram(markerProgram);
      gl.uniformMatrix4fv(gl.getUniformLocation(markerProgram, "mvp"), false, new Float32Array(mvp));
      gl.bindVertexArray(markerVao);
      gl.drawArrays(gl.POINTS, 0, meta.anomalies.length);
      gl.bindVertexArray(null);
    }
    placeMarkers(mvp);
    api.mvp = mvp;
    api.eye = matrices().eye;
  }

  // the anomalies' numbers beside their markers (HTML over the canvas: crisp text, selectable)
  const wrap = canvas.parentElement;
  const labels = meta.anomalies.map((a, k) => {
    const span = document.createElement("span");
    span.className = "marker";
    span.textContent = String(k + 1);
    span.title = a.name;
    wrap.append(span);
    return span;
  });
  function placeMarkers(m) {
    meta.anomalies.forEach((a, k) => {
      const [x, y, z] = a.centroid;
      const w = m[3] * x + m[7] * y + m[11] * z + m[15];
      const cx = (m[0] * x + m[4] * y + m[8] * z + m[12]) / w, cy = (m[1] * x + m[5] * y + m[9] * z + m[13]) / w;
      const inside = w > 0 && Math.abs(cx) <= 1 && Math.abs(cy) <= 1;
      labels[k].style.display = inside ? "" : "none";
      labels[k].style.left = `${(cx + 1) / 2 * canvas.clientWidth + canvas.offsetLeft}px`;
      labels[k].style.top = `${(1 - cy) / 2 * canvas.clientHeight + canvas.offsetTop}px`;
    });
  }

  function pick(x, y) {  // canvas pixel (0, 0 top left) -> what the surface holds there
    const px = Math.floor(x), py = Math.floor(y);
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(0, 0, 0, 0);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    drawMesh(pickProgram, true);
    const out = new Uint8Array(4);
    gl.readPixels(px, canvas.height - 1 - py, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, out);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    if (out[3] === 0) return { pixel: [px, py], texel: null };
    const i = out[0] | (out[1] << 8) | (out[2] << 16);
    return { pixel: [px, py], texel: [i % TW, Math.floor(i / TW)], index: i, temperature: temperature[i],
             component: meta.groups[out[3] - 1].name };
  }
  api.pick = pick;

  function show(hit) {
    readout.dataset.pixel = hit.pixel.join(",");
    if (!hit.texel) {
      readout.textContent = "Point at the twin to read its temperature.";
      delete readout.dataset.texel; delete readout.dataset.temperature; delete readout.dataset.index;
      return;
    }
    readout.dataset.texel = hit.texel.join(",");
    readout.dataset.index = String(hit.index);
    readout.dataset.temperature = Number.isNaN(hit.temperature) ? "NaN" : hit.temperature.toPrecision(7);
    const where = POINTS ? `point ${hit.index}` : `texel (${hit.texel.join(", ")})`;
    readout.textContent = Number.isNaN(hit.temperature)
      ? `${hit.component}: no view saw this ${POINTS ? "point" : "texel"} (${where})`
      : `${hit.temperature.toFixed(2)} ${meta.units}  ${hit.component}, ${where}`;
  }

  // legend: the colour map over the report's display range
  const legend = document.getElementById("twin-legend");
  const stops = meta.colormap.filter((_, i) => i % 32 === 0 || i === 255)
    .map((c, i, all) => `${c} ${(100 * i / (all.length - 1)).toFixed(1)}%`).join(", ");
  legend.innerHTML = `<div style="width:760px;height:14px;background:linear-gradient(to right, ${stops})"></div>` +
    `<div style="display:flex;justify-content:space-between;width:760px;font-size:12px">` +
    [0, 1, 2, 3, 4].map((k) => `<span>${(vmin + k * (vmax - vmin) / 4).toFixed(1)} ${meta.units}</span>`).join("") +
    `</div><div style="font-size:12px"><span class="swatch" style="background:#808080"></span>` +
    `no view saw the ${POINTS ? "point" : "texel"}</div>`;

  const list = document.getElementById("twin-components");
  meta.groups.forEach((g, i) => {
    const label = document.createElement("label");
    const box = document.createElement("input");
    box.type = "checkbox"; box.checked = true; box.dataset.component = g.name;
    box.addEventListener("change", () => { visible[i] = box.checked; draw(); });
    const sw = document.createElement("span");
    sw.className = "swatch"; sw.style.background = g.colour;
    label.append(box, sw, document.createTextNode(g.name));
    list.append(label);
  });
  const anomalyList = document.getElementById("twin-anomalies");
  meta.anomalies.forEach((a) => {
    const li = document.createElement("li");
    li.textContent = `${a.name}: ${a.kind}, ${a.component}, peak ${a.peak.toFixed(2)} ${meta.units}, ` +
      `${a.area.toFixed(2)} m2`;
    li.addEventListener("click", () => { view.target = a.centroid.slice(); view.distance = 0.8 * R; draw(); });
    anomalyList.append(li);
  });
  if (!meta.anomalies.length) anomalyList.outerHTML = "<p>None.</p>";

  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointerup", () => { drag = null; });
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("pointermove", (e) => {
    const rect = canvas.getBoundingClientRect();
    const x = (e.clientX - rect.left - canvas.clientLeft) * canvas.width / canvas.clientWidth;  // inside the border
    const y = (e.clientY - rect.top - canvas.clientTop) * canvas.height / canvas.clientHeight;
    if (drag) {
      const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag.x = e.clientX; drag.y = e.clientY;
      if (drag.pan) {
        const { eye: ey } = matrices(), f = norm(sub(view.target, ey)), s = norm(cross(f, [0, 0, 1])), u = cross(s, f);
        const k = view.distance / canvas.height;
        view.target = view.target.map((t, j) => t - dx * k * s[j] + dy * k * u[j]);
      } else {
        view.azimuth -= dx * 0.01;
        view.elevation = Math.max(-1.5, Math.min(1.5, view.elevation + dy * 0.01));
      }
      draw();
    }
    show(pick(x, y));
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    view.distance = Math.max(0.05 * R, Math.min(20 * R, view.distance * Math.exp(e.deltaY * 0.001)));
    draw();
  }, { passive: false });
  canvas.addEventListener("dblclick", () => { view = JSON.parse(JSON.stringify(home)); draw(); });
  draw();
  api.ready = true;
})();
"""
