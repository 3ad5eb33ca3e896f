"""`thermal sequence SURVEY --out DIR`: active thermography sequences mapped onto the twin.

Each [[sequence]] position is mapped onto the texels once (projection.view_taps: the bake's own
texels, visibility, edge weights and incidence limit, kept as each texel's pixel taps). The
position's frames are stored once, in the survey's units, beside those taps in an HDF5 file
(h5py: `frames`, frames x height x width, float32; `tap_index`, `tap_coefficient`, `times`, ...),
written into DIR/cache under a key of everything it depends on and linked into DIR as
<position>.h5; a texel's values are gathered from the frames when read (sequences.Stack). A rerun
finds the stack there and maps nothing again; a damaged one is mapped again. The processing
(TSR, PPT, contrast, lock-in: thermography.Stream) streams the frames through the taps; each map
is fused over the positions (weighted by the mapping's sample weights) into <map>.exr, and its
defects are listed in report.json.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np

from ..bake.edge_weights import SceneRays, pixel_rays, weight_image
from ..bake.projection import TexelTaps, view_taps
from ..base.errors import InputError
from ..inspection.statistics import texel_area_m2
from ..io import outputs
from ..io.colmap import read_model
from ..io.thermal_images import read_thermal
from ..io.view_cache import file_digest
from ..sequences.frames import STACK_FORMAT, FrameSource, Stack, position_camera, write_stack
from ..sequences.thermography import Stream, checked_processes, find_defects, post_flash
from ..survey.schema import load_survey
from .console import console
from .requests import SequenceRequest
from .run_key import input_paths

GATHER_VALUES = 1 << 24  # texels x frames gathered at once (64 MB of float32): memory flat in frames
PROCESS_VALUES = 1 << 22  # texels x frames processed at once (each process holds a few such arrays)
REFERENCE_STRIDE = 7  # the sound reference is the median over every 7th texel (a median of many thousands)
SEQUENCE_FILES = ("report.json", "preview.png")  # plus <map>.exr and <position>.h5, listed in the manifest
TEXELS_PER_PIXEL = 1.0  # the automatic texture size: a texel about a pixel of the finest position
AUTO_RESOLUTION = (64, 4096)  # its bounds


def units(survey) -> tuple[float, float, str, str]:
    """(scale, offset, unit, how) turning the frames' values into the survey's units, as the
    bake's calibration does: degrees C pass through (kelvin are converted when read), a known
    line [radiometry] slope/intercept is applied. Probes calibrate a bake's fused texture, not a
    sequence: with probes only (or nothing) the values stay raw, and the report says so."""
    if survey.values in ("celsius", "kelvin"):
        return 1.0, 0.0, "C", "values are degrees C"
    if survey.slope is not None:
        return survey.slope, survey.intercept, "C", f"known line: {survey.slope:g} raw + {survey.intercept:g}"
    if survey.probes is not None:
        return 1.0, 0.0, "raw", "raw values: [radiometry] probes calibrate a bake, not a sequence (give slope and " \
                                "intercept)"
    return 1.0, 0.0, "raw", "raw values, no calibration"


def _key(survey, spec, camera, pose, mesh_digest: str, resolution: int) -> str:
    b = survey.bake
    parts = {"format": STACK_FORMAT, "mesh": mesh_digest, "resolution": resolution, "incidence": b.max_incidence_deg,
             "edge": b.edge_margin_px, "lookup": b.lookup, "values": survey.values, "nodata": survey.nodata,
             "units": units(survey)[:3],
             "frames": file_digest(spec.frames) if spec.frames.is_file() else
             [(p.name, file_digest(p)) for p in sorted(spec.frames.iterdir()) if p.is_file()],
             "cold": file_digest(spec.cold_frame) if spec.cold_frame else None,
             "times": [spec.frame_rate_hz, file_digest(spec.timestamps) if spec.timestamps else None,
                       spec.flash_time_s],
             "camera": [camera.model, camera.width, camera.height, list(camera.params)],
             "pose": [pose.rotation.tolist(), pose.translation.tolist()]}
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:32]


def _cold(survey, spec, source: FrameSource, times: np.ndarray) -> np.ndarray:
    """The cold image (in the frames' own values): the given file, else the mean of the frames
    before the flash."""
    if spec.cold_frame is not None:
        cold = read_thermal(spec.cold_frame, "auto", survey.nodata, kelvin=survey.values == "kelvin")
        if cold.shape != source.shape:
            raise InputError(f"the cold frame is {cold.shape[1]} x {cold.shape[0]}, the frames {source.shape[1]} x "
                             f"{source.shape[0]}", spec.cold_frame)
        if not np.isfinite(cold).any():
            raise InputError(f"[[sequence]] {spec.name!r}: the cold frame has no finite value", spec.cold_frame)
        return cold.astype(np.float64)
    before = np.flatnonzero(times < 0)
    if not len(before):
        raise InputError(f"[[sequence]] {spec.name!r}: no cold_frame and no frame before the flash (flash_time_s "
                         f"= {spec.flash_time_s})", spec.frames)
    return np.mean([source.frame(int(k)) for k in before], axis=0, dtype=np.float64)


def map_position(h5_path: Path, spec, source: FrameSource, times, cold, taps: TexelTaps, geometry, resolution: int,
                 progress, scale: float = 1.0, offset: float = 0.0, unit: str = "C"):
    """Store the position's frames (in the survey's units) and its taps in an HDF5 stack (whole
    or not at all: sequences.write_stack), with the per-frame sound reference gathered on the way;
    the seconds spent reading the frames, gathering them and writing them."""
    n = len(taps.texels)
    step = max(1, min(source.count, GATHER_VALUES // max(n, 1)))
    cold = (cold * scale + offset).astype(np.float32)
    cold_texels = taps.apply(cold[None])[0].astype(np.float64)
    # the reference is a median over every REFERENCE_STRIDE-th texel: only those are gathered here
    sub = slice(None, None, REFERENCE_STRIDE)
    some = TexelTaps(taps.texels[sub], taps.index[sub], taps.coefficient[sub], taps.weight[sub], None, taps.shape)
    spent = {"read_s": 0.0, "gather_s": 0.0, "write_s": 0.0}
    t0 = time.perf_counter()

    def blocks():
        reference = np.zeros(source.count)
        buffer = np.empty((step, len(some.texels)), np.float32)
        tick = time.perf_counter()
        for start, frames in source.chunks(step):
            if scale != 1.0 or offset != 0.0:
                frames = frames * np.float32(scale) + np.float32(offset)
            t1 = time.perf_counter()
            sample = some.apply(frames, buffer) - cold_texels[None, sub]
            with np.errstate(all="ignore"), _quiet_nan_warnings():
                reference[start:start + len(frames)] = np.nanmedian(sample, axis=1)
            t2 = time.perf_counter()
            yield start, frames
            t3 = time.perf_counter()
            spent["read_s"] += t1 - tick
            spent["gather_s"] += t2 - t1
            spent["write_s"] += t3 - t2
            tick = t3
            progress(start + len(frames), source.count, time.perf_counter() - t0)
        return {"reference": reference}  # the sound-area reference: the median rise over the position's texels

    fixed = {"texels": geometry.covered[taps.texels],  # pixel index in the texture (Blender row order)
             "sample": taps.texels,  # index into the covered texels
             "tap_index": taps.index.astype(np.int32), "tap_coefficient": taps.coefficient.astype(np.float32),
             "weight": taps.weight.astype(np.float32), "times": times, "cold": cold_texels.astype(np.float32),
             "cold_frame": cold}
    attrs = {"name": spec.name, "source": str(spec.frames), "flash_time_s": spec.flash_time_s,
             "resolution": resolution, "unit": unit}
    write_stack(h5_path, attrs, (source.count,) + tuple(source.shape), fixed, blocks())
    return spent


class _quiet_nan_warnings:
    """nanmedian of a frame with no finite texel warns; such a frame's reference is NaN, which the
    processing reports by name."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


