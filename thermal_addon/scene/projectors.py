"""CameraLight projectors: a spot light per thermal view whose shader is the full thermal camera.

The light (spot size 180 deg, radius 0, constant falloff) sits at the thermal camera's centre,
oriented like the thermal camera. Its shader maps the direction to the shaded point through the
shared "Thermal Camera Model" node group to a pixel, looks up the prepared thermal image there and
emits (value * w, w, valid) inside the frame and (0, 0, 0) outside; Cycles' shadow rays give
visibility. The prepared image holds R = value * w, G = w, B = 1 where the sensor has data.
"""

import math
import os
from contextlib import contextmanager
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from ..bake.pairing import ThermalView
from ..bake.projection import prepared_rgba
from ..base.conventions import blender_matrix_world, cam_from_world_of_blender
from ..camera.generic import generic_inputs
from .camera_model_nodes import camera_model_group

MODEL_NODE = "Thermal Camera Model"
IMAGE_NODE = "Thermal Image"
EXACT_NODE = "Exact Emission"  # (v w, w, valid) inside the frame: what bakes read
REVIEW_NODE = "Review Colour"  # false colour of v for the rendered viewport
EMISSION_NODE = "Emission"
RANGE_NODE = "Display Range"
OPACITY_NODE = "Opacity"


VALUE_IN_ALPHA = "thermal_value_in_alpha"  # on a projector's image: A holds the view's own value


def thermal_image(name: str, values: np.ndarray, weights: np.ndarray, txn=None, files=None):
    """A float, Non-Color Blender image holding a prepared thermal view (exact float32 values).

    files (ImageFiles): the image becomes an OpenEXR file there, which the Blender image reads when
    its pixels are wanted and lets go of after (release_pixels): a headless bake of 1,300 views does
    not keep 1,300 images in memory. Without it the image stays generated in memory, as a Blender
    session's projectors do (packed when saved)."""
    h, w = values.shape
    image = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True, is_data=True)
    if txn is not None:
        txn.track(image)
    _as_thermal(image)
    rgba = prepared_rgba(values, weights, reuse=True)  # copied into Blender's buffer at once
    image.pixels.foreach_set(rgba.ravel())
    image.update()
    if files is not None:
        files.add(image, name, rgba.nbytes)
    return image


def _as_thermal(image):
    image.colorspace_settings.name = "Non-Color"
    image.alpha_mode = "NONE"  # A is the value (projection.prepared_rgba), not a coverage to multiply by
    image.file_format = "OPEN_EXR"  # packing keeps float data
    image[VALUE_IN_ALPHA] = True


# the projector images a headless scene build keeps in memory before it writes the oldest to their
# files (about 50 views of 640 x 512): a survey of that size is baked from memory and written once
# at the end, a flight of 1,300 views holds no more than this
IMAGES_KEPT_BYTES = 256 * 2**20


class ImageFiles:
    """Projector images that end as OpenEXR files in one folder, each then read by its Blender
    image from the file when its pixels are wanted.

    The images are made in memory; once they hold more than kept_bytes the oldest is written and
    turned into a file image (it holds no pixels until read), and flush() writes the rest (what
    the .blend references). Blender's own writer encodes them (Image.save_render, the scene's
    settings set for the write and put back): ZIP-compressed float32, exact, in 20-40 ms a 640 x
    512 view, where OpenCV's single-threaded encoder takes 85 ms."""

    def __init__(self, folder: Path, kept_bytes: int = IMAGES_KEPT_BYTES):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.kept_bytes = kept_bytes
        self._kept = []  # [(image, its file, bytes)]: in memory, not written yet
        self._bytes = 0  # theirs
        self._names = set()  # the files written, lower case: two views never share one

    def add(self, image, name: str, nbytes: int):
        self._kept.append((image, self.folder / self._file_for(name), nbytes))
        self._bytes += nbytes
        while self._bytes > self.kept_bytes:
            self._write(*self._kept.pop(0))

    def flush(self):
        """Every image written to its file and read from it from now on."""
        while self._kept:
            self._write(*self._kept.pop(0))

    def _write(self, image, path: Path, nbytes: int):
        self._bytes -= nbytes
        scene = bpy.context.scene
        with _exr_settings(scene.render.image_settings):
            image.save_render(str(path), scene=scene)
        image.source = "FILE"  # read from the file from now on: its pixels in memory go
        image.filepath = str(path)

    def _file_for(self, name: str) -> str:
        """The image's file name, numbered where another view's name came out the same (names
        that differ only in characters a file system refuses, or in case on one that ignores it)."""
        base = file = file_name(name)
        k = 1
        while file.lower() in self._names:
            k += 1
            file = f"{base[:-4]} ({k}).exr"
        self._names.add(file.lower())
        return file


