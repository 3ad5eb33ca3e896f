"""The files of a baked twin: textures, mesh, preview, report.json, deliverables and the .blend."""

from __future__ import annotations

import os
import shutil
import time
from contextlib import contextmanager
from functools import partial
from pathlib import Path

import numpy as np

from ..bake.checks import EmptyTwin, check_seen  # noqa: F401  (EmptyTwin: point_bake imports it from here)
from ..base.compiled import kernels_in_use
from ..geo.georeference import scale_of
from ..io import outputs
from ..io.pose_hints import views_metadata
from ..radiometry.probe_fit import calibrate_fused
from .survey_scene import SurveyScene

# Every file a bake can write: a run into a folder holding one that no run of ours wrote is refused
TWIN_FILES = ("temperature.exr", "raw.exr", "apparent.exr", "views.exr", "std.exr", "mesh.obj", "mesh.ply",
              "mesh.stl", "mesh.glb", "mesh.gltf", "preview.png", "report.json", "components.csv", "report.html",
              "twin.glb", "inspection.ifc", "thermal_twin.blend")
# The folder of the projectors' images, beside the .blend that reads them (//projectors/...)
PROJECTOR_IMAGES = "projectors"


@contextmanager
def projector_stage(out: Path):
    """Where a headless run's scene build writes the projectors' images (build_scene's
    image_folder): a private folder inside `out`, which write_outputs moves into the twin; removed
    when the run ends, so a failed or shard-only run leaves none."""
    outputs.refuse_unlisted(out, files=TWIN_FILES)  # before the scene is built, not after the bake
    with outputs.run_stage(out, folders=(PROJECTOR_IMAGES,)) as stage:
        yield stage / PROJECTOR_IMAGES




def write_outputs(out: Path, scene_data: SurveyScene, result, mode: str, extra=None, started=None, also=None):
    """The twin's files into `out`, all of one run: written into a staging folder inside it and
    swapped in at the end (outputs.staged_outputs), so `out` never mixes two runs.

    extra: more report keys; started: perf_counter() at the start of the run (for timings.wall_s);
    also(folder) -> dict: writes a command's own files beside the twin's and returns report keys."""
    fused = result.fusion.result(mode, scene_data.survey.bake.min_views)
    check_seen(fused.value, scene_data.survey.bake.min_views, path=scene_data.survey.path)
    from ..scene.mesh_arrays import arrays_held

    # the target's arrays read once for the statistics, the page, the GLB and the IFC
    with outputs.staged_outputs(out, replaces=TWIN_FILES) as stage, arrays_held():
        report, images = _write_files(stage, scene_data, result, mode, fused, extra, started, also,
                                      take_images=partial(_take_projector_images, stage, scene_data))
    if images:
        from ..scene.projectors import relink_images

        relink_images(images, out / PROJECTOR_IMAGES)  # where this session's images now lie
    return report


def _take_projector_images(stage: Path, scene_data: SurveyScene) -> list:
    """The projectors' images written to their files (those still in memory), the files moved into
    the twin's folder of them, and their Blender images relinked there; [] when the projectors'
    images are generated (a Blender session's)."""
    files = scene_data.image_files
    if files is None:
        return []
    from ..scene.projectors import file_images, relink_images

    files.flush()
    images = file_images(scene_data.views)
    os.replace(files.folder, stage / PROJECTOR_IMAGES)
    relink_images(images, stage / PROJECTOR_IMAGES)
    return images


