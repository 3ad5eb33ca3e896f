"""Cycles baking with CameraLights: one view at a time into a float texture, streamed into fusion.

Per target: its UV map (or a new one when it has none; an existing map is never touched). Once
per bake, a POSITION and a NORMAL bake give each texel's world position and normal (for the
incidence angle, exactly, in float64). Then per view: only that projector renders, the targets'
materials are swapped for a plain diffuse bake material, one DIFFUSE direct bake (one sample at
the texel centre, margin 0, no clamping, no denoising, light threshold 0) writes (v w, w, B); the
read-back is decoded (value = R/G), filtered (seen, no-data, incidence) and streamed into the
accumulators. Afterwards the scene is as it was: materials, selection, visibility, render and
Cycles settings; a cancelled or failed bake also removes every image it made.
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..bake.edge_weights import pixel_rays
from ..bake.fusion import MODES, Fusion
from ..bake.projection import CameraField, TexelTiles, decode_samples, project_rows, texel_rows
from ..bake.view_stream import stream_views
from ..base.compiled import compiled_kernels
from ..base.errors import Cancelled, InputError
from ..inspection.components import ATTRIBUTE
from ..survey.schema import BakeSettings
from .chunks import chunk_count, chunk_in_view, image_extent, make_chunks
from .materials import emit, node_material
from .projectors import is_review, projectors, set_display
from .review import REVIEW_MODIFIER
from .selection import select_only, selected_objects
from .transaction import remove_ids

BAKE_MATERIAL = "Thermal Bake Target"
SCRATCH_IMAGE = "Thermal Bake Scratch"


@dataclass
class BakeResult:
    resolution: int
    covered: np.ndarray  # flat indices (Blender row order) of texels on the UV charts
    fusion: Fusion
    views: list
    timings: dict
    positions: np.ndarray  # (n_covered, 3)
    normals: np.ndarray  # (n_covered, 3)
    component: np.ndarray  # (n_covered,) component id of each texel (0: untagged)
    harmonisation: dict = field(default_factory=dict)  # report.json's "harmonisation" (Harmonisation.apply)

    def texture(self, values: np.ndarray, fill=np.nan) -> np.ndarray:
        """Scatter per-covered-texel values back into a (res, res) image, Blender row order."""
        out = np.full(self.resolution * self.resolution, fill, dtype=np.float32)
        out[self.covered] = values
        return out.reshape(self.resolution, self.resolution)


# --- keeping the user's scene intact ----------------------------------------------------------


_RENDER_KEYS = ("engine",)
_CYCLES_KEYS = ("device", "samples", "use_denoising", "use_adaptive_sampling", "light_sampling_threshold",
                "sample_clamp_direct", "sample_clamp_indirect", "max_bounces", "bake_type", "use_light_tree",
                "seed", "use_animated_seed")
_BAKE_KEYS = ("use_pass_direct", "use_pass_indirect", "use_pass_color", "margin", "use_clear", "target",
              "use_selected_to_active", "normal_space")


@contextlib.contextmanager
def preserved_scene(scene, targets):
    """Restore render/Cycles/bake settings, world, selection, visibility and materials on exit."""
    view_layer = bpy.context.view_layer
    saved = {
        "render": {k: getattr(scene.render, k) for k in _RENDER_KEYS},
        "cycles": {k: getattr(scene.cycles, k) for k in _CYCLES_KEYS if hasattr(scene.cycles, k)},
        "bake": {k: getattr(scene.render.bake, k) for k in _BAKE_KEYS},
        "world": scene.world,
        "selected": selected_objects(view_layer),
        "active": view_layer.objects.active,
        "hide_render": {o.name: o.hide_render for o in scene.objects},
        "materials": {o.name: [(s.link, s.material) for s in o.material_slots] for o in targets},
        "uv_active": {o.name: o.data.uv_layers.active_index for o in targets if o.data.uv_layers},
        "review": {o.name: is_review(o.data) for o in projectors(scene)},
        "review_modifiers": {(o.name, m.name): m.show_render for o in targets for m in o.modifiers
                             if m.name == REVIEW_MODIFIER},
    }
    prefs = _cycles_preferences()
    if prefs is not None:  # select_device() changes these for a GPU bake
        saved["device_type"] = prefs.compute_device_type
        saved["devices"] = {(d.id, d.type): d.use for d in prefs.devices}
    try:
        yield saved
    finally:
        _restore(scene, view_layer, targets, saved, prefs)


def _restore(scene, view_layer, targets, saved, prefs):
    """Put back everything preserved_scene saved. Each step runs even when another fails (a mesh
    without material slots once stopped the restore at its first step); the first failure is
    raised after all of them ran."""
    steps = [(f"materials of {obj.name}", lambda o=obj: _restore_materials(o, saved["materials"].get(o.name, [])))
             for obj in targets]
    steps += [(f"active UV map of {obj.name}",
               lambda o=obj: setattr(o.data.uv_layers, "active_index", saved["uv_active"][o.name]))
              for obj in targets if obj.name in saved["uv_active"]]
    steps += [(f"render.{k}", lambda k=k, v=v: setattr(scene.render, k, v)) for k, v in saved["render"].items()]
    steps += [(f"cycles.{k}", lambda k=k, v=v: setattr(scene.cycles, k, v)) for k, v in saved["cycles"].items()]
    steps += [(f"bake.{k}", lambda k=k, v=v: setattr(scene.render.bake, k, v)) for k, v in saved["bake"].items()]
    steps.append(("world", lambda: setattr(scene, "world", saved["world"])))
    steps += [(f"display of {name}", lambda n=name, r=review: set_display(scene.objects[n].data, r))
              for name, review in saved["review"].items()]
    steps += [(f"modifier {mod}",
               lambda o=obj, m=mod, v=shown: setattr(scene.objects[o].modifiers[m], "show_render", v))
              for (obj, mod), shown in saved["review_modifiers"].items()]
    steps += [(f"visibility of {o.name}", lambda o=o: setattr(o, "hide_render", saved["hide_render"][o.name]))
              for o in scene.objects if o.name in saved["hide_render"]]
    steps.append(("selection", lambda: _restore_selection(view_layer, saved)))
    if "device_type" in saved:
        steps.append(("Cycles devices", lambda: _restore_devices(prefs, saved)))
    failures = []
    for what, step in steps:
        try:
            step()
        except Exception as exc:  # keep restoring the rest
            failures.append((what, exc))
    if failures:
        what, exc = failures[0]
        raise RuntimeError(f"the scene could not be fully restored ({what}: {exc})") from exc


def _restore_selection(view_layer, saved):
    for o in view_layer.objects:
        o.select_set(False)
    for o in saved["selected"]:
        if o.name in view_layer.objects:
            o.select_set(True)
    view_layer.objects.active = saved["active"]


def _cycles_preferences():
    addon = bpy.context.preferences.addons.get("cycles")
    return addon.preferences if addon is not None else None


def _restore_devices(prefs, saved):
    prefs.compute_device_type = saved["device_type"]
    for d in prefs.devices:
        if (d.id, d.type) in saved["devices"]:
            d.use = saved["devices"][(d.id, d.type)]


def _hidden_while_baking(obj, target) -> bool:
    """Everything that could add light or is not a surface: lights (projectors are shown one at a
    time), point clouds and other non-mesh geometry, meshes turned into points by geometry nodes.
    Plain meshes stay: they are occluders, but for the review's legend plane (in the "Review"
    collection, in front of the review camera), which is not part of the surveyed scene."""
    if obj == target:
        return False
    if obj.type != "MESH" or any(c.get("thermal_kind") == "Review" for c in obj.users_collection):
        return True
    return any(m.type == "NODES" for m in obj.modifiers)


def _restore_materials(obj, slots):
    """The object's material slots as they were: slots the bake added are removed (a mesh with no
    slots gets one during the bake), the others get back their link and material."""
    mesh = obj.data
    if not slots:  # the bake gave a slot-less mesh its one slot
        mesh.materials.clear()  # (pop() would leave the object's own slot count at 1)
        return
    while len(mesh.materials) > len(slots):
        mesh.materials.pop(index=len(mesh.materials) - 1)
    for slot, (link, material) in zip(obj.material_slots, slots):
        slot.link = link
        slot.material = material


def _swap_materials(obj, material):
    if not obj.material_slots:
        obj.data.materials.append(material)
    for slot in obj.material_slots:
        slot.link = "OBJECT" if slot.link == "OBJECT" else "DATA"
        slot.material = material


# --- Cycles setup --------------------------------------------------------------------------------


def configure_cycles(scene, device: str):
    scene.render.engine = "CYCLES"
    cycles = scene.cycles
    cycles.device = select_device(device)
    cycles.samples = 1
    cycles.use_denoising = False
    cycles.use_adaptive_sampling = False
    cycles.light_sampling_threshold = 0.0
    cycles.sample_clamp_direct = 0.0
    cycles.sample_clamp_indirect = 0.0
    cycles.max_bounces = 0
    cycles.seed = 0
    cycles.use_animated_seed = False
    if hasattr(cycles, "use_light_tree"):
        cycles.use_light_tree = False
    bake = scene.render.bake
    bake.use_pass_direct = True
    bake.use_pass_indirect = False
    bake.use_pass_color = False
    bake.margin = 0
    bake.use_clear = True
    bake.target = "IMAGE_TEXTURES"
    bake.use_selected_to_active = False
    scene.world = None  # no environment light


def select_device(device: str) -> str:
    """'CPU', or 'GPU' after enabling whatever compute backend Cycles finds (CUDA, OptiX, HIP, Metal, oneAPI)."""
    if device != "GPU":
        return "CPU"
    prefs = _cycles_preferences()
    if prefs is None:
        raise InputError("device = 'GPU' was asked for, but Cycles is not enabled in this Blender")
    for backend in ("OPTIX", "CUDA", "HIP", "METAL", "ONEAPI"):
        try:
            prefs.compute_device_type = backend
        except TypeError:
            continue
        prefs.get_devices()
        gpus = [d for d in prefs.devices if d.type == backend]
        if gpus:
            for d in prefs.devices:
                d.use = d.type == backend
            return "GPU"
    raise InputError("device = 'GPU' was asked for, but Cycles finds no GPU on this machine (use CPU)")


def bake_material():
    mat = node_material(BAKE_MATERIAL)
    nodes = mat.node_tree.nodes
    diffuse = nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    out = nodes.new("ShaderNodeOutputMaterial")
    mat.node_tree.links.new(diffuse.outputs["BSDF"], out.inputs["Surface"])
    tex = nodes.new("ShaderNodeTexImage")
    nodes.active = tex
    return mat, tex


# --- the bake ---------------------------------------------------------------------------------------


def ensure_uv(obj, texel_size=None):
    """The target's UV map; unwrap into a new one when it has none (never touches an existing map).

    Only names cross the edit-mode round trip: it rebuilds the mesh's layers, and a Python
    reference to one taken before may then point at freed data (or at another layer)."""
    if obj.data.uv_layers:
        return obj.data.uv_layers.active.name
    view_layer = bpy.context.view_layer
    prev_active = view_layer.objects.active
    selected = selected_objects(view_layer)
    select_only([obj])
    name = obj.data.uv_layers.new(name="ThermalUV").name
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.uv.smart_project(angle_limit=math.radians(66), island_margin=0.004, scale_to_bounds=False)
    bpy.ops.object.mode_set(mode="OBJECT")
    select_only(selected, active=prev_active)
    layers = obj.data.uv_layers
    if name not in layers:
        raise RuntimeError(f"the UV map {name!r} made for {obj.name!r} is gone after unwrapping")
    layers.active = layers[name]
    return name


def _bake(targets, bake_type, tex_node, image, clear=True):
    select_only(targets)
    if tex_node is not None:
        tex_node.image = image
    with without_bake_notice():
        bpy.ops.object.bake(type=bake_type, pass_filter={"DIRECT"} if bake_type == "DIFFUSE" else set(), margin=0,
                            use_clear=clear, target="IMAGE_TEXTURES", normal_space="OBJECT")


# What Cycles' bake operator reports on every call. bpy holds the reports of an operator called from
# Python (they never reach the Info editor) and prints them to sys.stdout instead.
BAKE_NOTICE = "Info: Baking map saved to internal image"


@contextlib.contextmanager
def without_bake_notice():
    """sys.stdout without BAKE_NOTICE while the context runs: one bake call per view and per
    geometry pass printed it 45 times in one bake (issue 33), burying the job's own lines. Our
    images are packed when the job ends, so its advice does not apply; any other line passes."""
    real, buffer = sys.stdout, io.StringIO()
    sys.stdout = buffer
    try:
        yield
    finally:
        sys.stdout = real
        kept = [line for line in buffer.getvalue().splitlines(keepends=True) if not line.startswith(BAKE_NOTICE)]
        if kept:
            real.write("".join(kept))


def _read(image, out: np.ndarray | None = None) -> np.ndarray:
    """The image's RGBA pixels (n, 4) float32, into out (a buffer of len(image.pixels)) when given."""
    buf = np.empty(len(image.pixels), dtype=np.float32) if out is None else out
    image.pixels.foreach_get(buf)
    return buf.reshape(-1, 4)


