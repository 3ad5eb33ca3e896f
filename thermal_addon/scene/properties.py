"""PropertyGroups kept on cameras, lights and the scene."""

import json

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    IntVectorProperty,
    PointerProperty,
    StringProperty,
)

from ..bake.fusion import MODE_INFO as FUSION_MODE_INFO
from ..camera.models import MODELS
from ..inspection.components import TYPES as COMPONENT_TYPES
from ..io.colormaps import NAMES as COLORMAPS
from ..radiometry.offsets import HARMONISE_INFO
from ..radiometry.shading import SHADING_TERMS

MAX_PARAMS = 16  # RAD_TAN_THIN_PRISM_FISHEYE has the most parameters
MODEL_ITEMS = [(name, name, f"COLMAP {name}: {', '.join(spec.params_info)}") for name, spec in MODELS.items()]


def _finite(name: str, fallback: float, then=None):
    """An update callback that puts a non-finite value (NaN, inf: Blender's min/max bounds let them
    through) back to `fallback`, then calls `then`."""
    import math

    def update(self, context):
        if not math.isfinite(getattr(self, name)):
            print(f"Thermal Twin: {name} must be a finite number; set to {fallback}")  # callbacks cannot report
            self[name] = fallback  # an ID-property write: no second update
        if then is not None:
            then(self, context)

    return update


def schema_property(table: str, name: str, label: str, items=None, description: str | None = None, **extra):
    """The Blender property of a survey key, declared once in survey.schema.SCHEMA: its default,
    its choices (items: their labels and tooltips, in the key's order) and its bounds come from the
    key, so the panel offers exactly what the survey file takes (the bake's validated() refuses
    what the bounds cannot say, such as the exclusive 0 of max_incidence_deg)."""
    from ..survey.schema import SCHEMA

    key = SCHEMA[table][name]
    description = description or key.text
    if key.choices:
        items = items or [(c, str(c).title(), str(c)) for c in key.choices]
        assert [i[0] for i in items] == list(key.choices), f"{table}.{name}: the items are not the key's choices"
        return EnumProperty(name=label, items=items, default=key.default, description=description, **extra)
    bounds = {k: v for k, v in (("min", key.minimum), ("max", key.maximum)) if v is not None}
    if key.type is int or (isinstance(key.type, tuple) and int in key.type and float not in key.type):
        return IntProperty(name=label, default=key.default, description=description,
                           **{k: int(v) for k, v in bounds.items()}, **extra)
    return FloatProperty(name=label, default=float(key.default), description=description,
                         update=extra.pop("update", _finite(name, float(key.default))), **bounds, **extra)


def panel_bake_settings(settings):
    """The Bake panel's settings (the scene's ThermalSettings) as the survey's [bake], checked as the
    survey's are: every [bake] key the panel holds is taken, the rest keep their defaults."""
    from dataclasses import fields

    from ..survey.schema import BakeSettings

    given = {f.name: getattr(settings, f.name) for f in fields(BakeSettings) if hasattr(settings, f.name)}
    if given.get("engine") == "projection":  # the panel greys Device out: the projection engine runs on the CPU
        given["device"] = "CPU"
    return BakeSettings(**given).validated("Bake panel:")


def set_panel_bake_settings(settings, survey) -> None:
    """The survey's [bake] (and [thermal] harmonise) into the Bake panel: every key the panel holds."""
    from dataclasses import fields

    for f in fields(survey.bake):
        if hasattr(settings, f.name):
            setattr(settings, f.name, getattr(survey.bake, f.name))
    settings.harmonise = survey.harmonise


def _on_params_edited(self, context):
    """A slider edit makes the float32 vector the truth, when it is a camera (finite, positive focal
    length); one that is not is put back to the last camera that was, as a bound would clamp it."""
    from ..base.errors import InputError
    from ..camera.models import Camera

    if self.params_exact and _exact_matches_vector(self):
        return
    n = MODELS[self.model].num_params
    try:
        camera = Camera(self.model, self.width, self.height, tuple(self.params[:n]))
    except InputError as exc:
        print(f"Thermal Twin: {exc}; the parameters are put back")  # an update callback cannot report
        if self.params_exact:
            exact = json.loads(self.params_exact)
            self["params"] = list(exact) + [0.0] * (MAX_PARAMS - len(exact))
        return
    self["params_exact"] = json.dumps(list(camera.params))
    self["params_model"] = camera.model
    _push_to_projector(self)