def file_name(image_name: str) -> str:
    """The file of a projector image: its name, with what no file system takes replaced."""
    return "".join(c if c.isalnum() or c in " ._-" else "_" for c in image_name).strip(" .") + ".exr"


@contextmanager
def _exr_settings(settings):
    """The scene's output settings as a float32 ZIP OpenEXR for one write, then as they were."""
    want = (("file_format", "OPEN_EXR"), ("color_mode", "RGBA"), ("color_depth", "32"), ("exr_codec", "ZIP"))
    before = [(k, getattr(settings, k)) for k, _ in want]
    for k, v in want:
        setattr(settings, k, v)
    try:
        yield
    finally:
        for k, v in before:  # the format first: it says which depths and codecs the others may take
            setattr(settings, k, v)


def file_images(views) -> list:
    """The projectors' images that are files (ImageFiles), not packed."""
    images = [obj.data.node_tree.nodes[IMAGE_NODE].image for _, obj in views]
    return [im for im in images if im is not None and im.source == "FILE" and im.packed_file is None]


def relink_images(images, folder):
    """Each file image read from `folder` (a path, or "//..." relative to the .blend), by its file's name."""
    relative = str(folder).startswith("//")
    for image in images:
        name = Path(image.filepath).name
        image.filepath = f"{folder}/{name}" if relative else str(Path(folder) / name)


def release_pixels(image):
    """Frees a file image's pixels once read (Blender reads the file again when they are wanted);
    a generated image's pixels are its only copy and stay."""
    if image is not None and image.source == "FILE":
        image.buffers_free()


def image_pixels(image) -> np.ndarray:
    """The image's pixels as float32 RGBA, Blender row order, flat; a file image's then released."""
    buf = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(buf)
    release_pixels(image)
    return buf


def _use_nodes(idblock):
    if bpy.app.version < (5, 0, 0) or not getattr(idblock, "use_nodes", True):
        idblock.use_nodes = True


def build_light_tree(light, camera, image, lookup="linear"):
    _use_nodes(light)
    tree = light.node_tree
    tree.nodes.clear()
    nodes, links = tree.nodes, tree.links
    coords = nodes.new("ShaderNodeTexCoord")
    coords.location = (-800, 0)
    model = nodes.new("ShaderNodeGroup")
    model.name = model.label = MODEL_NODE
    model.node_tree = camera_model_group()
    model.location = (-550, 0)
    links.new(coords.outputs["Normal"], model.inputs["Direction"])
    set_model_inputs(model, camera)
    tex = nodes.new("ShaderNodeTexImage")
    tex.name = tex.label = IMAGE_NODE
    tex.image = image
    tex.interpolation = "Closest" if lookup == "nearest" else "Linear"
    tex.extension = "CLIP"
    tex.location = (-300, 100)
    links.new(model.outputs["UV"], tex.inputs["Vector"])
    scale = nodes.new("ShaderNodeVectorMath")
    scale.name = scale.label = EXACT_NODE
    scale.operation = "SCALE"
    scale.location = (-50, 100)
    links.new(tex.outputs["Color"], scale.inputs[0])
    links.new(model.outputs["Inside"], scale.inputs["Scale"])
    _review_branch(tree, tex, model)
    falloff = nodes.new("ShaderNodeLightFalloff")
    falloff.name = falloff.label = OPACITY_NODE
    falloff.inputs["Strength"].default_value = 1.0
    falloff.inputs["Smooth"].default_value = 0.0
    falloff.location = (-50, -150)
    emission = nodes.new("ShaderNodeEmission")
    emission.name = EMISSION_NODE
    emission.location = (400, 0)
    links.new(scale.outputs["Vector"], emission.inputs["Color"])
    links.new(falloff.outputs["Constant"], emission.inputs["Strength"])
    out = nodes.new("ShaderNodeOutputLight")
    out.location = (600, 0)
    links.new(emission.outputs["Emission"], out.inputs["Surface"])


