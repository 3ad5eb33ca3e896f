"""`thermal sequence SURVEY --out DIR`: active thermography sequences mapped onto the twin.

Each [[sequence]] position is mapped onto the texels once (projection.view_taps: the bake's own
texels, visibility, edge weights and incidence limit, kept as pixel taps), then every frame is
gathered through that mapping: 1,000 frames are 1,000 sparse gathers, not 1,000 bakes. The
texel-by-time stack of a position goes to an HDF5 file (h5py: `values`, frames x texels, chunked
64 x 4096, float32, with its times),
written into DIR/cache under a key of everything it depends on and linked into DIR as
<position>.h5; a rerun finds it there and maps nothing again. The processing (TSR, PPT,
contrast: thermography.py) runs over chunks of texels; each map is fused over the positions
(weighted by the mapping's sample weights) into <map>.exr, and its defects are listed in
report.json.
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

from .. import outputs
from ..cameras import Camera
from ..colmap_io import read_model
from ..conventions import Rigid3
from ..edge_weights import SceneRays, pixel_rays, weight_image
from ..errors import InputError
from ..projection import TexelTaps, view_taps
from ..sequences import FrameSource
from ..statistics import texel_area_m2
from ..survey import load_survey
from ..thermal_images import read_thermal
from ..thermography import checked_processes, find_defects, post_flash, process
from ..view_cache import file_digest
from .bake_run import resolved_survey
from .console import console

FORMAT = "thermal-twin-sequence-2"  # bump when the stored stack's layout or meaning changes
GATHER_VALUES = 1 << 24  # texels x frames gathered at once (128 MB of float64): memory flat in frames
PROCESS_VALUES = 1 << 22  # texels x frames processed at once (each process holds a few such arrays)
TIME_CHUNK = 64  # frames per HDF5 chunk: frames are gathered in whole chunks (no chunk is written twice)
REFERENCE_STRIDE = 7  # the sound reference is the median over every 7th texel (a median of many thousands)
SEQUENCE_FILES = ("report.json", "preview.png")  # plus <map>.exr and <position>.h5, listed in the manifest


def position_camera(survey, model, spec) -> tuple[Camera, Rigid3]:
    """The camera and cam_from_world of a [[sequence]] position."""
    if spec.pose is not None:
        if survey.thermal_camera is None:
            raise InputError(f"[[sequence]] {spec.name!r} has an explicit pose: it needs [thermal.camera]", survey.path)
        qw, qx, qy, qz, tx, ty, tz = spec.pose
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if not norm > 0:
            raise InputError(f"[[sequence]] {spec.name!r}: pose has a zero quaternion", survey.path)
        return survey.thermal_camera, Rigid3.from_quaternion([qw / norm, qx / norm, qy / norm, qz / norm],
                                                              [tx, ty, tz])
    image = model.image_by_name(spec.image)
    if image is None:
        raise InputError(f"[[sequence]] {spec.name!r}: no image {spec.image!r} in the COLMAP model", survey.path)
    if survey.pairing == "colmap":
        return model.cameras[image.camera_id], image.cam_from_world
    if survey.thermal_camera is None:
        raise InputError(f"[[sequence]] {spec.name!r}: pairing is not 'colmap', so it needs [thermal.camera]",
                         survey.path)
    return survey.thermal_camera, survey.thermal_from_rgb @ image.cam_from_world


def _key(survey, spec, camera, pose, mesh_digest: str) -> str:
    b = survey.bake
    parts = {"format": FORMAT, "mesh": mesh_digest, "resolution": b.resolution, "incidence": b.max_incidence_deg,
             "edge": b.edge_margin_px, "lookup": b.lookup, "values": survey.values, "nodata": survey.nodata,
             "frames": file_digest(spec.frames) if spec.frames.is_file() else
             [(p.name, file_digest(p)) for p in sorted(spec.frames.iterdir()) if p.is_file()],
             "cold": file_digest(spec.cold_frame) if spec.cold_frame else None,
             "times": [spec.frame_rate_hz, file_digest(spec.timestamps) if spec.timestamps else None,
                       spec.flash_time_s],
             "camera": [camera.model, camera.width, camera.height, list(camera.params)],
             "pose": [pose.rotation.tolist(), pose.translation.tolist()]}
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:32]


def _cold(survey, spec, source: FrameSource, times: np.ndarray) -> np.ndarray:
    """The cold image: the given file, else the mean of the frames before the flash."""
    if spec.cold_frame is not None:
        cold = read_thermal(spec.cold_frame, "auto", survey.nodata, kelvin=survey.values == "kelvin")
        if cold.shape != source.shape:
            raise InputError(f"the cold frame is {cold.shape[1]} x {cold.shape[0]}, the frames {source.shape[1]} x "
                             f"{source.shape[0]}", spec.cold_frame)
        return cold.astype(np.float64)
    before = np.flatnonzero(times < 0)
    if not len(before):
        raise InputError(f"[[sequence]] {spec.name!r}: no cold_frame and no frame before the flash (flash_time_s "
                         f"= {spec.flash_time_s})", spec.frames)
    return np.mean([source.frame(int(k)) for k in before], axis=0, dtype=np.float64)


def map_position(h5_path: Path, spec, source: FrameSource, times, cold, taps: TexelTaps, geometry, resolution: int,
                 progress):
    """Gather every frame through the mapping into an HDF5 stack, written under a temporary name
    and renamed when complete (a killed run leaves no half stack); the seconds spent reading the
    frames, gathering them and writing the stack."""

    n = len(taps.texels)
    step = TIME_CHUNK * max(1, GATHER_VALUES // max(n, 1) // TIME_CHUNK)
    reference = np.zeros(source.count)
    tmp = h5_path.with_name(h5_path.name + ".partial")
    t0 = time.perf_counter()
    try:
        spent = _write_stack(tmp, spec, source, times, cold, taps, geometry, resolution, step, reference, progress, t0)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, h5_path)
    return spent


def _write_stack(tmp, spec, source, times, cold, taps, geometry, resolution, step, reference, progress, t0):
    import h5py

    n = len(taps.texels)
    with h5py.File(tmp, "w") as f:
        f.attrs.update({"format": FORMAT, "name": spec.name, "frames": str(spec.frames),
                        "flash_time_s": spec.flash_time_s, "resolution": resolution})
        f["texels"] = geometry.covered[taps.texels]  # pixel index in the texture (Blender row order)
        f["sample"] = taps.texels  # index into the covered texels
        f["weight"] = taps.weight.astype(np.float32)
        f["times"] = times
        cold_texels = taps.apply(cold[None])[0].astype(np.float64)
        f["cold"] = cold_texels.astype(np.float32)
        # frames x texels: a block of frames is written as whole rows, a frame read back as one
        values = f.create_dataset("values", (source.count, n), np.float32,
                                  chunks=(max(1, min(source.count, TIME_CHUNK)), max(1, min(n, 4096))))
        buffer = np.empty((step, n), np.float32)
        spent = {"read_s": 0.0, "gather_s": 0.0, "write_s": 0.0}
        tick = time.perf_counter()
        for start, frames in source.chunks(step):
            t1 = time.perf_counter()
            gathered = taps.apply(frames, buffer)
            t2 = time.perf_counter()
            values[start:start + len(frames)] = gathered
            sample = gathered[:, ::REFERENCE_STRIDE] - cold_texels[None, ::REFERENCE_STRIDE]
            reference[start:start + len(frames)] = np.nanmedian(sample, axis=1)
            t3 = time.perf_counter()
            spent["read_s"] += t1 - tick
            spent["gather_s"] += t2 - t1
            spent["write_s"] += t3 - t2
            tick = t3
            progress(start + len(frames), source.count, time.perf_counter() - t0)
        f["reference"] = reference  # the sound-area reference: the median rise over the position's texels
    return spent


def process_position(h5_path: Path, processes, order: int, frequencies, progress=None) -> dict:
    """The maps of one position's stack: {name: (samples, values)} over its texels."""
    import h5py

    with h5py.File(h5_path, "r") as f:
        times = f["times"][...]
        keep = post_flash(times)
        if len(keep) < order + 2:
            raise InputError(f"{len(keep)} frames after the flash: too few to process (TSR order {order})", h5_path)
        cold = f["cold"][...].astype(np.float64)
        reference = f["reference"][...][keep]
        n = len(cold)
        maps = {}
        freqs = frequencies
        if freqs is None:  # the first three bins above zero
            dt = float(np.mean(np.diff(times[keep])))
            freqs = [k / (len(keep) * dt) for k in (1, 2, 3)]
        chunk = max(256, PROCESS_VALUES // max(len(times), 1))  # texels: memory flat in the frames
        for start in range(0, n, chunk):
            stop = min(start + chunk, n)
            rise = f["values"][:, start:stop][keep].T.astype(np.float64) - cold[start:stop, None]
            for name, v in process(rise, times[keep], reference, processes, order, freqs).items():
                maps.setdefault(name, np.empty(n))[start:stop] = v
            if progress is not None:
                progress(stop, n)
        return {"samples": f["sample"][...], "weight": f["weight"][...].astype(np.float64), "maps": maps}


def run_sequence(args, progress=None) -> dict:
    """progress(done, total), when given, after each position is mapped and each is processed."""
    from ..scene.bake import bake_texel_geometry
    from ..scene.mesh_arrays import world_triangles
    from .survey_scene import load_survey_scene

    started = time.perf_counter()
    survey = load_survey(args.survey)
    if args.resolution:
        survey = survey.with_bake(resolution=args.resolution)
    survey, _ = resolved_survey(survey)
    if not survey.sequences:
        raise InputError("the survey has no [[sequence]] tables (camera positions with their frames)", survey.path)
    processes = (checked_processes([p.strip() for p in args.process.split(",")], "--process (comma-separated)")
                 if args.process else list(survey.thermography["process"]))
    out = Path(args.out)
    outputs.check_output_folder(out)
    model = read_model(survey.colmap)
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
    made_out = not out.exists()
    try:
        scene_data = load_survey_scene(survey)
        b = survey.bake
        geometry = bake_texel_geometry(bpy.context.scene, scene_data.target, b.resolution, b.device)
        rays = SceneRays(*world_triangles(scene_data.target))  # the survey's mesh is all the geometry there is
        return _run(args, survey, processes, positions, scene_data, geometry, rays, out, started, progress)
    except BaseException:
        if made_out:  # a first run that failed leaves no folder behind
            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        remove_ids(new_ids_since(before))


def _run(args, survey, processes, positions, scene_data, geometry, rays, out: Path, started: float,
         progress=None) -> dict:
    b = survey.bake
    cos_min = math.cos(math.radians(b.max_incidence_deg))
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    mesh_digest = file_digest(survey.mesh)
    stacks, records = {}, []
    for spec, camera, pose, source, times in positions:
        t0 = time.perf_counter()
        h5 = cache / f"sequence_{_key(survey, spec, camera, pose, mesh_digest)}.h5"
        cached = h5.is_file() and not getattr(args, "no_cache", False)
        spent = {}
        if not cached:
            depth = rays.depth_map(camera, pose, pixel_rays(camera))
            weights = weight_image(depth, b.edge_margin_px)
            cold = _cold(survey, spec, source, times)
            taps = view_taps(camera, pose, geometry.positions, geometry.normals, weights, np.isfinite(cold), depth,
                             rays.first_hit_distance, cos_min, b.lookup)
            if not len(taps.texels):
                raise InputError(f"[[sequence]] {spec.name!r} sees none of the mesh from its pose", survey.path)
            spent = map_position(h5, spec, source, times, cold, taps, geometry, b.resolution,
                                 lambda d, n, e, name=spec.name: console.progress(f"frames {name}", d, n, e))
        stacks[spec.name] = h5
        if progress is not None:
            progress(len(stacks), 2 * len(positions))
        records.append({"name": spec.name, "frames": source.count, "first_s": float(times[0]),
                        "last_s": float(times[-1]), "cached": cached, "map_s": time.perf_counter() - t0, **spent,
                        "image": spec.image, "source": str(spec.frames)})
    area = texel_area_m2(b.resolution, geometry.covered, geometry.positions)
    fused, weight_sum = {}, np.zeros(len(geometry.covered))
    seen_by = np.zeros(len(geometry.covered), np.int64)
    th = survey.thermography
    t_proc = time.perf_counter()
    for k, rec in enumerate(records, start=1):
        result = process_position(stacks[rec["name"]], processes, th["tsr_order"], th["ppt_frequencies_hz"],
                                  lambda d, n, name=rec["name"]: console.progress(f"process {name}", d, n,
                                                                                   time.perf_counter() - t_proc))
        samples, w = result["samples"], result["weight"]
        rec["seen_texels"] = int(len(samples))
        weight_sum[samples] += w
        seen_by[samples] += 1
        for name, values in result["maps"].items():
            acc = fused.setdefault(name, np.zeros(len(geometry.covered)))
            acc[samples] += w * values
        if progress is not None:
            progress(len(positions) + k, 2 * len(positions))
    seen = weight_sum > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        fused = {name: np.where(seen, acc / weight_sum, np.nan) for name, acc in fused.items()}
    defects = {name: find_defects(values, geometry.covered, b.resolution, geometry.positions, area,
                                  th["defect_z"], th["min_defect_area_m2"], seen_by)
               for name, values in fused.items() if not name.endswith("_time_s")}
    for found in defects.values():  # the depth indicator of each region: its TSR peak time
        for d in found:
            near = np.linalg.norm(geometry.positions - d["centroid"], axis=1) < math.sqrt(d["area_m2"] / math.pi)
            for key in ("tsr_d2_time_s", "peak_contrast_time_s"):
                if key in fused and near.any():
                    d[key] = float(np.nanmedian(fused[key][near]))
    timings = {"wall_s": None, "process_s": time.perf_counter() - t_proc}
    report = {"survey": str(survey.path), "name": survey.name, "kind": "sequence", "resolution": b.resolution,
              "processes": processes, "thermography": th, "positions": records,
              "coverage": {"texels_on_charts": int(len(geometry.covered)), "texels_seen": int(seen.sum())},
              "maps": {name: {"file": f"{name}.exr", "min": float(np.nanmin(v)), "max": float(np.nanmax(v))}
                       for name, v in fused.items()},
              "defects": defects, "timings": timings}
    with outputs.staged_outputs(out, replaces=SEQUENCE_FILES) as stage:
        res = b.resolution
        for name, values in fused.items():
            texture = np.full(res * res, np.nan, np.float32)
            texture[geometry.covered] = values
            outputs.write_exr(stage / f"{name}.exr", texture.reshape(res, res))
        files = {f"{name}.exr": "fused map (texels of the mesh's UV map)" for name in fused}
        for rec in records:
            _link(stacks[rec["name"]], stage / f"{rec['name']}.h5")
            files[f"{rec['name']}.h5"] = "texel-by-time stack (HDF5: values, times, texels, cold, weight)"
        shutil.copyfile(survey.mesh, stage / ("mesh" + survey.mesh.suffix.lower()))
        files["mesh" + survey.mesh.suffix.lower()] = "the mesh whose UV map the maps use"
        report["files"] = files
        report["timings"]["wall_s"] = time.perf_counter() - started
        outputs.write_json(stage / "report.json", report)
    return {**report, "out": str(out)}


def _link(src: Path, dst: Path):
    """A hard link (the cache and the output share one file), else a copy."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)