def _push_to_projector(camera_model):
    """Live update: a projector's node inputs follow its camera model as it is edited."""
    owner = camera_model.id_data
    if isinstance(owner, bpy.types.Light) and owner.thermal.is_projector and owner.node_tree:
        from .projectors import update_projector

        update_projector(owner)


def _on_model_edited(self, context):
    """The parameters follow the model: focal length and principal point carried over, the new
    model's distortion terms at zero (no distortion), so switching models keeps a valid camera."""
    from ..base.errors import InputError
    from ..camera.models import Camera

    old = self.params_model if self.params_model in MODELS else self.model
    if old != self.model:
        try:
            self.set_camera(converted_camera(self._camera_of(old), self.model))
            return
        except InputError as exc:
            print(f"Thermal Twin: {exc}; the model is put back")
            self["model"] = list(MODELS).index(old)
            return
    try:
        Camera(self.model, self.width, self.height, tuple(self.params[:MODELS[self.model].num_params]))
    except InputError:
        return
    _push_to_projector(self)


def converted_camera(camera, model: str):
    """`camera` as a camera of another COLMAP model: the same focal lengths and principal point,
    no distortion (EUCM's beta 1 and the other terms 0 are the pinhole)."""
    from ..camera.models import Camera

    spec = MODELS[model]
    fx, fy = camera.focal if camera.spec.num_focal else (camera.width / 2, camera.height / 2)
    cx, cy = camera.principal_point
    if spec.num_focal == 0:
        return Camera(model, camera.width, camera.height, (float(camera.width), float(camera.height)))
    head = ((fx + fy) / 2, cx, cy) if spec.num_focal == 1 else (fx, fy, cx, cy)
    extra = [0.0] * (spec.num_params - len(head))
    if model == "EUCM":
        extra = [0.0, 1.0]
    return Camera(model, camera.width, camera.height, head + tuple(extra))


def _on_display_edited(self, context):
    from .projectors import projectors, set_display

    scene = self.id_data
    for obj in projectors(scene):
        set_display(obj.data, self.projector_review, self.display_min, self.display_max, obj.data.thermal.opacity)


def _exact_matches_vector(cam) -> bool:
    try:
        exact = json.loads(cam.params_exact)
    except ValueError:
        return False
    import numpy as np

    vec = np.array(cam.params[: len(exact)], dtype=np.float32)
    return bool(np.array_equal(vec, np.array(exact, dtype=np.float32)))


def _on_opacity_edited(self, context):
    from .projectors import set_display

    light = self.id_data
    if light.node_tree:
        set_display(light, context.scene.thermal.projector_review, opacity=self.opacity)


class ThermalCameraModel(bpy.types.PropertyGroup):
    """The full COLMAP camera model of a Blender camera or projector (Blender itself keeps only a pinhole)."""

    model: EnumProperty(name="Model", items=MODEL_ITEMS, default="PINHOLE", description="COLMAP camera model",
                        update=_on_model_edited)
    width: IntProperty(name="Width", min=1, default=640, description="Image width in pixels",
                       update=_on_model_edited)
    height: IntProperty(name="Height", min=1, default=512, description="Image height in pixels",
                        update=_on_model_edited)
    params: FloatVectorProperty(
        name="Parameters",
        size=MAX_PARAMS,
        precision=6,
        description="Camera parameters in COLMAP's order for this model",
        update=_on_params_edited,
    )
    params_exact: StringProperty(
        name="Exact parameters", description="The parameters in float64 (JSON), kept for exact reprojection"
    )
    params_model: StringProperty(name="Parameters' model", description="The model the parameters were set for "
                                 "(switching Model converts them from it)")
    image_name: StringProperty(name="Image", description="Image this camera took (COLMAP image name)")
    image_id: IntProperty(name="COLMAP image id", default=-1)
    camera_id: IntProperty(name="COLMAP camera id", default=-1)

    def set_camera(self, camera):
        # ID-property writes skip the update callbacks, which would push a half-set model to the
        # projector nodes; one push follows once everything is set.
        self["model"] = list(MODELS).index(camera.model)
        self["width"] = camera.width
        self["height"] = camera.height
        self["params"] = list(camera.params) + [0.0] * (MAX_PARAMS - len(camera.params))
        self["params_exact"] = json.dumps(list(camera.params))
        self["params_model"] = camera.model
        _push_to_projector(self)

    def _camera_of(self, model):
        """The camera the parameters describe when read in `model`'s layout."""
        from ..camera.models import Camera

        n = MODELS[model].num_params
        exact = json.loads(self.params_exact) if self.params_exact else []
        params = exact if len(exact) == n else list(self.params[:n])
        return Camera(model, self.width, self.height, tuple(params))

    def to_camera(self):
        from ..camera.models import Camera

        n = MODELS[self.model].num_params
        if self.params_exact and _exact_matches_vector(self):
            params = json.loads(self.params_exact)
        else:
            params = list(self.params[:n])
        return Camera(self.model, self.width, self.height, tuple(params))