def _review_branch(tree, tex, model):
    """value = R / G, mapped through the display range to a false colour, for review in the viewport."""
    from .false_colour import false_colour_ramp

    nodes, links = tree.nodes, tree.links
    sep = nodes.new("ShaderNodeSeparateColor")
    links.new(tex.outputs["Color"], sep.inputs["Color"])
    ratio = nodes.new("ShaderNodeMath")
    ratio.operation = "DIVIDE"
    links.new(sep.outputs["Red"], ratio.inputs[0])
    links.new(sep.outputs["Green"], ratio.inputs[1])
    _, ramp = false_colour_ramp(tree, ratio.outputs[0], RANGE_NODE)
    masked = nodes.new("ShaderNodeVectorMath")
    masked.name = masked.label = REVIEW_NODE
    masked.operation = "SCALE"
    links.new(ramp.outputs["Color"], masked.inputs[0])
    inside_valid = nodes.new("ShaderNodeMath")
    inside_valid.operation = "MULTIPLY"
    links.new(model.outputs["Inside"], inside_valid.inputs[0])
    links.new(sep.outputs["Blue"], inside_valid.inputs[1])
    links.new(inside_valid.outputs[0], masked.inputs["Scale"])


def is_review(light) -> bool:
    links = light.node_tree.nodes[EMISSION_NODE].inputs["Color"].links
    return bool(links) and links[0].from_node.name == REVIEW_NODE


def set_display(light, review: bool, vmin=None, vmax=None, opacity=None):
    """Switch a projector between its exact bake emission and the false-colour review (a relink,
    so the bake path never passes through a mix that could alter its values)."""
    tree = light.node_tree
    nodes = tree.nodes
    if review != is_review(light):
        source = nodes[REVIEW_NODE if review else EXACT_NODE]
        tree.links.new(source.outputs["Vector"], nodes[EMISSION_NODE].inputs["Color"])
    if vmin is not None:
        nodes[RANGE_NODE].inputs["From Min"].default_value = vmin
    if vmax is not None:
        nodes[RANGE_NODE].inputs["From Max"].default_value = vmax
    if opacity is not None:
        nodes[OPACITY_NODE].inputs["Strength"].default_value = opacity


def update_projector(light):
    """Push the projector's ThermalCameraModel into its node inputs (live edits, no rebuild)."""
    set_model_inputs(light.node_tree.nodes[MODEL_NODE], light.thermal.camera.to_camera())


def set_model_inputs(model_node, camera):
    """Write a Camera's parameters into a projector's model node (live: no rebuild needed)."""
    for name, value in generic_inputs(camera).items():
        model_node.inputs[name].default_value = value


def _projector_light(name: str, camera, image, lookup: str):
    light = bpy.data.lights.new(name, "SPOT")
    light.spot_size = math.pi
    light.spot_blend = 0.0
    light.shadow_soft_size = 0.0
    light.energy = 1.0
    if hasattr(light, "use_soft_falloff"):
        light.use_soft_falloff = False
    light.show_cone = False
    build_light_tree(light, camera, image, lookup)
    return light


class LightTemplates:
    """One projector light per camera and lookup, its node tree built once, that the projectors of
    a scene build copy (2 ms a view instead of 8-9 ms building the tree's 20 nodes and links
    through Python). remove() deletes the templates; a failed build's cleanup removes them with
    everything else it made."""

    def __init__(self):
        self._lights = {}

    def light(self, name: str, camera, image, lookup: str):
        key = (camera, lookup)
        template = self._lights.get(key)
        if template is None:
            template = self._lights[key] = _projector_light("Thermal projector template", camera, None, lookup)
        light = template.copy()
        light.name = name
        light.node_tree.nodes[IMAGE_NODE].image = image
        return light

    def remove(self):
        for light in self._lights.values():
            bpy.data.lights.remove(light)
        self._lights.clear()


def create_projector(name, view, image, collection, txn, lookup="linear", parent=None, templates=None):
    """templates (LightTemplates): the light copied from its camera's template, else built."""
    if templates is not None:
        light = txn.track(templates.light(name, view.camera, image, lookup))
    else:
        light = txn.track(_projector_light(name, view.camera, image, lookup))
    props = light.thermal
    props.is_projector = True
    props.camera.set_camera(view.camera)
    props.camera.image_name = view.image_path.name
    props.captured_at = captured_at(view.image_path)
    props.image = image
    obj = txn.track(bpy.data.objects.new(name, light))
    collection.objects.link(obj)
    world = Matrix(blender_matrix_world(view.thermal_from_world).tolist())
    if parent is not None:
        obj.parent = parent
        obj.matrix_parent_inverse = parent.matrix_world.inverted()
    obj.matrix_world = world
    obj["thermal_view"] = view.index
    return obj


