"""A sequence twin in Blender: the mesh of a `thermal sequence` folder wearing, in false colour,
the frame under the timeline cursor (or its rise over the cold image, or a processed map), gathered
from the position's stored frames through its taps as the timeline moves; Snapshot keeps what is shown as an image;
the curve T(t) of a texel, raw and TSR-reconstructed, beside the sound-area reference.
"""

from __future__ import annotations

import json
from pathlib import Path

import bpy
import numpy as np
from bpy.app.handlers import persistent

from ..base.errors import InputError
from ..io.outputs import display_range, read_exr
from . import review
from .transaction import new_ids_since, remove_ids, snapshot_ids

SEQUENCE_IMAGE = "Thermal Sequence"
FOLDER_KEY = "thermal_sequence_folder"
CHUNK_CACHE_BYTES = 256 << 20  # h5py's chunk cache per open stack: scrubbing re-reads the same chunks
_open = {}  # path -> sequences.Stack kept open while the twin is shown (reopened after a file load)


def read_sequence_report(folder: Path) -> dict:
    path = Path(folder) / "report.json"
    if not path.is_file():
        raise InputError("no report.json here: a sequence twin is a folder that thermal sequence wrote", folder)
    report = json.loads(path.read_text())
    if report.get("kind") != "sequence":
        raise InputError("this folder is not a thermal sequence output (its report.json has no sequence)", path)
    return report


def _stack(folder: Path, name: str):
    """The position's stored stack (sequences.Stack), kept open while the twin is shown."""
    from ..sequences.frames import Stack

    path = str(Path(folder) / f"{name}.h5")
    stack = _open.get(path)
    if stack is None or not stack.valid:
        if not Path(path).is_file():
            raise InputError("the position's stack is missing (run thermal sequence again)", path)
        stack = _open[path] = Stack(Path(path), chunk_cache=CHUNK_CACHE_BYTES)
    return stack


def _stack_fixed(folder: Path, name: str):
    """(texels, cold, times, resolution) of a position's stack (read once when it is opened)."""
    stack = _stack(folder, name)
    return stack.texels, stack.cold, stack.times, stack.resolution


def close_stacks():
    for stack in _open.values():
        stack.close()
    _open.clear()


def sequence_target(scene):
    for obj in scene.objects:
        if obj.type == "MESH" and obj.get(FOLDER_KEY):
            return obj
    return None