class ThermalProbe(bpy.types.PropertyGroup):
    """A contact probe: where it touched the surface, what it read, and what the survey saw there."""

    location: FloatVectorProperty(name="Location", size=3, subtype="TRANSLATION")
    temperature_c: FloatProperty(name="Temperature", description="Probe reading in degrees C")
    raw: FloatProperty(name="Raw", default=float("nan"), description="Fused raw value around the probe")
    texels: IntProperty(name="Texels", description="Seen texels averaged around the probe")
    residual_c: FloatProperty(name="Residual", default=float("nan"), description="Probe minus fitted line")
    outlier: BoolProperty(name="Outlier", description="|residual| above 3 RMSE")


def _on_anomaly_picked(self, context):
    from .anomaly_markers import frame_anomaly

    settings = self
    if 0 <= settings.active_anomaly_index < len(settings.anomalies):
        frame_anomaly(context, settings.anomalies[settings.active_anomaly_index])


class ThermalCorrespondence(bpy.types.PropertyGroup):
    """A 2D-3D pair for the thermal pose: a pixel clicked in a thermal image and the surface point it shows."""

    image: StringProperty(name="Image", description="Thermal image (COLMAP image name) the pixel is in")
    pixel: FloatVectorProperty(name="Pixel", size=2, description="COLMAP pixel coordinates (pixel centre at +0.5)")
    has_pixel: BoolProperty(name="Has Pixel", default=False)
    point: FloatVectorProperty(name="Point", size=3, subtype="TRANSLATION", description="World point on the mesh")
    has_point: BoolProperty(name="Has Point", default=False)


class ThermalComponent(bpy.types.PropertyGroup):
    """A building component: faces whose `thermal_component` attribute holds this id."""

    id: IntProperty(name="Id", min=1, description="Value of the thermal_component face attribute")
    type: EnumProperty(name="Type", items=[(t, t.title(), f"Component of type {t}") for t in COMPONENT_TYPES],
                       default="other", description="What kind of building part this is")
    emissivity: FloatProperty(name="Emissivity", default=0.95, min=0.01, max=1.0, precision=3,
                              update=_finite("emissivity", 0.95),
                              description="Broadband emissivity used to turn apparent into object temperature")
    use_reflected: BoolProperty(name="Own Reflected Temperature", default=False,
                                description="Use this component's reflected temperature instead of the air "
                                            "temperature")
    reflected_c: FloatProperty(name="Reflected", default=0.0, update=_finite("reflected_c", 0.0),
                              description="Reflected apparent temperature (C)")
    anomaly_mode: EnumProperty(
        name="Anomalies", default="RELATIVE", description="How anomalous regions of this component are found",
        items=[("RELATIVE", "Relative", "Warmer or colder than the component median by the given deltas"),
               ("ABSOLUTE", "Absolute", "Above or below the given temperatures"),
               ("OFF", "Off", "Do not look for anomalies on this component")])
    warm_c: FloatProperty(name="Warm", default=3.0, update=_finite("warm_c", 3.0),
                          description="Warm limit: delta above the median, or an absolute temperature (C)")
    cold_c: FloatProperty(name="Cold", default=3.0, update=_finite("cold_c", 3.0),
                          description="Cold limit: delta below the median, or an absolute temperature (C)")
    colour: FloatVectorProperty(name="Colour", subtype="COLOR", size=3, min=0.0, max=1.0, default=(0.5, 0.5, 0.5),
                                description="Colour of the component in the report and its markers")
    ifc_guid: StringProperty(name="IFC GlobalId", description="GlobalId of the IFC element this component is")
    ifc_class: StringProperty(name="IFC Class", description="IFC class of the element (IfcWall, IfcWindow, ...)")


