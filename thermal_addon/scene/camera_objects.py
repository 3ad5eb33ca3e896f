"""Blender cameras from COLMAP cameras and poses, and making one of them the scene camera."""

import bpy
from mathutils import Matrix

from ..base.conventions import blender_matrix_world
from ..camera.blender_camera import blender_intrinsics


def apply_intrinsics(data, camera):
    """Set a bpy Camera's lens, sensor, shift from a Camera, and keep its full model."""
    bi = blender_intrinsics(camera)
    if bi.panoramic:
        data.type = "PANO"
        if hasattr(data, "panorama_type"):
            data.panorama_type = "EQUIRECTANGULAR"
    else:
        data.type = "PERSP"
        data.lens_unit = "MILLIMETERS"
        data.sensor_fit = bi.sensor_fit
        data.sensor_width = bi.sensor_width
        data.sensor_height = bi.sensor_height
        data.lens = bi.lens
        data.shift_x = bi.shift_x
        data.shift_y = bi.shift_y
    data.thermal.set_camera(camera)


def create_camera(name, camera, cam_from_world, collection, txn, clip=(0.01, 10000.0), display_size=0.2):
    data = txn.track(bpy.data.cameras.new(name))
    apply_intrinsics(data, camera)
    data.clip_start, data.clip_end = clip
    data.display_size = display_size
    obj = txn.track(bpy.data.objects.new(name, data))
    obj.matrix_world = Matrix(blender_matrix_world(cam_from_world).tolist())
    collection.objects.link(obj)
    return obj


def activate_camera(scene, obj):
    """Scene camera, resolution and pixel aspect from this camera's own model (Blender has one per scene)."""
    model = obj.data.thermal
    bi = blender_intrinsics(model.to_camera())
    render = scene.render
    render.resolution_x, render.resolution_y = bi.resolution_x, bi.resolution_y
    render.resolution_percentage = 100
    render.pixel_aspect_x, render.pixel_aspect_y = bi.pixel_aspect_x, bi.pixel_aspect_y
    scene.camera = obj