def _write_files(out: Path, scene_data: SurveyScene, result, mode: str, fused, extra, started, also=None,
                 take_images=list):
    """temperature.exr (+ raw.exr), views.exr, std.exr, mesh, report.json, preview.png, thermal_twin.blend
    (which reads the projectors' images, files in out/projectors, by relative paths). take_images()
    writes the projectors' files and returns their images: called once the statistics and the
    textures' files are under way on the threads, which its Blender writes do not wait for.
    Returns (report, the projectors' images)."""
    import bpy

    from ..scene.bake_result import BAKED_IMAGE, VIEWS_IMAGE, show_result
    from ..scene.deliverables import write_deliverables, write_viewer_glb
    from ..scene.georeference import placed_in_crs
    from ..scene.review import preview_image
    from ..scene.twin_view import review_ready

    survey = scene_data.survey
    t_outputs = time.perf_counter()
    with _OutputTimer() as timer:
        temperature, radiometry = calibrate_fused(survey, result.positions, fused.value.astype(np.float64))
        temperature = temperature.astype(np.float32)
        std = fused.std * (abs(survey.slope) if survey.slope is not None and survey.values == "raw" else 1.0)
        if radiometry.get("source") == "probes":
            std = fused.std * abs(radiometry["slope"])
        geo = (extra or {}).get("georeference")
        timer.lap("radiometry")
        inspection = _PendingInspection(timer, scene_data, result, temperature, fused.count, radiometry["unit"],
                                        scale_of(geo))
        timer.lap("emissivity")
        if inspection.emissivity["applied"]:  # keep what the camera saw beside the object temperature
            timer.start("apparent.exr", outputs.write_exr, out / "apparent.exr", result.texture(temperature))
            temperature = inspection.temperature.astype(np.float32)
        temp_img = result.texture(temperature)
        # the scene's result images read these two files (show_result's files): queued first of the textures'
        temperature_written = timer.start("temperature.exr", outputs.write_exr, out / "temperature.exr", temp_img)
        views_img = result.texture(fused.count.astype(np.float32), fill=0.0)
        views_written = timer.start("views.exr", outputs.write_exr, out / "views.exr", views_img)
        if survey.values == "raw" and radiometry["unit"] == "C":
            timer.start("raw.exr", outputs.write_exr, out / "raw.exr", result.texture(fused.value))
        timer.start("std.exr", outputs.write_exr, out / "std.exr", result.texture(std))
        timer.lap("textures (the EXRs' own time is beside)")
        images = take_images()
        if images:
            timer.lap(f"{PROJECTOR_IMAGES}/")
        mesh_file = _write_mesh(out, scene_data)
        timer.lap("mesh")
        line = ((radiometry["slope"], radiometry["intercept"]) if radiometry.get("slope") is not None
                and radiometry.get("intercept") is not None else (1.0, 0.0))
        vmin, vmax = show_result(scene_data.target, result, temp_img, fused.count, scene_data.uv_name,
                                 units=radiometry["unit"], line=line,
                                 emissivity_applied=bool(inspection.emissivity["applied"]),
                                 files=(out / "temperature.exr", out / "views.exr"))
        timer.lap("review material")
        # the GLB before the preview, which renders the temperature image: its file is being written
        with placed_in_crs(bpy.context.scene, geo):  # (the statistics still running beside it)
            glb = write_viewer_glb(out, scene_data.target, scene_data.uv_name, temp_img, vmin, vmax, geo)
        timer.lap("twin.glb")
        result_images = [_read_when_written(temperature_written, BAKED_IMAGE)]
        timer.lap("waiting for temperature.exr")
        centres = [v.thermal_from_world.centre for v, _ in scene_data.views]
        preview = preview_image(scene_data.target, centres, float(vmin), float(vmax), radiometry["unit"])
        outputs.write_png(out / "preview.png", preview)  # report.html embeds it: written before
        timer.lap("preview.png")
        found = inspection.result()
        timer.lap("waiting for the statistics")
        result_images.append(_read_when_written(views_written, VIEWS_IMAGE))  # long written by now
        report = _report(survey, mode, result, radiometry, found, scene_data, mesh_file, vmin, vmax, extra)
        if also is not None:
            report.update(also(out))
            timer.lap("the command's own files")
        # deliverables with geometry (GLB, IFC, the .blend) go into the CRS
        with placed_in_crs(bpy.context.scene, geo):
            report["files"] = write_deliverables(out, scene_data.target, scene_data.uv_name, report, temp_img,
                                                 views_img, glb=glb)
        if images:
            report["files"][PROJECTOR_IMAGES] = (f"the {len(images)} projectors' thermal images (OpenEXR), which "
                                                 "thermal_twin.blend reads: keep the folder beside it")
        timer.lap("components.csv, report.html, inspection.ifc")
        if started is not None:
            report["timings"]["outputs_s"] = time.perf_counter() - t_outputs
        # the .blend before report.json, so that the report can say what it cost
        with review_ready(bpy.context.scene, scene_data.target, centres, float(vmin), float(vmax),
                          radiometry["unit"]):
            with placed_in_crs(bpy.context.scene, geo):
                # a copy made ready to review; this scene stays
                pack_and_save(out / "thermal_twin.blend", images, result_images)
        timer.lap("thermal_twin.blend")
    report["timings"]["outputs"] = timer.seconds
    if started is not None:
        report["timings"]["wall_s"] = time.perf_counter() - started
    outputs.write_json(out / "report.json", report)
    return report, images


def _read_when_written(written, image_name: str):
    """The scene's image that reads one of show_result's files, once that file's write (the
    future `written`) is done, told to read it afresh: whatever asked for its pixels before found
    the file half written."""
    import bpy

    written.result()
    image = bpy.data.images[image_name]
    image.reload()
    return image


class _OutputTimer:
    """Seconds per output for report.json's timings.outputs, and the work done on threads beside
    the Blender work that follows (mesh, review material, preview render, GLB): the texture files
    (OpenCV's EXR encoder, ZIP compression, runs without the GIL) and the statistics (numpy's
    sorts and reductions, and the compiled loops, mostly without it). Leaving the block waits for
    all of it and raises the first failure."""

    def __init__(self):
        from concurrent.futures import ThreadPoolExecutor

        self.seconds = {}
        self._pool = ThreadPoolExecutor(2)
        self._running = []
        self._last = time.perf_counter()

    def lap(self, name: str):
        now = time.perf_counter()
        self.seconds[name] = now - self._last
        self._last = now

    def start(self, name: str, work, *args):
        """work(*args) on a thread; its own seconds under `name`. Returns its future."""
        def timed():
            t = time.perf_counter()
            try:
                return work(*args)
            finally:
                self.seconds[name] = time.perf_counter() - t

        future = self._pool.submit(timed)
        self._running.append(future)
        return future

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        try:
            for future in self._running:
                if exc_type is None:
                    future.result()
                else:  # the block failed first: wait for the threads, report the block's failure
                    future.exception()
        finally:
            self._pool.shutdown(wait=True)
        return False