class ThermalAnomaly(bpy.types.PropertyGroup):
    """A found anomaly (the region itself is in the last statistics; this is what the list shows)."""

    component: StringProperty(name="Component")
    kind: StringProperty(name="Kind", description="warm or cold")
    area_m2: FloatProperty(name="Area", precision=3, description="Surface area of the region (m^2)")
    peak_c: FloatProperty(name="Peak", precision=2, description="Most extreme temperature in the region")
    peak_delta_c: FloatProperty(name="Peak Delta", precision=2, description="Peak minus the component median")
    centroid: FloatVectorProperty(name="Centroid", size=3, subtype="TRANSLATION")
    marker: PointerProperty(type=bpy.types.Object, name="Marker")


def _colormap_changed(self, context):
    from .false_colour import set_colormap

    set_colormap(context.scene)


class ThermalSequencePosition(bpy.types.PropertyGroup):
    """One camera position of a sequence twin (thermal sequence's <position>.h5)."""

    frames: IntProperty(name="Frames", min=0)
    rate_hz: FloatProperty(name="Rate", description="Frames per second of the record")
    display_min: FloatProperty(name="Min", description="Coldest colour of this position's frames")
    display_max: FloatProperty(name="Max", description="Hottest colour of this position's frames")


def _sequence_display_changed(self, context):
    from .sequence_view import show_sequence

    show_sequence(context.scene)


def _sequence_maps(self, context):
    import json as _json

    items = [(m, m, f"The fused {m} map") for m in _json.loads(self.sequence_maps_json or "[]")]
    return items or [("NONE", "None", "No processed map")]


