"""Scene building for a survey: the mesh, its components and one projector per thermal view.

The headless bake and Blender's "Add Thermal Projectors" both build the scene here; either all
of it is made or, when anything fails, nothing is left behind.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..bake.edge_weights import SceneRays, pixel_rays, weight_image
from ..bake.pairing import pair_views
from ..base.compiled import compiled_kernels
from ..base.errors import InputError
from ..io.colmap import read_model
from ..io.frame_cache import FrameCache
from ..survey.schema import Survey


@dataclass
class SurveyScene:
    survey: Survey
    target: object  # the bpy mesh object baked
    views: list  # [(ThermalView, projector object)]
    rejected: list
    uv_name: str
    mesh_had_uv: bool
    timings: dict = field(default_factory=dict)  # seconds of the scene building: decode_s, weights_s, scene_s
    # the depth maps cast for the edge weights (float32, by view name) and the digest of the triangles
    # they were cast against: the projection engine's bake takes them instead of casting them again
    depths: dict = field(default_factory=dict)
    depths_digest: str = ""
    notes: list = field(default_factory=list)  # what the scene building chose for the user (a warning each)
    image_files: object = None  # projectors.ImageFiles: the projectors' images as files (build_scene's image_folder)


# the depth maps the scene build keeps for the bake (1.3 MB a 640 x 512 view): beyond this much
# the bake casts the rest again (25 ms a view) rather than the scene holding every view's
# (a flight of 1,300 views: 1.7 GB)
DEPTHS_KEPT_BYTES = 512 * 2**20


def build_scene(survey: Survey, shard: slice | None = None, progress=None, parents=None,
                keep=None, cache=None, frames: bool = True, image_folder=None) -> SurveyScene:
    """Mesh, projectors (with edge-aware weights) in the current Blender file; all or nothing.

    parents maps COLMAP image names to camera objects: each projector is parented to the RGB
    camera of its view, so moving that camera moves its projector (and the rig stays fixed).
    keep(view) -> bool, when given, picks views (e.g. leave-one-out: every view but one).
    progress(done, total, view name) after each projector. cache (a ViewCache): each view's edge
    weights are taken from it when there, and stored in it when made. frames: decode through the
    decoded-frame cache (frame_cache.py). image_folder: the projectors' images are OpenEXR files
    there (projectors.ImageFiles: a headless bake's memory does not grow with the views); without
    it they are generated images, as a Blender session's are.
    """
    import bpy

    from ..scene import projectors as proj
    from ..scene.bake import ensure_uv
    from ..scene.collections import kind_collection
    from ..scene.component_sources import tag_after_join, tag_before_join
    from ..scene.mesh_arrays import triangle_components, world_triangles
    from ..scene.mesh_import import import_mesh
    from ..scene.registration import ensure_registered
    from ..scene.transaction import atomic, new_ids_since, remove_ids, snapshot_ids

    ensure_registered()
    if survey.mesh is None:
        raise InputError("[reconstruction] mesh is required for a texture bake (or give [reconstruction] points, "
                         "or [bake] target = \"points\" for a point twin)", survey.path)
    model = read_model(survey.colmap)
    views, rejected = pair_views(survey, model)
    views = views[shard] if shard is not None else views
    if keep is not None:
        views = [v for v in views if keep(v)]
    before = snapshot_ids()
    rows_before = len(bpy.context.scene.thermal.components)
    t0 = time.perf_counter()
    timings = {"decode_s": 0.0, "weights_s": 0.0}
    try:
        meshes = import_mesh(survey.mesh, split=survey.component_source == "objects")
        tag_before_join(bpy.context.scene, survey, meshes)
        target = _single_target(bpy, meshes)
        notes = tag_after_join(bpy.context.scene, survey, target)
        had_uv = bool(target.data.uv_layers)
        uv_name = ensure_uv(target)
        rays = SceneRays(*world_triangles(target), labels=triangle_components(target))
        # numba's import and probe (1-1.5 s, once a process; a bake starts them on a thread when it
        # starts, base.compiled.kernels_loading): waited for here, not in the first view's weights
        compiled_kernels()
        depths, kept_bytes = {}, 0
        files = proj.ImageFiles(image_folder) if image_folder is not None else None
        weights_ahead = _WeightsAhead(rays, survey, cache, views)
        templates = proj.LightTemplates()
        with atomic() as txn, weights_ahead:
            coll = kind_collection("Projectors", txn)
            made = []
            for k, view in enumerate(views):
                tv = time.perf_counter()
                values = view_values(survey, view, frames)
                timings["decode_s"] += time.perf_counter() - tv
                weights, depth = weights_ahead.take(k)  # and the next view's rays cast while this one is made
                if depth is not None and kept_bytes + depth.size * 4 <= DEPTHS_KEPT_BYTES:
                    depths[view.name] = depth.astype(np.float32)  # what the bake's engine reads (float32)
                    kept_bytes += depth.size * 4
                image = proj.thermal_image(f"Thermal {view.name}", values, weights, txn, files)
                parent = (parents or {}).get(view.colmap_image)
                obj = proj.create_projector(f"Projector {view.name}", view, image, coll, txn,
                                            lookup=survey.bake.lookup, parent=parent, templates=templates)
                made.append((view, obj))
                if progress:
                    progress(k + 1, len(views), view.name)
        templates.remove()
    except BaseException:
        remove_ids(new_ids_since(before))
        rows = bpy.context.scene.thermal.components
        while len(rows) > rows_before:
            rows.remove(len(rows) - 1)
        raise
    timings["weights_s"] = weights_ahead.seconds
    timings["scene_s"] = time.perf_counter() - t0  # all of it: mesh import, decoding, weights, projectors
    return SurveyScene(survey, target, made, rejected, uv_name, had_uv, timings, depths, rays.digest, notes, files)


class _WeightsAhead:
    """Each view's edge weights (from the cache, or its depth map cast and weighed) on a thread of
    their own, a view ahead of the main thread, which decodes the images and makes the projectors
    in Blender meanwhile: embree's rays and the compiled passes leave the main thread free for
    about half the work (the facade's 42 views: 45 ms a view of weights beside 35 ms of
    decoding, image and projector). take(k) starts view k + 1's and waits for view k's (weights,
    its depth map or None when cached); leaving the block waits for what is still running.
    seconds: the weights' own."""

    def __init__(self, rays, survey: Survey, cache, views):
        from concurrent.futures import ThreadPoolExecutor

        self._rays, self._bake, self._cache, self._views = rays, survey.bake, cache, views
        self._pool = ThreadPoolExecutor(1)
        self._pending = {}
        self.seconds = 0.0

    def _weights(self, view):
        t = time.perf_counter()
        shape = (view.camera.height, view.camera.width)  # view_values holds the image to it
        weights = self._cache.load_weights(view, shape) if self._cache is not None else None
        depth = None
        if weights is None:
            depth, labels = self._rays.depth_and_labels(view.camera, view.thermal_from_world, pixel_rays(view.camera))
            weights = weight_image(depth, self._bake.edge_margin_px, labels, self._bake.component_edge_px)
            if self._cache is not None:
                self._cache.store_weights(view, weights)
        return weights, depth, time.perf_counter() - t

    def _start(self, k):
        if k < len(self._views) and k not in self._pending:
            self._pending[k] = self._pool.submit(self._weights, self._views[k])

    def take(self, k):
        self._start(k)
        self._start(k + 1)
        weights, depth, seconds = self._pending.pop(k).result()
        self.seconds += seconds
        return weights, depth

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._pool.shutdown(wait=True, cancel_futures=True)
        return False


def view_values(survey: Survey, view, frames: bool = True):
    """A view's thermal image in the survey's value units, checked against its camera's size.
    frames: through the decoded-frame cache (frame_cache.py; False with --no-cache)."""
    values = FrameCache.for_survey(survey, frames).read(view.image_path, survey.format, survey.nodata,
                                                        kelvin=survey.values == "kelvin",
                                                        rjpeg_celsius=survey.values == "celsius")
    if values.shape != (view.camera.height, view.camera.width):
        raise InputError(f"image is {values.shape[1]}x{values.shape[0]}, the thermal camera "
                         f"{view.camera.width}x{view.camera.height}", view.image_path)
    return values


def load_survey_scene(survey: Survey, shard: slice | None = None, progress=None, cache=None,
                      frames: bool = True, image_folder=None) -> SurveyScene:
    """COLMAP cameras and points, the mesh, the projectors (each parented to its view's camera):
    what "Add Thermal Projectors" does in Blender, and what a bake saves in its .blend."""
    from ..scene.colmap_import import import_colmap
    from ..scene.registration import ensure_registered
    from ..scene.transaction import new_ids_since, remove_ids, snapshot_ids

    ensure_registered()
    before = snapshot_ids()
    imported = import_colmap(survey.colmap, survey.rgb_images)
    parents = {o.data.thermal.image_name: o for o in imported.cameras}
    try:
        return build_scene(survey, shard, progress=progress, parents=parents, cache=cache, frames=frames,
                           image_folder=image_folder)
    except BaseException:
        remove_ids(new_ids_since(before))
        raise


def _single_target(bpy, meshes):
    from ..scene.selection import select_only

    if len(meshes) == 1:
        return meshes[0]
    select_only(meshes)
    bpy.ops.object.join()
    return bpy.context.view_layer.objects.active