class _Readback:
    """The CameraLight views' read-back buffers, made once per bake and refilled for every view
    (a 2048^2 image is 64 MB and its covered texels 37 MB on the facade: fresh arrays would be
    paged in anew for every view)."""

    def __init__(self, image, covered):
        self.image, self.covered = image, covered
        self.pixels = np.empty(len(image.pixels), np.float32)
        self.texels = np.empty((len(covered), 4), np.float32)

    def covered_pixels(self) -> np.ndarray:
        """The covered texels' pixels of the last bake; valid until the next call."""
        # mode "clip": every index is in range, and "raise" would buffer the output (a fresh copy)
        return np.take(_read(self.image, self.pixels), self.covered, axis=0, out=self.texels, mode="clip")


def _geometry(targets, tex_node, image):
    """World positions and normals of every texel the UV charts cover (POSITION/NORMAL bakes).

    The scratch image is zeroed, alpha included, and the POSITION bake runs without clearing, so
    exactly the texels it writes get alpha 1: that is the coverage of the UV charts.
    """
    image.pixels.foreach_set(np.zeros(len(image.pixels), np.float32))
    scene_bake = bpy.context.scene.render.bake
    scene_bake.use_clear = False
    _bake(targets, "POSITION", tex_node, image, clear=False)
    scene_bake.use_clear = True
    pos = _read(image)
    covered = np.flatnonzero(pos[:, 3] > 0.5)
    _bake(targets, "NORMAL", tex_node, image)
    nrm = _read(image)
    normals = nrm[covered, :3].astype(np.float64) * 2.0 - 1.0
    # NORMAL bakes in object space: bring to world space (one target object per bake job)
    m = np.array(targets[0].matrix_world, dtype=np.float64)
    normal_matrix = np.linalg.inv(m[:3, :3]).T
    normals = normals @ normal_matrix.T
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return covered, pos[covered, :3].astype(np.float64), normals