class ThermalSceneSettings(bpy.types.PropertyGroup):
    colormap: EnumProperty(
        name="Colour Map",
        items=[(name, name.title(), f"{name.title()}: perceptually uniform, as in matplotlib") for name in COLORMAPS],
        default="inferno",
        update=_colormap_changed,
        description="False colour of the review, the legend, preview.png and the GLB",
    )
    survey_path: StringProperty(name="Survey", subtype="FILE_PATH", description="survey.toml of this scene")
    # the bake settings: each a survey key (schema_property), set from the survey's [bake] by the first
    # Add Thermal Projectors; the Bake panel shows them and the bake takes all of them
    resolution: schema_property("bake", "resolution", "Resolution", description="Texture size in texels")
    fusion: schema_property("bake", "fusion", "Fusion", items=[(mode, label, text) for mode, (label, text)
                                                               in FUSION_MODE_INFO.items()],
                            description="How values from many views are fused per texel")
    max_incidence_deg: schema_property("bake", "max_incidence_deg", "Max Incidence",
                                       description="Reject views that see a surface more obliquely than this angle")
    min_views: schema_property("bake", "min_views", "Min Views", description="Texels seen by fewer views are no data")
    harmonise: schema_property(
        "thermal", "harmonise", "Harmonise",
        items=[(mode, label, text) for mode, (label, text) in HARMONISE_INFO.items()],
        description="Per-view radiometric offsets of uncooled cameras, estimated from the views themselves "
                    "([thermal] harmonise)")
    engine: schema_property(
        "bake", "engine", "Engine",
        items=[("cameralight", "CameraLight (Cycles)", "Each view baked by Cycles through its CameraLight (the "
                "reference)"),
               ("projection", "Projection (CPU)", "The same samples computed on the CPU: several times faster on "
                "large textures")],
        description="How each view's samples are made")
    device: schema_property("bake", "device", "Device", items=[("CPU", "CPU", "Bake on the CPU"),
                                                               ("GPU", "GPU", "Bake on the GPU Cycles finds")])
    lookup: schema_property("bake", "lookup", "Lookup", items=[
        ("linear", "Linear", "Bilinear interpolation of the thermal pixels"),
        ("nearest", "Nearest", "The nearest thermal pixel (pixel-ID tests)")])
    edge_margin_px: schema_property("bake", "edge_margin_px", "Edge Margin")
    component_edge_px: schema_property("bake", "component_edge_px", "Component Edge")
    chunks: schema_property("bake", "chunks", "Chunks")
    last_result: StringProperty(name="Last Result", description="Summary of the last job")
    values_unit: EnumProperty(
        name="Values", default="raw",
        items=[("raw", "Raw", "The thermal images hold raw sensor values: calibrate them against probes"),
               ("C", "Degrees C", "The thermal images hold temperatures ([thermal] values = celsius or kelvin)")],
        description="What the projectors' values are (set from the survey by Add Thermal Projectors); a bake's "
                    "texture is labelled with it")
    projector_review: BoolProperty(
        name="False Colour", default=True, update=_on_display_edited,
        description="Show projected values in false colour in the rendered viewport (bakes always use exact values)",
    )
    display_min: FloatProperty(name="Min", default=0.0, update=_finite("display_min", 0.0, _on_display_edited),
                               description="Value shown as the coldest colour")
    display_max: FloatProperty(name="Max", default=40.0, update=_finite("display_max", 40.0, _on_display_edited),
                               description="Value shown as the hottest colour")
    progress: FloatProperty(name="Progress", default=0.0, min=0.0, max=1.0, subtype="FACTOR")
    probes: CollectionProperty(type=ThermalProbe)
    probe_radius: FloatProperty(name="Probe Radius", default=0.03, min=0.001, subtype="DISTANCE",
                                update=_finite("probe_radius", 0.03),
                                description="Raw values are averaged over a surface disk of this radius")
    has_fit: BoolProperty(name="Fitted", default=False)
    slope: FloatProperty(name="Slope", precision=6, description="temperature_c = slope * raw + intercept")
    intercept: FloatProperty(name="Intercept", precision=4)
    fit_r2: FloatProperty(name="R2", precision=4)
    fit_rmse_c: FloatProperty(name="RMSE", precision=3)
    fit_loo_rmse_c: FloatProperty(name="Leave-one-out RMSE", precision=3)
    running: BoolProperty(name="Running", default=False)
    review_after_bake: BoolProperty(
        name="Make Review Ready", default=True,
        description="After a bake, frame the twin with the scene camera, add the legend and set Cycles with the "
                    "Standard view transform (as thermal_twin.blend opens), so F12 renders the review")
    correspondences: CollectionProperty(type=ThermalCorrespondence)
    components: CollectionProperty(type=ThermalComponent)
    active_component_index: IntProperty(name="Active Component", default=0)
    anomalies: CollectionProperty(type=ThermalAnomaly)
    active_anomaly_index: IntProperty(name="Active Anomaly", default=-1, update=_on_anomaly_picked)
    min_anomaly_area: FloatProperty(name="Min Anomaly Area", default=0.01, min=0.0, precision=3,
                                    update=_finite("min_anomaly_area", 0.01),
                                    description="Smaller regions are not reported (m^2)")
    boundary_margin: FloatProperty(name="Boundary Margin", default=0.0, min=0.0, subtype="DISTANCE",
                                   update=_finite("boundary_margin", 0.0),
                                   description="Min/max leave out texels this close to another component "
                                               "(0: half a texel)")
    extremes_min_views: IntProperty(name="Extremes Min Views", default=3, min=1,
                                    description="Min/max come from texels fused from at least this many views")
    air_temperature_c: FloatProperty(name="Air Temperature", default=float("nan"),
                                     description="Reflected apparent temperature for components without their "
                                                 "own (NaN: no emissivity correction)")
    statistics_json: StringProperty(name="Statistics", description="Last per-component statistics (JSON)")
    statistics_units: StringProperty(name="Statistics Units", default="C",
                                     description="Units of the last statistics and anomalies: C, or raw before "
                                                 "calibration")
    georeference_json: StringProperty(
        name="Georeference",
        description="The fit into a projected CRS (thermal georeference), float64, JSON: CRS, matrix, local offset")
    georeference_crs: StringProperty(name="CRS", description="Projected CRS the scene is placed in")
    georeference_offset: IntVectorProperty(
        name="Local Offset", size=3,
        description="Whole metres subtracted from the CRS coordinates so that Blender's float32 keeps millimetres: "
                    "a point's CRS coordinates are its Blender location plus this")
    sequence_folder: StringProperty(name="Sequence", subtype="DIR_PATH",
                                    description="Folder thermal sequence wrote (its report.json, stacks and maps)")
    sequence_positions: CollectionProperty(type=ThermalSequencePosition)
    sequence_position: IntProperty(name="Position", default=0, min=0, update=_sequence_display_changed,
                                   description="The camera position whose frames are shown")
    sequence_display: EnumProperty(
        name="Show",
        items=[("FRAME", "Frame", "The position's temperature at the timeline's frame"),
               ("RISE", "Rise", "The frame less the cold image (the heating's response)"),
               ("MAP", "Map", "A processed map, fused over the positions")],
        default="RISE", update=_sequence_display_changed,
        description="What the twin shows: the frame under the timeline cursor, its rise, or a processed map")
    sequence_maps_json: StringProperty(name="Maps", description="The processed maps of the sequence (JSON list)")
    sequence_processing: StringProperty(name="Processing", description="What thermal sequence computed, and how")
    sequence_map: EnumProperty(name="Map", items=_sequence_maps, update=_sequence_display_changed,
                               description="The processed map shown (TSR, PPT, contrast)")
    ortho_gsd_auto: BoolProperty(name="GSD from the Views", default=True,
                                 description="The orthomosaic's ground sample distance is the views' own (the median "
                                             "pixel footprint on the twin), as thermal ortho without --gsd")
    ortho_gsd: FloatProperty(name="GSD", default=0.25, min=0.001, subtype="DISTANCE", update=_finite("ortho_gsd", 0.25),
                             description="Ground sample distance of the orthomosaic (CRS units), when not the "
                                         "views' own")
    ifc_path: StringProperty(name="IFC", subtype="FILE_PATH",
                             description="IFC file the components were tagged from (reports write a copy of it "
                                         "with Pset_ThermalInspection)")