def captured_at(image_path) -> str:
    """The image's EXIF capture time ("YYYY:MM:DD HH:MM:SS"), or "" where it has none (not a JPEG,
    not a file, no DateTimeOriginal)."""
    from pathlib import Path

    from ..base.errors import InputError
    from ..io.pose_hints import read_pose_hints

    path = Path(image_path)
    if path.suffix.lower() not in (".jpg", ".jpeg") or not path.is_file():
        return ""
    try:
        return read_pose_hints(path).captured_at or ""
    except InputError:  # unreadable EXIF: no time (harmonising in capture time then names this projector)
        return ""


def projectors(scene=None):
    scene = scene or bpy.context.scene
    return sorted((o for o in scene.objects if o.type == "LIGHT" and o.data.thermal.is_projector),
                  key=lambda o: o.get("thermal_view", 0))


def views_from_projectors(scene) -> list:
    """(ThermalView, projector) for every projector in the scene, posed where it is now (live edits count)."""
    out = []
    for obj in projectors(scene):
        props = obj.data.thermal
        pose = cam_from_world_of_blender(np.array(obj.matrix_world))
        view = ThermalView(int(obj.get("thermal_view", len(out))), obj.name, Path(props.camera.image_name),
                           props.camera.to_camera(), pose, props.camera.image_name, -1)
        out.append((view, obj))
    return out


def projector_capture_seconds(views, mode: str):
    """Each projector's capture time in seconds since the first, for the harmonise modes that model
    the drift in time; None for the other modes, and when a projector has none (its image had no
    EXIF capture time): every view the bake holds is estimated without times, which only fill in
    the views that share too little with the others (radiometry.offsets.fill_offsets). The
    projectors keep their images' EXIF time (captured_at), which a packed image has lost."""
    from ..radiometry.offsets import TIMED_MODES, capture_seconds

    if mode not in TIMED_MODES or not all(proj.data.thermal.captured_at for _, proj in views):
        return None
    return capture_seconds([proj.data.thermal.captured_at for _, proj in views])


def check_projector_images(views):
    """An InputError naming the projectors whose thermal image is gone (removed from the file) or
    blank (no pixel with data: a generated image whose pixels were lost, say by a .blend saved
    without packing it); a bake through them would finish and see nothing."""
    from ..base.errors import InputError

    bad = []
    for _, obj in views:
        image = obj.data.node_tree.nodes[IMAGE_NODE].image if obj.data.node_tree and IMAGE_NODE in \
            obj.data.node_tree.nodes else None
        if image is None:
            bad.append(f"{obj.name} (no image)")
            continue
        file = Path(os.path.normpath(bpy.path.abspath(image.filepath))) if image.source == "FILE" and \
            not image.packed_file else None  # (normpath: a path Save As remapped reads "elsewhere/../twin")
        if file is not None and not file.is_file():
            bad.append(f"{obj.name} ({image.name!r}: its file {file} is missing)")
            continue
        buf = image_pixels(image)
        if not buf.size or not (buf[2::4] > 0.5).any():  # B is 1 where the sensor has data (prepared_rgba)
            bad.append(f"{obj.name} ({image.name!r} is blank)")
    if bad:
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        raise InputError(f"{len(bad)} projector(s) have no thermal image to project: {', '.join(bad[:5])}{more}; "
                         "run Add Thermal Projectors again to reload them from the survey")


def projector_values(obj) -> np.ndarray:
    """The projector's thermal image as its view's values, (height, width) top-down as the file's
    rows, float64, NaN where the sensor has no data: A of the prepared image (prepared_rgba); an
    image made before A held the value gives R / G, which is NaN where the edge weight is 0."""
    image = obj.data.node_tree.nodes[IMAGE_NODE].image
    w, h = image.size
    rgba = image_pixels(image).reshape(h, w, 4)[::-1].astype(np.float64)
    valid = rgba[..., 2] > 0.5
    if image.get(VALUE_IN_ALPHA):
        return np.where(valid, rgba[..., 3], np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(valid & (rgba[..., 1] > 0), rgba[..., 0] / rgba[..., 1], np.nan)


def solo(scene, projector):
    """Only this projector renders (Solo in the panel); None turns them all on."""
    for obj in projectors(scene):
        obj.hide_render = projector is not None and obj != projector