def _component_of_texels(target, image, covered, created):
    """Component id of every covered texel: one EMIT bake of the `thermal_component` face attribute
    (Cycles reads integer face attributes exactly); 0 (untagged) when the mesh has none."""
    if ATTRIBUTE not in target.data.attributes:
        return np.zeros(len(covered), np.int32)
    mat = node_material("Thermal Component Ids")
    created.append(mat)
    nodes = mat.node_tree.nodes
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_type = "GEOMETRY"
    attr.attribute_name = ATTRIBUTE
    emit(mat, attr.outputs["Fac"]).inputs["Strength"].default_value = 1.0
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    nodes.active = tex
    _swap_materials(target, mat)
    _bake([target], "EMIT", None, image)
    return np.rint(_read(image)[covered, 0]).astype(np.int32)


def _scratch_image(resolution, created):
    image = bpy.data.images.new(SCRATCH_IMAGE, resolution, resolution, alpha=True, float_buffer=True, is_data=True)
    created.append(image)
    image.colorspace_settings.name = "Non-Color"
    return image


def _isolate(scene, target):
    """Only the target, its occluders and (one at a time) the projectors take part in a bake."""
    for obj in scene.objects:
        if _hidden_while_baking(obj, target):
            obj.hide_render = True
    for obj in projectors(scene):
        set_display(obj.data, False)  # exact (v w, w, valid) emission, not the review colours
    if REVIEW_MODIFIER in target.modifiers:  # it would put the review material on every face
        target.modifiers[REVIEW_MODIFIER].show_render = False