class _PendingInspection:
    """A bake's inspection: the emissivity correction made at once (the textures need the object
    temperatures), the statistics and anomalies on a thread (1-1.5 s at 2048^2, beside the
    preview render and the GLB); result() waits for them and puts the anomalies in the scene."""

    def __init__(self, timer: _OutputTimer, scene_data: SurveyScene, result, apparent, counts, units: str,
                 length_scale: float):
        import bpy

        from ..inspection.summary import emissivity_corrected, inspect
        from ..scene.inspect_scene import inspection_settings

        self._scene, self._units = bpy.context.scene, units
        settings = inspection_settings(self._scene, scene_data.target, length_scale)  # Blender's data: read here
        corrected = emissivity_corrected(result.component, apparent, settings["components"], units)
        self.temperature, self.emissivity = corrected
        self._future = timer.start("statistics and anomalies", partial(
            inspect, result.resolution, result.covered, result.positions, result.component, apparent, counts,
            units=units, corrected=corrected, **settings))

    def result(self):
        from ..scene.anomaly_markers import show_anomalies

        found = self._future.result()
        show_anomalies(self._scene, found.anomalies, self._units)
        return found


def _report(survey, mode, result, radiometry, found, scene_data, mesh_file, vmin, vmax, extra) -> dict:
    """report.json's keys, but the files and the outputs' timings."""
    import bpy

    from ..scene.deliverables import inspection_report, survey_date

    report = {
        "survey": str(survey.path),
        "name": survey.name,
        "fusion": mode,
        "engine": survey.bake.engine,
        **({"kernels": kernels_in_use()} if survey.bake.engine == "projection" else {}),
        "resolution": result.resolution,
        "radiometry": radiometry,
        **inspection_report(found, radiometry["unit"], bpy.context.scene),
        "views": {"used": [vars(r) for r in result.views], "rejected": scene_data.rejected,
                  "metadata": views_metadata([v for v, _ in scene_data.views])},
        "timings": {**scene_data.timings, **result.timings},
        **({"harmonisation": result.harmonisation} if result.harmonisation else {}),
        "mesh": mesh_file,
        "value_range_2_98": [float(vmin), float(vmax)],
        **survey_date(survey.date),
    }
    report.update(extra or {})
    return report


def _write_mesh(out: Path, scene_data: SurveyScene) -> str:
    """The mesh with the UV map the textures use: the input file itself when it had UVs."""
    import bpy

    from ..scene.selection import select_only

    src = scene_data.survey.mesh
    if scene_data.mesh_had_uv:
        dst = out / ("mesh" + src.suffix.lower())
        shutil.copyfile(src, dst)
        mtl = src.with_suffix(".mtl")
        if src.suffix.lower() == ".obj" and mtl.is_file():
            shutil.copyfile(mtl, out / mtl.name)
        return dst.name
    dst = out / "mesh.obj"
    select_only([scene_data.target])
    bpy.ops.wm.obj_export(filepath=str(dst), export_selected_objects=True, export_uv=True, export_materials=False,
                          forward_axis="Y", up_axis="Z", apply_modifiers=False)
    return dst.name


def pack_and_save(path: Path, images=(), files=()):
    """The .blend, its generated float images packed; `images` (files in PROJECTOR_IMAGES beside
    it) referenced by paths relative to it, so the folder can move with its twin; `files`
    (images that read a file of the twin's, show_result's) packed as those files are: the
    .blend keeps the bake's textures even when it leaves the folder."""
    import bpy

    from ..scene.projectors import relink_images

    for image in bpy.data.images:
        if image.source == "GENERATED" and image.is_float and not image.packed_file:
            image.pack()
    for image in files:
        if not image.packed_file:
            image.pack()  # the file's bytes as they are: no second encoding
    own = [(image, image.filepath_raw) for image in files]
    for image, file in own:  # what an unpack writes to: the file beside the .blend
        image.filepath_raw = "//" + Path(file).name
    where = Path(path).parent / PROJECTOR_IMAGES
    relink_images(images, "//" + PROJECTOR_IMAGES)
    try:
        with outputs.atomic_path(path) as tmp:  # (a temporary folder: Blender must not remap "//" to it)
            bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, compress=True, relative_remap=False)
    finally:
        relink_images(images, where)
        for image, file in own:
            image.filepath_raw = file
