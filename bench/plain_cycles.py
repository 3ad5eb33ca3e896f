"""The floor every Cycles bake pays: a plain DIFFUSE bake of the survey's mesh at the same
resolution, lit by one ordinary point light instead of a CameraLight. Benches import it."""

import time

import numpy as np


def plain_bake_seconds(scene_data, resolution: int, device: str = "CPU", repeats: int = 3) -> float:
    """Median seconds of `repeats` plain bakes (the scene is restored afterwards)."""
    import bpy

    from thermal_twin.thermal_addon.scene import bake as B

    scene = bpy.context.scene
    for _, obj in scene_data.views:
        obj.hide_render = True
    lamp = bpy.data.objects.new("plain", bpy.data.lights.new("plain", "POINT"))
    scene.collection.objects.link(lamp)
    lamp.location = (6.0, -6.0, 4.0)
    with B.preserved_scene(scene, [scene_data.target]):
        B.configure_cycles(scene, device)
        mat, tex = B.bake_material()
        img = bpy.data.images.new("plain", resolution, resolution, float_buffer=True)
        B._swap_materials(scene_data.target, mat)
        lamp.hide_render = False
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            B._bake([scene_data.target], "DIFFUSE", tex, img)
            times.append(time.perf_counter() - t)
    return float(np.median(times))