@dataclass
class TexelGeometry:
    covered: np.ndarray  # flat indices (Blender row order) of texels on the UV charts
    positions: np.ndarray  # (n, 3) world positions
    normals: np.ndarray  # (n, 3) world normals
    component: np.ndarray  # (n,) component id (0: untagged)


def _texel_geometry(target, mat, tex_node, image, created) -> TexelGeometry:
    """The texels through Cycles (POSITION, NORMAL and component bakes): the reference."""
    _swap_materials(target, mat)
    covered, positions, normals = _geometry([target], tex_node, image)
    component = _component_of_texels(target, image, covered, created)
    _swap_materials(target, mat)
    return TexelGeometry(covered, positions, normals, component)


def rasterised_geometry(target, resolution: int) -> TexelGeometry | None:
    """The same texels rasterised from the UV layout (texel_raster.py: one compiled loop, a small
    fraction of the three Cycles bakes' time and memory); None where that does not apply (no numba,
    or modifiers that would change the surface Cycles bakes) and Cycles bakes them instead."""
    from ..bake.texel_raster import rasterise
    from .mesh_arrays import bake_triangles

    if any(m.show_render and m.name != REVIEW_MODIFIER for m in target.modifiers):
        return None  # the evaluated mesh is what Cycles bakes; the triangles here are the mesh's own
    if not target.data.uv_layers:
        return None  # nothing to rasterise (a bake unwraps first: ensure_uv)
    texels = rasterise(bake_triangles(target, target.data.uv_layers.active.name), resolution)
    return None if texels is None else TexelGeometry(*texels)