MIN_SOUND_TEXELS = 50  # a position's sound reference from the sound area needs this many of its texels there


def process_position(stack: Stack, spec, processes, th: dict, progress=None, sound=None) -> tuple[dict, int]:
    """The maps of one position's stack, {name: values} over its texels, streamed frame block by
    frame block, and how many texels of the sound area gave its reference (0: the position's own
    median over all its texels). sound: a mask over the covered texels ([thermography]
    sound_area). progress(frames x texels done) after each block."""
    times = stack.times
    keep = post_flash(times)
    order = th["tsr_order"]
    where = f"[[sequence]] {spec.name!r}"
    if len(keep) < order + 2:
        raise InputError(f"{where}: {len(keep)} frames after the flash: too few to process (TSR order {order})",
                         spec.frames)
    first = int(keep[0])  # the times increase: the frames after the flash are the last ones
    try:
        stream = Stream(times[first:], processes, order, th["ppt_frequencies_hz"], spec.modulation_frequency_hz)
    except InputError as exc:
        raise InputError(f"{where}: {exc}", spec.frames) from None
    n = len(stack.sample)
    block = max(1, PROCESS_VALUES // max(n, 1))
    cold = stack.cold.astype(np.float64)
    in_sound = None if sound is None else np.flatnonzero(sound[stack.sample])
    if in_sound is not None and len(in_sound) < MIN_SOUND_TEXELS:
        in_sound = None  # this position does not see the sound area: its own median
    reference = stack.reference.copy()
    for start in range(first, stack.count, block):
        stop = min(start + block, stack.count)
        rise = stack.values(slice(start, stop)).astype(np.float64) - cold[None]
        stream.add(np.arange(start - first, stop - first), rise)
        if in_sound is not None:
            with np.errstate(all="ignore"), _quiet_nan_warnings():
                reference[start:stop] = np.nanmedian(rise[:, in_sound], axis=1)
        if progress is not None:
            progress((stop - start) * n)
    maps = stream.maps(reference[first:])
    for name, values in maps.items():
        if not np.isfinite(values).any():
            raise InputError(f"{where}: no texel has a finite {name} (are the frames after the flash no data?)",
                             spec.frames)
    return maps, 0 if in_sound is None else int(len(in_sound))


@outputs.holds_output(lambda request, *_, **__: request.out)
def run_sequence(request: SequenceRequest, progress=None) -> dict:
    """progress(done, total), when given, after each position is mapped and each is processed."""
    from ..scene.bake import bake_texel_geometry
    from ..scene.mesh_arrays import world_triangles

    started = time.perf_counter()
    survey = load_survey(request.survey)
    if not survey.sequences:
        raise InputError("the survey has no [[sequence]] tables (camera positions with their frames)", survey.path)
    if survey.mesh is None:
        raise InputError("[reconstruction] mesh is required: a sequence is mapped onto the mesh's texture",
                         survey.path)
    processes = (checked_processes(list(request.process), "--process (comma-separated)")
                 if request.process else list(survey.thermography["process"]))
    if "lockin" in processes:
        plain = [s.name for s in survey.sequences if s.modulation_frequency_hz is None]
        if plain:
            raise InputError(f"lock-in processing needs modulation_frequency_hz in every [[sequence]]; "
                             f"{', '.join(plain)} have none", survey.path)
    out = Path(request.out)
    outputs.check_output_folder(out, input_paths(survey))
    model = read_model(survey.colmap) if any(s.pose is None for s in survey.sequences) else None
    positions = []
    for spec in survey.sequences:
        camera, pose = position_camera(survey, model, spec)
        source = FrameSource(spec, survey.nodata, kelvin=survey.values == "kelvin")
        if source.shape != (camera.height, camera.width):
            raise InputError(f"frames are {source.shape[1]} x {source.shape[0]}, the thermal camera {camera.width} x "
                             f"{camera.height}", spec.frames)
        positions.append((spec, camera, pose, source, source.times()))
    console.line(f"sequence: {len(positions)} positions, {sum(p[3].count for p in positions)} frames")
    import bpy

    from ..scene.transaction import new_ids_since, remove_ids, snapshot_ids

    before = snapshot_ids()  # the survey's scene is scaffolding: the open scene is left as it was
    made_out = not out.exists() or outputs.made_for_this_run(out)
    rows_before = len(bpy.context.scene.thermal.components) if hasattr(bpy.context.scene, "thermal") else 0
    try:
        target = _mesh_target(survey)
        rays = SceneRays(*world_triangles(target))  # the survey's mesh is all the geometry there is
        # --resolution N; 'auto' (or none) is the sequence's own choice, a texel about a pixel
        given = request.resolution
        resolution = given if isinstance(given, int) else _resolution(survey, target, positions, rays)
        geometry = bake_texel_geometry(bpy.context.scene, target, resolution, survey.bake.device)
        sound_id = _sound_component(survey)
        return _run(request, survey, processes, positions, geometry, rays, out, started, resolution, progress,
                    sound_id)
    except BaseException:
        if made_out:  # a first run that failed leaves no folder behind
            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        remove_ids(new_ids_since(before))
        rows = bpy.context.scene.thermal.components if hasattr(bpy.context.scene, "thermal") else []
        while len(rows) > rows_before:  # the component rows tagged for a sound area are scaffolding too
            rows.remove(len(rows) - 1)


def _mesh_target(survey):
    """The survey's mesh as one object with a UV map: all a sequence needs (no components, no
    COLMAP cameras, no projectors)."""
    import bpy

    from ..scene.bake import ensure_uv
    from ..scene.mesh_import import import_mesh
    from ..scene.registration import ensure_registered
    from ..scene.selection import select_only

    ensure_registered()
    named = isinstance(survey.thermography.get("sound_area"), str)
    meshes = import_mesh(survey.mesh, split=named and survey.component_source == "objects")
    if named:  # the sound area is a component: the survey's components, as the bake tags them
        from ..scene.component_sources import tag_before_join

        tag_before_join(bpy.context.scene, survey, meshes)
    if len(meshes) > 1:
        select_only(meshes)
        bpy.ops.object.join()
    target = bpy.context.view_layer.objects.active if len(meshes) > 1 else meshes[0]
    if named:
        from ..scene.component_sources import tag_after_join

        tag_after_join(bpy.context.scene, survey, target)
    ensure_uv(target)
    return target


def _sound_component(survey) -> int | None:
    """The component id of a sound_area given as a component's name (None for a box or none)."""
    import bpy

    name = survey.thermography.get("sound_area")
    if not isinstance(name, str):
        return None
    rows = {r.name: r.id for r in bpy.context.scene.thermal.components}
    if name not in rows:
        raise InputError(f"[thermography] sound_area {name!r} is not a component of the mesh (its components: "
                         f"{', '.join(sorted(rows)) or 'none'})", survey.path)
    return rows[name]


def _resolution(survey, target, positions, rays) -> int:
    """The texture size: [thermography] resolution, else [bake] resolution when the survey gives
    it, else a texel about a pixel of the position that sees the part finest (a finer texture only
    interpolates the same pixels, at its square's cost in storage and time)."""
    given = survey.thermography.get("resolution")
    if given:
        return int(given)
    area_3d, area_uv = _surface_and_chart_areas(target)
    fallback = survey.bake.resolution if isinstance(survey.bake.resolution, int) else 1024  # 'auto' has no size here
    if not area_uv > 0:
        return fallback
    footprints = []
    for _, camera, pose, *_ in positions:
        depth = rays.depth_map(camera, pose, pixel_rays(camera))
        hit = np.isfinite(depth) & (depth > 0)
        if hit.any():
            focal = float(camera.params[0])  # pixels per radian at the centre: the footprint is depth / focal
            footprints.append(float(np.median(depth[hit])) / max(focal, 1e-9))
    if not footprints:
        return fallback
    texel = min(footprints) / TEXELS_PER_PIXEL
    size = math.sqrt(area_3d / area_uv) / texel  # texels along the texture's side for that texel size
    lo, hi = AUTO_RESOLUTION
    return int(min(hi, max(lo, 2 ** math.ceil(math.log2(max(size, 1.0))))))


def _surface_and_chart_areas(target) -> tuple[float, float]:
    """(the mesh's surface area in m^2, the area its UV map covers in the unit square)."""
    mesh = target.data
    mesh.calc_loop_triangles()
    tris = mesh.loop_triangles
    count = len(tris)
    if not count:
        return 0.0, 0.0
    verts = np.empty(count * 3, np.int64)
    loops = np.empty(count * 3, np.int64)
    tris.foreach_get("vertices", verts)
    tris.foreach_get("loops", loops)
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    world = np.asarray(target.matrix_world)
    p = co.reshape(-1, 3) @ world[:3, :3].T + world[:3, 3]
    uv = np.empty(len(mesh.loops) * 2)
    mesh.uv_layers.active.data.foreach_get("uv", uv)
    uv = uv.reshape(-1, 2)
    a, b, c = (p[verts.reshape(-1, 3)[:, k]] for k in range(3))
    area_3d = 0.5 * float(np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())
    ua, ub, uc = (uv[loops.reshape(-1, 3)[:, k]] for k in range(3))
    d1, d2 = ub - ua, uc - ua
    area_uv = 0.5 * float(np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]).sum())
    return area_3d, area_uv