class ThermalProjectorSettings(bpy.types.PropertyGroup):
    is_projector: BoolProperty(name="Thermal Projector", default=False)
    camera: PointerProperty(type=ThermalCameraModel)
    image: PointerProperty(type=bpy.types.Image, name="Thermal Image")
    captured_at: StringProperty(name="Captured", description="Capture time of the thermal image (EXIF "
                                "DateTimeOriginal), for harmonising in capture time; empty when the file has none")
    offset: FloatProperty(name="Harmonisation Offset", default=0.0, precision=3,
                          description="Offset estimated against the other views and removed from this view's "
                                      "values before fusion (survey units; [thermal] harmonise)")
    shading: FloatVectorProperty(
        name="Harmonisation Shading", size=len(SHADING_TERMS), default=(0.0,) * len(SHADING_TERMS),
        description="The shading across the frame removed from this view's values before fusion ([thermal] "
                    "harmonise = \"shading\": the coefficients of " + ", ".join(SHADING_TERMS) + "); zero otherwise")
    flat_field: FloatVectorProperty(
        name="Flat Field", size=2, default=(0.0, 0.0),
        description="The lens flat field of this view's camera removed from its values before fusion (a, b of "
                    "a r^2 + b r^4, r from the image centre over the half-diagonal), where the survey's views "
                    "showed one; zero otherwise")
    opacity: FloatProperty(name="Opacity", default=1.0, min=0.0, max=1.0,
                           update=_finite("opacity", 1.0, _on_opacity_edited),
                           description="Strength of this projector in the rendered viewport")


classes = (ThermalCameraModel, ThermalProbe, ThermalCorrespondence, ThermalComponent, ThermalAnomaly,
           ThermalSequencePosition, ThermalSceneSettings, ThermalProjectorSettings)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Camera.thermal = PointerProperty(type=ThermalCameraModel)
    bpy.types.Scene.thermal = PointerProperty(type=ThermalSceneSettings)
    bpy.types.Light.thermal = PointerProperty(type=ThermalProjectorSettings)


def unregister():
    del bpy.types.Light.thermal
    del bpy.types.Scene.thermal
    del bpy.types.Camera.thermal
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