def bake_texel_geometry(scene, target, resolution: int, device: str = "CPU", cycles: bool = False) -> TexelGeometry:
    """Positions, normals and component ids of the target's texels, with the scene left as it was
    (for statistics of a texture baked earlier); cycles: baked by Cycles even where they can be
    rasterised (the reference)."""
    created = []
    try:
        with preserved_scene(scene, [target]):
            geometry = None if cycles else rasterised_geometry(target, resolution)
            if geometry is not None:
                return geometry
            configure_cycles(scene, device)
            mat, tex_node = bake_material()
            created.append(mat)
            image = _scratch_image(resolution, created)
            _isolate(scene, target)
            return _texel_geometry(target, mat, tex_node, image, created)
    finally:
        remove_ids(created)


def bake_views(scene, target, views, settings: BakeSettings, progress=None, cancelled=None,
               on_view=None, cache=None, modes=MODES, depths=None) -> BakeResult:
    """Bake every projector of `views` (objects made by create_projector) onto `target`, blocking.

    on_view(view, seen, idx, value, weight, cos), when given, receives each view's decoded samples
    (covered-texel mask of what the light reached, and the indices/values/weights it fused).
    depths: see iter_bake_views.
    """
    return run_to_end(iter_bake_views(scene, target, views, settings, on_view, cache, modes, depths), progress,
                      cancelled)


def run_to_end(steps, progress=None, cancelled=None):
    """A bake generator (iter_bake_views, or a composition of it) run to its end, blocking: its
    return value. progress(done, total, seconds) after each view; cancelled() -> True stops it
    between two views (the generator restores the scene)."""
    try:
        while True:
            if cancelled is not None and cancelled():
                steps.throw(Cancelled("bake cancelled"))
            done, total, elapsed = next(steps)
            if progress is not None:
                progress(done, total, elapsed)
    except StopIteration as stop:
        return stop.value