def _open_cached(h5: Path, spec) -> Stack | None:
    """The cached stack, or None when it must be mapped (again): absent, or damaged (a truncated
    file, another version), in which case it is removed and said so."""
    if not h5.is_file():
        return None
    try:
        return Stack(h5, spec.frames)
    except InputError as exc:
        console.line(f"{spec.name}: the cached stack is damaged, mapping it again ({exc})")
        h5.unlink(missing_ok=True)
        return None


def _run(request: SequenceRequest, survey, processes, positions, geometry, rays, out: Path, started: float,
         resolution: int,
         progress=None, sound_id=None) -> dict:
    b = survey.bake
    cos_min = math.cos(math.radians(b.max_incidence_deg))
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    mesh_digest = file_digest(survey.mesh)
    scale, offset, unit, how = units(survey)
    stacks, records = {}, []
    for spec, camera, pose, source, times in positions:
        t0 = time.perf_counter()
        h5 = cache / f"sequence_{_key(survey, spec, camera, pose, mesh_digest, resolution)}.h5"
        stack = _open_cached(h5, spec) if request.use_cache else None
        cached = stack is not None
        spent = {}
        if not cached:
            depth = rays.depth_map(camera, pose, pixel_rays(camera))
            weights = weight_image(depth, b.edge_margin_px)
            cold = _cold(survey, spec, source, times)
            taps = view_taps(camera, pose, geometry.positions, geometry.normals, weights, np.isfinite(cold), depth,
                             rays.first_hit_distance, cos_min, b.lookup)
            if not len(taps.texels):
                raise InputError(f"[[sequence]] {spec.name!r} sees none of the mesh from its pose", survey.path)
            spent = map_position(h5, spec, source, times, cold, taps, geometry, resolution,
                                 lambda d, n, e, name=spec.name: console.progress(f"frames {name}", d, n, e),
                                 scale, offset, unit)
            stack = Stack(h5, spec.frames)
        stacks[spec.name] = stack
        if progress is not None:
            progress(len(stacks), 2 * len(positions))
        records.append({"name": spec.name, "frames": source.count, "first_s": float(times[0]),
                        "last_s": float(times[-1]), "cached": cached, "map_s": time.perf_counter() - t0, **spent,
                        "image": spec.image, "source": str(spec.frames), "stack_bytes": h5.stat().st_size})
    try:
        return _process_and_write(request, survey, processes, positions, records, stacks, geometry, out, started,
                                  resolution, unit, how, progress, sound_id)
    finally:
        for stack in stacks.values():
            stack.close()


