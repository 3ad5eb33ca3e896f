"""The add-on's images whose pixels the scene writes (projector images, bake results, charts, the
colour map) kept through File > Save and through Undo/Redo.

Blender keeps a generated image's pixels only in memory: a saved .blend stores its size and
colour, not its pixels, and an undo step restores it blank. A packed image's pixels are part of
the .blend and of every undo step, so packing is what keeps them. Packing is not done where the
pixels are written, because the headless bake writes many (42 projector images, the textures)
and packs only the copy it saves (app/twin_outputs.pack_and_save): the doors pack when a job
ends (operators/_run_job.py, before Blender records the undo step), and a save_pre handler packs
whatever is left before any save.
"""

import bpy
from bpy.app.handlers import persistent

SCRATCH = "Thermal Bake Scratch"  # bake.py's working image, removed when the bake ends: never worth packing
PREFIX = "Thermal "  # every image the add-on makes is named so; the user's own images are theirs to keep


def needs_packing(image, ours=()) -> bool:
    """Pixels held only in memory, in one of the add-on's images (by name, or a projector's):
    a generated image with data, or a packed one written since it was packed."""
    if not (image.name.startswith(PREFIX) or image.as_pointer() in ours) or image.name.startswith(SCRATCH):
        return False
    if image.type in ("RENDER_RESULT", "COMPOSITING") or not image.has_data:
        return False
    if image.packed_file is not None:
        return image.is_dirty
    return image.source == "GENERATED"


def pack_changed() -> list:
    """Pack every image of the add-on whose pixels would be lost (float images as OpenEXR with full float32
    precision, NaN kept; byte images as PNG); returns their names."""
    ours = {light.thermal.image.as_pointer() for light in bpy.data.lights
            if getattr(light, "thermal", None) is not None and light.thermal.is_projector and light.thermal.image}
    packed = []
    for image in bpy.data.images:
        if not needs_packing(image, ours):
            continue
        image.file_format = "OPEN_EXR" if image.is_float else "PNG"
        image.pack()
        packed.append(image.name)
    return packed


@persistent
def _pack_before_save(*_):
    pack_changed()


def register_handlers():
    if _pack_before_save not in bpy.app.handlers.save_pre:
        bpy.app.handlers.save_pre.append(_pack_before_save)


def unregister_handlers():
    if _pack_before_save in bpy.app.handlers.save_pre:
        bpy.app.handlers.save_pre.remove(_pack_before_save)