def add_sequence_twin(scene, folder) -> object:
    """Import the folder's mesh as the sequence twin, list its positions, and show frame 0; all or
    nothing (a bad folder leaves the scene as it was)."""
    from .mesh_import import import_mesh

    folder = Path(folder)
    report = read_sequence_report(folder)
    mesh_file = next((folder / n for n in report.get("files", {}) if n.startswith("mesh.")), None)
    if mesh_file is None or not mesh_file.is_file():
        raise InputError("the sequence folder has no mesh file (run thermal sequence again)", folder)
    before = snapshot_ids()
    try:
        (obj,) = import_mesh(mesh_file, "Sequence Twin", split=False)[:1]
        obj.name = f"{report.get('name') or 'Sequence'} twin"
        obj[FOLDER_KEY] = str(folder.resolve())
        s = scene.thermal
        s.sequence_positions.clear()
        longest = 0
        for rec in report["positions"]:
            item = s.sequence_positions.add()
            item.name = rec["name"]
            stack = _stack(folder, rec["name"])
            times = stack.times
            item.frames = len(times)
            item.rate_hz = float(1.0 / np.mean(np.diff(times))) if len(times) > 1 else 1.0
            sample = stack.values(slice(None, None, max(1, len(times) // 16)))
            item.display_min, item.display_max = (float(v) for v in np.nanpercentile(sample, [2, 98]))
            longest = max(longest, len(times))
        s.sequence_folder = str(folder.resolve())
        s.sequence_maps_json = json.dumps(sorted(report.get("maps", {})))
        th = report.get("thermography", {})
        freqs = sorted({m.split("_")[-1] for m in report.get("maps", {}) if m.startswith("ppt_phase_")})
        s.sequence_processing = (", ".join(report.get("processes", [])) + f"; TSR order {th.get('tsr_order')}"
                                 + (f"; PPT at {', '.join(freqs)}" if freqs else "")
                                 + f"; defects beyond {th.get('defect_z')} robust sigmas")
        s.sequence_position = 0
        scene.frame_start, scene.frame_end = 0, max(longest - 1, 0)
        first = s.sequence_positions[0]
        scene.render.fps = max(1, int(round(first.rate_hz)))
        scene.frame_set(0)
        show_sequence(scene)
        return obj
    except BaseException:
        remove_ids(new_ids_since(before))
        raise


def shown_values(scene) -> tuple[np.ndarray, float, float, str]:
    """(texture in Blender rows, vmin, vmax, label) of what the sequence twin shows now."""
    s = scene.thermal
    folder = Path(s.sequence_folder)
    if s.sequence_display == "MAP":
        name = s.sequence_map
        if name == "NONE":
            raise InputError("the sequence has no processed map", folder)
        texture = read_exr(folder / f"{name}.exr")
        vmin, vmax = display_range(texture)
        return texture, vmin, vmax, name
    pos = s.sequence_positions[min(s.sequence_position, len(s.sequence_positions) - 1)]
    texels, cold, times, res = _stack_fixed(folder, pos.name)
    frame = int(np.clip(scene.frame_current, 0, pos.frames - 1))
    values = _stack(folder, pos.name).values(frame)[0]
    vmin, vmax = pos.display_min, pos.display_max  # frames: one range for the record (it cools down)
    if s.sequence_display == "RISE":  # the rise: this frame's own range (the contrast, at any time)
        values = values - cold
        finite = values[np.isfinite(values)]
        vmin, vmax = (float(v) for v in np.percentile(finite, [2, 99.8])) if finite.size else (0.0, 1.0)
        vmax = max(vmax, vmin + 0.05)  # a defect covers a few per cent of the surface: keep it in range
    texture = np.full(res * res, np.nan, np.float32)
    texture[texels] = values
    return texture.reshape(res, res), vmin, vmax, f"{pos.name} frame {frame} (t = {times[frame]:+.2f} s)"


def show_sequence(scene):
    """Put what the settings say on the sequence twin (its review material samples SEQUENCE_IMAGE)."""
    target = sequence_target(scene)
    if target is None or not scene.thermal.sequence_folder or not len(scene.thermal.sequence_positions):
        return None
    texture, vmin, vmax, label = shown_values(scene)
    image = review.float_image(SEQUENCE_IMAGE, texture)
    image.use_fake_user = True
    review.show_review(target, image, vmin, vmax, target.data.uv_layers.active.name)
    scene.thermal.last_result = label
    return label


def snapshot(scene) -> object:
    """What the twin shows now, kept as an image of its own (packed into the .blend)."""
    texture, _, _, label = shown_values(scene)
    image = review.float_image(f"Snapshot {label}", texture)
    image.use_fake_user = True
    image.pack()
    return image


@persistent
def on_frame_change(scene, depsgraph=None):
    if scene.thermal.sequence_folder and scene.thermal.sequence_display != "MAP" and sequence_target(scene):
        try:
            show_sequence(scene)
        except InputError as exc:  # a moved folder: say so once in the panel, never a traceback per frame
            scene.thermal.last_result = str(exc)


@persistent
def on_load(_dummy=None):
    close_stacks()


@persistent
def on_undo_redo(*_):
    """Undo and Redo put back the frame and the display settings, but the sequence image holds what
    was drawn last (scrubbing rewrites it without an undo step): draw what the settings say again."""
    scene = bpy.context.scene
    if scene is not None and scene.thermal.sequence_folder and sequence_target(scene):
        try:
            show_sequence(scene)
        except InputError as exc:
            scene.thermal.last_result = str(exc)


def texel_curve(scene, texel: int, order: int) -> dict:
    """T(t) of one texel (Blender-row texture index) for every position that sees it: raw, the
    TSR reconstruction, and the position's sound-area reference (all as rises over the cold image)."""
    from ..sequences.thermography import TSR, post_flash

    s = scene.thermal
    folder = Path(s.sequence_folder)
    out = {}
    for pos in s.sequence_positions:
        stack = _stack(folder, pos.name)
        row = np.flatnonzero(stack.texels == texel)
        if not row.size:
            continue
        times = stack.times
        keep = post_flash(times)
        rise = stack.texel_series(int(row[0])) - float(stack.cold[int(row[0])])
        tsr = TSR(times[keep], order)
        fitted = tsr.reconstructed(tsr.fit(rise[keep][None]))[0]
        out[pos.name] = {"times": times, "rise": rise, "fitted_times": times[keep], "fitted": fitted,
                         "reference": stack.reference}
    return out


def register_handlers():
    if on_frame_change not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(on_frame_change)
    if on_load not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(on_load)
    for handlers in (bpy.app.handlers.undo_post, bpy.app.handlers.redo_post):
        if on_undo_redo not in handlers:
            handlers.append(on_undo_redo)


def unregister_handlers():
    if on_frame_change in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.remove(on_frame_change)
    if on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(on_load)
    for handlers in (bpy.app.handlers.undo_post, bpy.app.handlers.redo_post):
        if on_undo_redo in handlers:
            handlers.remove(on_undo_redo)
    close_stacks()


def texel_at(obj, point_world, resolution: int) -> int:
    """The texture index (Blender rows) of the texel under a surface point of the twin."""
    from mathutils import Vector

    from .surface_sampling import uv_at

    local = obj.matrix_world.inverted() @ Vector(point_world)
    found, centre, _, face = obj.closest_point_on_mesh(local)
    if not found:
        raise InputError("no surface of the sequence twin there")
    uv = uv_at(obj, centre, face, obj.data.uv_layers.active)
    col = int(np.clip(np.floor(uv.x * resolution), 0, resolution - 1))
    row = int(np.clip(np.floor(uv.y * resolution), 0, resolution - 1))
    return row * resolution + col


def profile_sequence(scene, obj, point_world) -> dict:
    """The Point Profile of a sequence twin: the texel's curves, drawn into the profile chart image."""
    from ..report.charts import curve_chart
    from .point_profile import CHART_IMAGE

    report = read_sequence_report(Path(scene.thermal.sequence_folder))
    texel = texel_at(obj, point_world, int(report["resolution"]))
    curves = texel_curve(scene, texel, int(report.get("thermography", {}).get("tsr_order", 5)))
    if not curves:
        raise InputError("no position of the sequence sees this point")
    review.chart_image(CHART_IMAGE, curve_chart(curves, f"texel {texel}: rise over the cold image"))
    return curves