def _process_and_write(request: SequenceRequest, survey, processes, positions, records, stacks, geometry, out, started,
                       resolution,
                       unit, how, progress, sound_id=None):
    area = texel_area_m2(resolution, geometry.covered, geometry.positions)
    fused, weight_sum = {}, np.zeros(len(geometry.covered))
    seen_by = np.zeros(len(geometry.covered), np.int64)
    th = survey.thermography
    t_proc = time.perf_counter()
    total = sum(len(stacks[r["name"]].sample) * len(post_flash(stacks[r["name"]].times)) for r in records)
    done = [0]

    def advance(values):  # one ETA for the whole processing, not one per position
        done[0] += values
        console.progress("processing", done[0], total, time.perf_counter() - t_proc)

    specs = {p[0].name: p[0] for p in positions}
    sound = (geometry.component == sound_id if sound_id is not None else
             _sound_mask(th.get("sound_area"), geometry.positions, survey.path))
    if sound is not None and not sound.any():
        raise InputError(f"[thermography] sound_area {th['sound_area']!r} holds none of the mesh's texels", survey.path)
    for k, rec in enumerate(records, start=1):
        stack = stacks[rec["name"]]
        maps, rec["sound_texels"] = process_position(stack, specs[rec["name"]], processes, th, advance, sound)
        samples, w = stack.sample, stack.weight
        rec["seen_texels"] = int(len(samples))
        weight_sum[samples] += w
        seen_by[samples] += 1
        for name, values in maps.items():
            acc = fused.setdefault(name, np.zeros(len(geometry.covered)))
            acc[samples] += w * values
        if progress is not None:
            progress(len(positions) + k, 2 * len(positions))
    seen = weight_sum > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        fused = {name: np.where(seen, acc / weight_sum, np.nan) for name, acc in fused.items()}
    at_end = fused.pop("tsr_d2_at_end", None)
    defects = {name: find_defects(values, geometry.covered, resolution, geometry.positions, area,
                                  th["defect_z"], th["min_defect_area_m2"], seen_by, sound)
               for name, values in fused.items() if not name.endswith("_time_s")}
    last_time = min(float(stacks[r["name"]].times[-1]) for r in records)
    for found in defects.values():  # the depth indicator of each region: its TSR peak time
        for d in found:
            near = np.linalg.norm(geometry.positions - d["centroid"], axis=1) < math.sqrt(d["area_m2"] / math.pi)
            for key in ("tsr_d2_time_s", "peak_contrast_time_s"):
                if key in fused and near.any():
                    d[key] = float(np.nanmedian(fused[key][near]))
            if at_end is not None and near.any() and np.nanmedian(at_end[near]) >= 0.5:
                d["tsr_peak_at_record_end"] = True
                d["depth_note"] = (f"the TSR peak is at the record's end ({last_time:.2f} s): deeper than this record "
                                   "can tell")
    timings = {"wall_s": None, "process_s": time.perf_counter() - t_proc}
    report = {"survey": str(survey.path), "name": survey.name, "kind": "sequence", "resolution": resolution,
              "unit": unit, "radiometry": how, "processes": processes,
              "thermography": th,
              "positions": records,
              "coverage": {"texels_on_charts": int(len(geometry.covered)), "texels_seen": int(seen.sum())},
              "maps": {name: {"file": f"{name}.exr", "min": float(np.nanmin(v)), "max": float(np.nanmax(v)),
                              "unit": _map_unit(name, unit)}
                       for name, v in fused.items()},
              "defects": defects, "timings": timings}
    with outputs.staged_outputs(out, replaces=SEQUENCE_FILES) as stage:
        res = resolution
        for name, values in fused.items():
            texture = np.full(res * res, np.nan, np.float32)
            texture[geometry.covered] = values
            outputs.write_exr(stage / f"{name}.exr", texture.reshape(res, res))
        files = {f"{name}.exr": "fused map (texels of the mesh's UV map)" for name in fused}
        for rec in records:
            _link(stacks[rec["name"]].path, stage / f"{rec['name']}.h5")
            files[f"{rec['name']}.h5"] = ("the position's frames and each texel's pixel taps (HDF5: frames, "
                                          "tap_index, tap_coefficient, times, texels, cold, weight, reference)")
        shutil.copyfile(survey.mesh, stage / ("mesh" + survey.mesh.suffix.lower()))
        files["mesh" + survey.mesh.suffix.lower()] = "the mesh whose UV map the maps use"
        report["files"] = files
        report["timings"]["wall_s"] = time.perf_counter() - started
        outputs.write_json(stage / "report.json", report)
    return {**report, "out": str(out)}


def _map_unit(name: str, unit: str) -> str:
    """What a map's values are: temperatures in the survey's unit, times, radians, or other."""
    if name.endswith("_time_s"):
        return "s"
    if "phase" in name:
        return "rad"
    if name in ("peak_contrast_c", "lockin_amplitude"):
        return unit
    if name.startswith("ppt_amplitude"):
        return f"{unit} (a DFT bin's modulus: the sum over the frames)"
    return "1 (a log-log derivative)"


def _sound_mask(box, positions: np.ndarray, path):
    """The covered texels inside [thermography] sound_area (a box xmin, ymin, zmin, xmax, ymax,
    zmax in the twin's frame), or None for the map's own median."""
    if box is None or isinstance(box, str):
        return None
    lo, hi = np.asarray(box[:3]), np.asarray(box[3:])
    inside = np.all((positions >= lo) & (positions <= hi), axis=1)
    if not inside.any():
        raise InputError(f"[thermography] sound_area {list(box)} holds none of the mesh's texels", path)
    return inside


def _link(src: Path, dst: Path):
    """A hard link (the cache and the output share one file), else a copy."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)