def iter_bake_views(scene, target, views, settings: BakeSettings, on_view=None, cache=None, modes=MODES,
                    depths=None):
    """The bake as a generator: yields (views done, total, seconds) after each view and returns the
    BakeResult. Closing it (or throwing Cancelled into it) restores the scene and removes what it
    made, which is how the modal operator cancels between two views.

    cache (view_cache.ViewCache): views found there are not baked; baked views are stored.
    modes: the fusion modes to accumulate (all by default, so any can be read from the result).
    depths: (SceneRays.digest, {view name: depth map}) cast already (survey_scene, for the edge
    weights): the projection engine takes a view's map from there when the bake's own occluders
    have that digest (the same triangles), and casts it where not."""
    if target.type != "MESH":
        raise InputError(f"bake target {target.name!r} is not a mesh")
    res = settings.resolution
    created = []
    timings = {"setup_s": 0.0, "bake_s": 0.0, "readback_s": 0.0, "fusion_s": 0.0}
    t0 = time.perf_counter()
    records = []
    k = 0
    try:
        with preserved_scene(scene, [target]):
            ensure_uv(target)
            configure_cycles(scene, settings.device)
            mat, tex_node = bake_material()
            created.append(mat)
            _isolate(scene, target)
            projection = settings.engine == "projection"
            # The CameraLight engine keeps Cycles' own texels: its DIFFUSE bakes sample the points
            # Cycles computes (float32 barycentrics: up to 0.1 mm off the exact point on sliver
            # triangles), and its positions must be those points.
            geometry = rasterised_geometry(target, res) if projection else None
            image = None if geometry is not None else _scratch_image(res, created)  # (projection: no res^2 image)
            if geometry is None:
                geometry = _texel_geometry(target, mat, tex_node, image, created)
            _swap_materials(target, mat)  # the views' DIFFUSE bakes (and a chunked bake's copies) take it
            covered, positions, normals = geometry.covered, geometry.positions, geometry.normals
            if cache is not None:
                cache.prepare(covered)
            if projection:  # numba's import and probe: the process's once, not the first view's
                compiled_kernels()
            rays = occluder_rays(scene, target) if projection else None
            known = {} if depths is None or rays is None or rays.digest != depths[0] else depths[1]
            tiles = TexelTiles.of(covered, res, positions) if projection else None
            texels = texel_rows(positions, normals, np.float32) if projection else None  # float32 positions
            n_chunks = 1 if projection else chunk_count(len(target.data.polygons), settings.chunks)
            chunks = make_chunks(target, n_chunks, mat, created) if n_chunks > 1 else []
            if chunks:
                target.hide_render = True  # the chunks are the same surface, split up
            extents = {}
            fusion = Fusion(len(covered), modes)
            cos_min = math.cos(math.radians(settings.max_incidence_deg))
            timings["setup_s"] = time.perf_counter() - t0
            def sample(item):
                view, proj = item
                tv = time.perf_counter()
                if projection:  # the same numbers as the Cycles bake, computed (projection.py)
                    depth = known.get(view.name)
                    if depth is None:
                        depth = rays.depth_map(view.camera, view.thermal_from_world, pixel_rays(view.camera))
                    field = CameraField.of(view.camera)  # kept per camera
                    # reuse: the rows and results in buffers kept from view to view (decoded below, before the next)
                    rows, px, cos = project_rows(view.camera, view.thermal_from_world, texels, _prepared(proj),
                                                 depth, rays.first_hit_distance, settings.lookup,
                                                 tiles.rows_in_field(view.thermal_from_world, field, reuse=True),
                                                 field, reuse=True)
                    tb = tr = time.perf_counter()
                    baked = []
                else:
                    rows = cos = None
                    state["readback"] = state["readback"] or _Readback(image, covered)
                    px, tb, tr, baked = _cycles_view(target, chunks, extents, view, proj, tex_node, state["readback"])
                record, *samples = decode_samples(view, px, positions, normals, cos_min, rows, cos)
                record.chunks_baked = len(baked)
                record.engine = settings.engine
                return record, samples, {"bake_s": tb - tv, "readback_s": tr - tb,
                                         "fusion_s": time.perf_counter() - tr}  # the decoding, as before

            state = {"readback": None}
            for k, record in stream_views(views, len(covered), fusion, sample, view_of=lambda item: item[0],
                                          cache=cache, on_view=on_view, timings=timings):
                records.append(record)
                yield k + 1, len(views), time.perf_counter() - t0
    except Cancelled:
        remove_ids(created)
        raise Cancelled(f"bake cancelled after {len(records)} of {len(views)} views") from None
    except BaseException:
        remove_ids(created)
        raise
    remove_ids(created)
    timings["total_s"] = time.perf_counter() - t0
    return BakeResult(res, covered, fusion, records, timings, positions, normals, geometry.component)


def _cycles_view(target, chunks, extents, view, proj, tex_node, readback):
    """One view through Cycles: (pixels of the covered texels, time baked, time read, objects baked)."""
    image, covered = readback.image, readback.covered
    baked = [target]
    if chunks:
        key = view.camera
        if key not in extents:
            extents[key] = image_extent(view.camera)
        baked = [obj for obj, corners in chunks if chunk_in_view(corners, view, extents[key])]
    if baked:
        from .projectors import IMAGE_NODE, release_pixels

        proj.hide_render = False
        _bake(baked, "DIFFUSE", tex_node, image)
        proj.hide_render = True
        release_pixels(proj.data.node_tree.nodes[IMAGE_NODE].image)  # a file image: read again if wanted
    tb = time.perf_counter()
    px = readback.covered_pixels() if baked else np.zeros((len(covered), 4), np.float32)
    return px, tb, time.perf_counter(), baked


def _prepared(proj):
    """The projector's prepared thermal image (what its light shader samples), top-down R, G, B."""
    from ..bake.projection import prepared_from_blender
    from .projectors import IMAGE_NODE, image_pixels

    image = proj.data.node_tree.nodes[IMAGE_NODE].image
    w, h = image.size
    return prepared_from_blender(image_pixels(image), w, h)


def occluder_rays(scene, target):
    """Every surface that takes part in a bake (the target and the meshes left visible by
    _isolate), for the projection engine's visibility rays."""
    from ..bake.edge_weights import SceneRays
    from .mesh_arrays import world_triangles

    verts, faces, offset = [], [], 0
    for obj in [target] + [o for o in scene.objects if o.type == "MESH" and o != target and not o.hide_render]:
        v, f = world_triangles(obj)
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    return SceneRays(np.concatenate(verts), np.concatenate(faces))


