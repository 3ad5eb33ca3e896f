"""Pinhole part of a camera model as Blender camera settings (pure: no bpy).

Blender's view plane (BKE_camera_params_compute_viewplane): with sensor fit HORIZONTAL the view
factor is the width W in pixels, with VERTICAL it is ycor * H, where ycor = pixel_aspect_y /
pixel_aspect_x. Shifts are in units of that view factor. Solving for COLMAP's fx, fy, cx, cy
(pixel centre convention does not matter here: cx, cy are continuous coordinates whose image
corner is (0, 0), as in Blender's view plane):
  ycor = fx / fy
  HORIZONTAL: lens = fx * sensor / W,  shift_x = (W/2 - cx) / W,          shift_y = (cy - H/2) * ycor / W
  VERTICAL:   lens = fy * sensor / H,  shift_x = (W/2 - cx) / (ycor * H), shift_y = (cy - H/2) / H
Distortion is not something Blender's camera can hold; it stays in the camera's ThermalCameraModel.
"""

from __future__ import annotations

from dataclasses import dataclass

from .models import Camera

SENSOR_MM = 36.0


@dataclass(frozen=True)
class BlenderIntrinsics:
    lens: float
    sensor_width: float
    sensor_height: float
    sensor_fit: str
    shift_x: float
    shift_y: float
    pixel_aspect_x: float
    pixel_aspect_y: float
    resolution_x: int
    resolution_y: int
    panoramic: bool = False


def blender_intrinsics(camera: Camera, sensor_mm: float = SENSOR_MM) -> BlenderIntrinsics:
    w, h = camera.width, camera.height
    if camera.spec.kind == "equirectangular":
        return BlenderIntrinsics(50.0, sensor_mm, sensor_mm, "AUTO", 0.0, 0.0, 1.0, 1.0, w, h, panoramic=True)
    fx, fy = camera.focal
    cx, cy = camera.principal_point
    ycor = fx / fy
    aspect_x, aspect_y = (1.0, ycor) if ycor >= 1.0 else (1.0 / ycor, 1.0)
    if w >= h:
        fit, lens = "HORIZONTAL", fx * sensor_mm / w
        shift_x, shift_y = (w / 2 - cx) / w, (cy - h / 2) * ycor / w
    else:
        fit, lens = "VERTICAL", fy * sensor_mm / h
        shift_x, shift_y = (w / 2 - cx) / (ycor * h), (cy - h / 2) / h
    return BlenderIntrinsics(lens, sensor_mm, sensor_mm, fit, shift_x, shift_y, aspect_x, aspect_y, w, h)
