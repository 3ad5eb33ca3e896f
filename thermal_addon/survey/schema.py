"""survey.toml: one file names every input and setting of a survey (DESIGN.md, "Survey file").

Paths are relative to the survey file. Unknown keys are errors that name the key and its line,
so a typo never silently falls back to a default.
"""

from __future__ import annotations

import datetime
import math
import re
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from ..bake.fusion import MODES as FUSION_MODES
from ..base.conventions import Rigid3
from ..base.errors import InputError
from ..camera.models import Camera
from ..inspection.components import SETTING_KEYS as COMPONENT_KEYS
from ..inspection.components import TYPES as COMPONENT_TYPES
from ..radiometry.offsets import HARMONISE_MODES

FORMATS = ("auto", "tiff", "png", "exr", "npy", "dji_rjpeg", "flir_rjpeg")
VALUES = ("raw", "celsius", "kelvin")
DEVICES = ("CPU", "GPU")
LOOKUPS = ("linear", "nearest")
COMPONENT_SOURCES = ("materials", "objects", "face_attribute", "ifc", "classification", "boxes")
MISSING_IMAGES = ("warn", "error")
ENGINES = ("cameralight", "projection")
TARGETS = ("auto", "mesh", "points")
MAX_MARGIN_PX = 1000.0  # an edge margin wider than any thermal sensor removes every sample

NUMBER = (int, float)
ARRAY_TABLES = ("sequence",)  # top-level keys that are arrays of tables ([[sequence]])


@dataclass(frozen=True)
class Key:
    """One key of the survey file: its TOML type(s), default, allowed values and what it means.
    The parser checks keys and types against these, and docs/survey.md and the JSON Schema are
    generated from them (tools/survey_docs.py; a test keeps the committed files in step)."""

    type: object  # a Python type or tuple of types; None: a sub-table
    text: str
    default: object = None
    choices: tuple = ()
    required: bool = False
    unit: str = ""
    minimum: float | None = None  # a number's bounds (the Blender properties and the CLI take them too)
    maximum: float | None = None
    exclusive_minimum: bool = False
    words: tuple = ()  # words a number's key also takes ("auto")

    def range_text(self) -> str:
        """The bounds in words: "in (0, 90]", "16..16384", ">= 1"."""
        if self.minimum is not None and self.maximum is not None:
            if self.exclusive_minimum:
                return f"in ({self.minimum:g}, {self.maximum:g}]"
            return f"{self.minimum:g}..{self.maximum:g}"
        if self.minimum is not None:
            return f"{'>' if self.exclusive_minimum else '>='} {self.minimum:g}"
        return f"<= {self.maximum:g}" if self.maximum is not None else ""

    def check(self, name: str, value, where: str) -> None:
        """An InputError naming `where` and the key when value is not one of the choices, or is
        outside the bounds (NaN is outside any bounds)."""
        if isinstance(value, str) and value in self.words:
            return
        if self.choices:
            if value not in self.choices:
                raise InputError(f"{where} {name} must be one of {', '.join(map(str, self.choices))}, got {value!r}")
            return
        if self.minimum is None and self.maximum is None:
            return
        words = "".join(f" or {w!r}" for w in self.words)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{where} {name} must be a number ({self.range_text()}){words}, got {value!r}")
        low = self.minimum is None or (value > self.minimum if self.exclusive_minimum else value >= self.minimum)
        if not (low and (self.maximum is None or value <= self.maximum)):  # NaN fails both
            raise InputError(f"{where} {name} must be {self.range_text()}{words}, got {value}")


_COMPONENT_SETTINGS = {
    "type": Key(str, "What the component is (statistics and the IFC class follow it)", "guessed from the name",
                COMPONENT_TYPES),
    "emissivity": Key(NUMBER, "Emissivity for the apparent -> object temperature correction (0 < e <= 1)", 0.95),
    "reflected_c": Key(NUMBER, "Reflected apparent temperature; with an emissivity it turns on the correction",
                       "[radiometry] air_temperature_c", unit="C"),
    "warm_delta_c": Key(NUMBER, "Anomaly: warmer than the component's median by this much", 3.0, unit="C"),
    "cold_delta_c": Key(NUMBER, "Anomaly: colder than the component's median by this much", 3.0, unit="C"),
    "warm_above_c": Key(NUMBER, "Anomaly: warmer than this absolute temperature (instead of warm_delta_c)", unit="C"),
    "cold_below_c": Key(NUMBER, "Anomaly: colder than this absolute temperature (instead of cold_delta_c)", unit="C"),
}
assert set(_COMPONENT_SETTINGS) == set(COMPONENT_KEYS)  # the keys components.py applies

SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "name": Key(str, "Name of the survey (reports, the Blender scene)", "the survey folder's name"),
        "date": Key((str, datetime.date), "Survey date, YYYY-MM-DD (report, IFC property sets)"),
        "reconstruction": Key(None, "Geometry: the COLMAP model and the mesh"),
        "thermal": Key(None, "The thermal images, their camera and rig"),
        "radiometry": Key(None, "From sensor values to degrees C"),
        "bake": Key(None, "How the views are baked and fused"),
        "components": Key(None, "Building components: tagging, corrections, anomaly limits"),
        "georeference": Key(None, "From the reconstruction's frame to a projected CRS (thermal georeference)"),
        "sequence": Key(list, "[[sequence]]: one camera position of active thermography and its frames (thermal "
                        "sequence); one [[sequence]] table per position"),
        "thermography": Key(None, "How sequences are processed (thermal sequence)"),
    },
    "reconstruction": {
        "colmap": Key(str, "Folder of a COLMAP sparse model (binary or text, COLMAP 3 or 4 layout); a survey whose "
                      "[[sequence]] positions all have an explicit pose needs none", required=True),
        "mesh": Key(str, "The mesh to bake onto (PLY, OBJ, GLB/GLTF, STL; its UVs are kept, else unwrapped)"),
        "points": Key(str, "A point cloud to bake onto (PLY, LAS, LAZ, E57): with no mesh, or with [bake] target = "
                      "'points'; without it, target = 'points' uses the COLMAP model's sparse points"),
        "rgb_images": Key(str, "Folder of the RGB images (review backgrounds in Blender)"),
    },
    "thermal": {
        "images": Key(str, "Folder of the thermal images (a survey of explicit [[sequence]] poses needs none)",
                      required=True),
        "pairing": Key(str, "How thermal images find their COLMAP image: 'stem' (same file stem), 'colmap' (the "
                       "thermal images are the COLMAP images) or a pairs .csv (colmap_image,thermal_image)",
                       "stem"),
        "stem_replace": Key(list, "With pairing = 'stem': [from, to] applied to COLMAP stems (DJI: ['_W', '_T'])"),
        "format": Key(str, "Thermal image format", "auto", FORMATS),
        "values": Key(str, "What the pixels hold", "raw", VALUES),
        "nodata": Key(NUMBER, "Pixel value that means no data (besides NaN)"),
        "harmonise": Key(str, "Per-view radiometric offsets: none, 'offset' (each view's own, from the texels it "
                         "shares), 'smooth' (the same, and the drift in capture time (EXIF, or capture_times), "
                         "linear between shots, for a view without one and for held-out views), 'shading' (as "
                         "smooth, with each view's offset varying across its frame as a quadratic in image "
                         "position); every mode but none also fits a lens flat field common to each camera's views "
                         "(a r^2 + b r^4 in the image radius) and keeps it where the views show one", "none",
                         HARMONISE_MODES),
        "capture_times": Key(str, "A CSV of each thermal image's capture time (name, seconds) instead of its EXIF, "
                             "for harmonise = 'smooth' or 'shading' on frames without EXIF (TIFF, PNG, EXR, NPY): "
                             "without times a bake still estimates every view it holds, and only a view it does not "
                             "(thermal validate's held-out views) needs them"),
        "missing_images": Key(str, "A COLMAP image without its thermal image: 'warn' (named, left out) or 'error'",
                              "warn", MISSING_IMAGES),
        "camera": Key(None, "Intrinsics of the thermal camera (omit with pairing = 'colmap')"),
        "rig": Key(None, "thermal_from_rgb, in COLMAP camera axes (omit with pairing = 'colmap')"),
    },
    "thermal.camera": {
        "model": Key(str, "COLMAP camera model name (FULL_OPENCV, OPENCV_FISHEYE, ...)", required=True),
        "width": Key(int, "Image width", required=True, unit="px"),
        "height": Key(int, "Image height", required=True, unit="px"),
        "params": Key(list, "The model's parameters in COLMAP's order (FULL_OPENCV: fx, fy, cx, cy, k1, k2, p1, p2, "
                      "k3, k4, k5, k6), COLMAP pixel convention", required=True),
    },
    "thermal.rig": {
        "rotation_wxyz": Key(list, "Unit quaternion (w, x, y, z) of R_rel: X_thermal = R_rel X_rgb + t_rel",
                             [1.0, 0.0, 0.0, 0.0]),
        "translation": Key(list, "t_rel in reconstruction units (an IR centre at c in RGB coordinates: -c)",
                           [0.0, 0.0, 0.0]),
    },
    "radiometry": {
        "probes": Key(str, "CSV of contact probes: x,y,z,temperature_c in the reconstruction frame (a fitted line)"),
        "slope": Key(NUMBER, "Known line: temperature_c = slope * raw + intercept (with intercept)"),
        "intercept": Key(NUMBER, "Known line's intercept (with slope)", unit="C"),
        "air_temperature_c": Key(NUMBER, "Air temperature; the default reflected temperature", unit="C"),
    },
    "bake": {
        "resolution": Key((int, str), "Texture size, or 'auto': a texel about one image pixel on the "
                          "surface (the views' median pixel footprint on the mesh), capped by memory", 2048,
                          unit="texels", minimum=16, maximum=16384, words=("auto",)),
        "fusion": Key(str, "How the views are fused per texel", "mean", FUSION_MODES),
        "max_incidence_deg": Key(NUMBER, "Samples seen more obliquely than this are rejected", 60.0,
                                 unit="deg", minimum=0, maximum=90, exclusive_minimum=True),
        "min_views": Key(int, "A texel needs this many views, else it is no data", 1, minimum=1),
        "device": Key(str, "Cycles device (GPU: whatever backend Cycles finds)", "CPU", DEVICES),
        "lookup": Key(str, "Thermal pixel lookup: bilinear, or nearest (pixel-ID tests)", "linear", LOOKUPS),
        "edge_margin_px": Key(NUMBER, "Samples this close to a depth edge or the image border get weight 0, rising "
                              "to 1 at twice the distance", 2.0, unit="px", minimum=0, maximum=MAX_MARGIN_PX),
        "component_edge_px": Key(NUMBER, "Pixels on a change of component get weight 0 (0: off)", 0.5, unit="px",
                                 minimum=0, maximum=MAX_MARGIN_PX),
        "chunks": Key(int, "Spatial chunks of the mesh per view (0: automatic, 1: none)", 0, minimum=0),
        "target": Key(str, "What the views are baked onto: 'auto' (the mesh, else [reconstruction] points), "
                      "'mesh', or 'points' (a point twin: a value per point, no texture)", "auto", TARGETS),
        "engine": Key(str, "cameralight: each view baked by Cycles through a CameraLight (the reference); "
                      "projection: the same samples computed on the CPU (camera model, embree visibility rays)",
                      "cameralight", ENGINES),
    },
    "components": {
        "source": Key(str, "Where the components come from (point twins: classification, boxes, or the nearest "
                      "material of [reconstruction] mesh or element of the IFC)", "materials", COMPONENT_SOURCES),
        "ifc": Key(str, "IFC file (source = 'ifc': each face takes the nearest IfcElement)"),
        "boxes": Key(str, "Point twins, source = 'boxes': CSV of name,xmin,ymin,zmin,xmax,ymax,zmax (the first box "
                     "holding a point names its component)"),
        "min_anomaly_area_m2": Key(NUMBER, "Smaller anomalies are not reported", 0.01, unit="m^2"),
        "boundary_margin_m": Key(NUMBER, "Statistics skip texels this close to another component (0: half a texel)",
                                 0.0, unit="m"),
        "extremes_min_views": Key(int, "min/max come from texels fused from at least this many views", 3),
        **_COMPONENT_SETTINGS,
        "*": Key(None, "[components.NAME]: the settings below for one component, by name"),
    },
    "georeference": {
        "crs": Key(str, "The projected CRS: 'EPSG:32633', a WKT, or 'auto-utm' (the UTM zone of the images' GPS)",
                   required=True),
        "gcps": Key(str, "CSV of ground control points: name,easting,northing,height and x,y,z (reconstruction "
                    "frame) or image,px,py (one row per image the marker is clicked in: a COLMAP image or a thermal "
                    "image, by file name; pixels in COLMAP's convention, (0, 0) the top-left corner of the top-left "
                    "pixel, (0.5, 0.5) its centre); optional role = control | check. Comma, semicolon (with decimal "
                    "commas) or tab separated, any header case, UTF-8 with or without a BOM. Example: "
                    "docs/gcps_example.csv"),
        "gps": Key(str, "'exif': the cameras' GPS positions join the fit (each image's EXIF/XMP)", "none",
                   ("none", "exif")),
        "gps_along_track": Key(str, "'estimate': with gps = 'exif', also fit one offset of the GPS along the flight "
                               "direction (trigger latency at a steady speed, or the antenna's lever arm); 'none': "
                               "take the positions as they are", "estimate", ("estimate", "none")),
        "transform": Key(list, "A fixed 4x4 similarity (rows) from the reconstruction frame to the CRS, instead of "
                         "a fit"),
    },
    "sequence": {
        "name": Key(str, "Name of the position (outputs, Blender)", required=True),
        "image": Key(str, "The COLMAP image whose pose (and, with pairing = 'colmap', camera) the position has"),
        "pose": Key(list, "Or an explicit pose: cam_from_world as qw, qx, qy, qz, tx, ty, tz (COLMAP's "
                    "convention), with [thermal.camera]"),
        "frames": Key(str, "The frames: a folder of images (name order), a multi-page TIFF or an NPY stack "
                      "(frames x height x width)", required=True),
        "frame_rate_hz": Key(NUMBER, "Frames per second (frame k at k / rate)", unit="Hz"),
        "timestamps": Key(str, "Or a CSV of one time per frame, seconds (increasing)"),
        "flash_time_s": Key(NUMBER, "When the flash fired (or the heating began), on the frames' clock", 0.0,
                            unit="s"),
        "cold_frame": Key(str, "An image of the part before heating, subtracted from every frame; without it, the "
                          "mean of the frames before flash_time_s"),
        "modulation_frequency_hz": Key(NUMBER, "Lock-in thermography: the heating's modulation frequency "
                                       "(flash_time_s is when the modulated heating starts; process 'lockin')",
                                       unit="Hz"),
    },
    "thermography": {
        "process": Key(list, "What thermal sequence computes: 'tsr', 'ppt', 'contrast', 'lockin' (the default "
                       "when every [[sequence]] has modulation_frequency_hz)", ["tsr", "ppt", "contrast"]),
        "tsr_order": Key(int, "Order of the TSR polynomial in log t", 5),
        "ppt_frequencies_hz": Key(list, "PPT: the frequencies whose phase and amplitude are mapped (nearest FFT bins)",
                                  "the first three bins above zero", unit="Hz"),
        "defect_z": Key(NUMBER, "A defect: texels beyond this many robust sigmas of a map's median", 6.0),
        "min_defect_area_m2": Key(NUMBER, "Smaller defect regions are not reported", 0.0005, unit="m^2"),
        "sound_area": Key((list, str), "The sound reference: a component's name, or a box xmin, ymin, zmin, xmax, "
                          "ymax, zmax (the twin's frame), whose texels give the contrast's reference curve and each "
                          "map's median and sigma for the defect threshold", "every texel a position sees",
                          unit="m"),
        "resolution": Key(int, "The sequence's texture size (else [bake] resolution when given, else a texel about "
                          "a pixel of the finest position)", "from the frames' footprint", unit="texels"),
    },
    "components.*": {**_COMPONENT_SETTINGS,
                     "class": Key(int, "Point twins, source = 'classification': the class code of this component "
                                  "(default names: the ASPRS LAS classes, e.g. 6 = building)")},
}


@dataclass(frozen=True)
class BakeSettings:
    resolution: int | str = 2048  # "auto": sized by the app from the views' pixel footprint (texel_size.py)
    fusion: str = "mean"
    max_incidence_deg: float = 60.0
    min_views: int = 1
    device: str = "CPU"
    lookup: str = "linear"  # thermal pixel lookup: bilinear, or nearest (for pixel-ID tests)
    edge_margin_px: float = 2.0  # samples this close to a depth edge or the border get weight 0
    component_edge_px: float = 0.5  # pixels on a change of component get weight 0 (0: off)
    chunks: int = 0  # spatial chunks per target (0: automatic)
    engine: str = "cameralight"  # cameralight: Cycles CameraLights | projection: projection.py on the CPU
    target: str = "auto"  # auto: the mesh, else the points | mesh | points (point_twin.py)

    def validated(self, where: str = "[bake]") -> BakeSettings:
        """Each setting checked against its key in SCHEMA["bake"] (choices and bounds are declared
        there once; the Blender properties and the CLI flags are made from the same keys)."""
        for f in fields(self):
            SCHEMA["bake"][f.name].check(f.name, getattr(self, f.name), where)
        return self


@dataclass(frozen=True)
class Survey:
    path: Path
    name: str
    colmap: Path
    mesh: Path | None
    rgb_images: Path | None
    thermal_images: Path
    pairing: str
    stem_replace: tuple[str, str] | None
    format: str
    values: str
    nodata: float | None
    thermal_camera: Camera | None
    thermal_from_rgb: Rigid3
    probes: Path | None
    slope: float | None
    intercept: float | None
    air_temperature_c: float | None
    bake: BakeSettings = field(default_factory=BakeSettings)
    harmonise: str = "none"  # none | offset | smooth | shading: per-view offsets (own; and their drift in time)
    capture_times: Path | None = None  # [thermal] capture_times: CSV of name, seconds (instead of EXIF)
    component_source: str = "materials"
    ifc: Path | None = None
    component_defaults: dict = field(default_factory=dict)  # [components] settings for every component
    component_settings: dict = field(default_factory=dict)  # [components.NAME] tables by name
    min_anomaly_area_m2: float = 0.01
    date: str | None = None  # survey date (YYYY-MM-DD) for the report and the IFC property sets
    boundary_margin_m: float = 0.0  # 0: half a texel spacing
    extremes_min_views: int = 3  # min/max from texels fused from at least this many views

    missing_images: str = "warn"  # a COLMAP image without its thermal image: warn (named) or error
    points: Path | None = None  # [reconstruction] points: a point cloud (PLY, LAS, LAZ)
    component_boxes: Path | None = None  # [components] boxes: CSV of named boxes (point twins)
    georeference: dict | None = None  # [georeference]: crs, gcps (a resolved Path), gps, transform
    sequences: list = field(default_factory=list)  # [[sequence]]: sequences.SequenceSpec per position
    thermography: dict = field(default_factory=dict)  # [thermography] settings, defaults filled in

    @property
    def bakes_points(self) -> bool:
        """A point twin: target = 'points', or 'auto' with a point cloud and no mesh."""
        return self.bake.target == "points" or (self.bake.target == "auto" and self.mesh is None
                                                 and self.points is not None)

    @property
    def root(self) -> Path:
        return self.path.parent

    def with_bake(self, **overrides) -> Survey:
        bake = replace(self.bake, **{k: v for k, v in overrides.items() if v is not None}).validated("override")
        return replace(self, bake=bake)


def load_survey(path) -> Survey:
    path = resolve_path(Path(path), "survey file")
    if not path.is_file():
        raise InputError("survey file not found" if not path.exists() else "survey file is not a file", path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start} is 0x{exc.object[exc.start]:02X}); save the survey as "
                         "UTF-8", path) from None
    except OSError as exc:
        raise InputError(f"cannot be read: {exc.strerror or exc}", path) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", path) from None
    _check_keys(data, "", text, path)
    try:
        return _build(data, path, text)
    except InputError as exc:
        if exc.path is None:  # value checks deep inside know the key, not the file
            raise InputError(str(exc), path) from None
        raise


def resolve_path(path: Path, label: str) -> Path:
    """path made absolute with its links followed; a link loop is an InputError naming the label."""
    try:
        return path.resolve()
    except (RuntimeError, OSError) as exc:  # Python raises RuntimeError on a symbolic link loop
        raise InputError(f"{label} cannot be resolved ({exc}; a symbolic link loop?)", path) from None


def _check_keys(table: dict, name: str, text: str, path: Path, schema_name: str | None = None,
                occurrence: int | None = None):
    """occurrence: the table is the occurrence-th (from 1) of an array of tables [[name]]."""
    schema = SCHEMA[name if schema_name is None else schema_name]
    for key, value in table.items():
        full = f"{name}.{key}" if name else key
        numbers = value if isinstance(value, list) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in numbers):
            line = _line_of(text, name, key, occurrence)
            raise InputError(f"line {line}: {full!r} must be a finite number, got {value}", path)
        wildcard = key not in schema and "*" in schema and isinstance(value, dict)
        if key not in schema and not wildcard:
            line = _line_of(text, name, key, occurrence)
            allowed = ", ".join(k if k != "*" else "[NAME] tables" for k in schema)
            raise InputError(f"line {line}: unknown key {full!r} (allowed here: {allowed})", path)
        expected = schema["*" if wildcard else key].type
        if key in ARRAY_TABLES and not name:  # [[sequence]]: a list of tables, each checked where it is read
            if not isinstance(value, list):
                line = _line_of(text, name, key, occurrence)
                raise InputError(f"line {line}: {full!r} must be [[{key}]] tables", path)
            continue
        if expected is None:
            if not isinstance(value, dict):
                raise InputError(f"line {_line_of(text, name, key, occurrence)}: {full!r} must be a table", path)
            _check_keys(value, full, text, path, f"{name}.*" if wildcard else None)
        elif not isinstance(value, expected) or isinstance(value, bool):
            line = _line_of(text, name, key, occurrence)
            raise InputError(f"line {line}: {full!r} has the wrong type ({type(value).__name__})", path)


def _line_of(text: str, table: str, key: str, occurrence: int | None = None) -> int | str:
    """Line number of `key` inside `[table]`, or inside the occurrence-th `[[table]]` (tomllib keeps
    no positions, so we look it up)."""
    current, seen = "", 0
    header = re.compile(r"^\s*\[(\[?)\s*([^\]]+?)\s*\]")
    assign = re.compile(r"^\s*" + re.escape(key) + r"\s*=")
    for number, line in enumerate(text.splitlines(), start=1):
        m = header.match(line)
        if m:
            current = m.group(2)
            if m.group(1) and current == table:
                seen += 1
            if current == (f"{table}.{key}" if table else key):
                return number
            continue
        if current == table and assign.match(line) and (occurrence is None or seen == occurrence):
            return number
    return "?"


def _path(root: Path, value: str | None, label: str = "path") -> Path | None:
    return None if value is None else resolve_path(root / value, label)


def _require(table: dict, key: str, where: str, path: Path):
    if key not in table:
        raise InputError(f"missing required key {where}.{key}", path)
    return table[key]


def _build(data: dict, path: Path, text: str = "") -> Survey:
    root = path.parent
    recon = data.get("reconstruction", {})
    thermal = data.get("thermal", {})
    radiometry = data.get("radiometry", {})
    entries = data.get("sequence", [])
    # explicit poses and [thermal.camera] are all a sequence needs: no COLMAP model, no thermal images
    posed = bool(entries) and all(isinstance(e, dict) and e.get("pose") is not None and e.get("image") is None
                                  for e in entries)
    colmap = (None if posed and "colmap" not in recon else
              _path(root, _require(recon, "colmap", "[reconstruction]", path), "[reconstruction] colmap"))
    images = (None if posed and "images" not in thermal else
              _path(root, _require(thermal, "images", "[thermal]", path), "[thermal] images"))
    pairing = thermal.get("pairing", "stem")
    if pairing not in ("stem", "colmap") and not pairing.endswith(".csv"):
        raise InputError(f"[thermal] pairing must be 'stem', 'colmap' or a .csv file, got {pairing!r}", path)
    stem_replace = thermal.get("stem_replace")
    if stem_replace is not None:
        if len(stem_replace) != 2 or not all(isinstance(s, str) for s in stem_replace):
            raise InputError("[thermal] stem_replace must be two strings, [from, to]", path)
        stem_replace = tuple(stem_replace)
    fmt = thermal.get("format", "auto")
    if fmt not in FORMATS:
        raise InputError(f"[thermal] format must be one of {', '.join(FORMATS)}, got {fmt!r}", path)
    values = thermal.get("values", "raw")
    if values not in VALUES:
        raise InputError(f"[thermal] values must be one of {', '.join(VALUES)}, got {values!r}", path)
    camera = _camera(thermal.get("camera"), pairing, path)
    harmonise = thermal.get("harmonise", "none")
    if harmonise not in HARMONISE_MODES:
        raise InputError(f"[thermal] harmonise must be one of {', '.join(HARMONISE_MODES)}, got {harmonise!r}",
                         path)
    rig = _rig(thermal.get("rig"), pairing, path)
    slope, intercept = radiometry.get("slope"), radiometry.get("intercept")
    if (slope is None) != (intercept is None):
        raise InputError("[radiometry] slope and intercept go together", path)
    if slope is not None and "probes" in radiometry:
        raise InputError("[radiometry] give either probes or slope/intercept, not both", path)
    if slope == 0:
        raise InputError("[radiometry] slope must not be 0 (every texel would get the same temperature)", path)
    missing_images = thermal.get("missing_images", "warn")
    if missing_images not in MISSING_IMAGES:
        raise InputError(f"[thermal] missing_images must be 'warn' or 'error', got {missing_images!r}", path)
    bake = BakeSettings(**{k: v for k, v in data.get("bake", {}).items()}).validated()
    components = data.get("components", {})
    source = components.get("source", "materials")
    if source not in COMPONENT_SOURCES:
        raise InputError(f"[components] source must be one of {', '.join(COMPONENT_SOURCES)}", path)
    survey = Survey(
        path=path,
        name=data.get("name", path.parent.name),
        colmap=colmap,
        mesh=_path(root, recon.get("mesh"), "[reconstruction] mesh"),
        points=_path(root, recon.get("points"), "[reconstruction] points"),
        component_boxes=_path(root, components.get("boxes"), "[components] boxes"),
        georeference=_georeference(data.get("georeference"), root, path),
        sequences=(sequences := _sequences(entries, root, path, text)),
        thermography=_thermography(data.get("thermography", {}), path, data.get("bake", {}), sequences),
        rgb_images=_path(root, recon.get("rgb_images"), "[reconstruction] rgb_images"),
        thermal_images=images,
        pairing=pairing if not pairing.endswith(".csv") else str(_path(root, pairing)),
        stem_replace=stem_replace,
        format=fmt,
        values=values,
        nodata=thermal.get("nodata"),
        thermal_camera=camera,
        thermal_from_rgb=rig,
        probes=_path(root, radiometry.get("probes"), "[radiometry] probes"),
        slope=None if slope is None else float(slope),
        intercept=None if intercept is None else float(intercept),
        air_temperature_c=radiometry.get("air_temperature_c"),
        bake=bake,
        harmonise=harmonise,
        capture_times=_path(root, thermal.get("capture_times"), "[thermal] capture_times"),
        component_source=source,
        ifc=_path(root, components.get("ifc"), "[components] ifc"),
        component_defaults={k: v for k, v in components.items() if k in COMPONENT_KEYS},
        component_settings={k: v for k, v in components.items() if isinstance(v, dict)},
        min_anomaly_area_m2=float(components.get("min_anomaly_area_m2", 0.01)),
        date=_date(data.get("date"), path),
        boundary_margin_m=float(components.get("boundary_margin_m", 0.0)),
        extremes_min_views=int(components.get("extremes_min_views", 3)),
        missing_images=missing_images,
    )
    _check_paths(survey)
    return survey


def _date(value, path) -> str | None:
    if value is None:
        return None
    text = str(value)
    try:
        datetime.date.fromisoformat(text)
    except ValueError:
        raise InputError(f"date must be YYYY-MM-DD, got {text!r}", path) from None
    return text


def _camera(table, pairing, path) -> Camera | None:
    if table is None:
        if pairing != "colmap":
            raise InputError("[thermal.camera] is required unless pairing = 'colmap'", path)
        return None
    try:
        return Camera(
            _require(table, "model", "[thermal.camera]", path),
            _require(table, "width", "[thermal.camera]", path),
            _require(table, "height", "[thermal.camera]", path),
            tuple(_require(table, "params", "[thermal.camera]", path)),
        )
    except InputError as exc:
        raise InputError(f"[thermal.camera] {exc}", path) from None


def _rig(table, pairing, path) -> Rigid3:
    if table is None:
        return Rigid3.identity()
    q = table.get("rotation_wxyz", [1.0, 0.0, 0.0, 0.0])
    t = table.get("translation", [0.0, 0.0, 0.0])
    if len(q) != 4 or len(t) != 3:
        raise InputError("[thermal.rig] rotation_wxyz takes 4 numbers and translation 3", path)
    norm = math.sqrt(sum(float(v) ** 2 for v in q))
    if abs(norm - 1.0) > 1e-3:  # written to a few digits is fine; anything else is not a rotation
        raise InputError(f"[thermal.rig] rotation_wxyz must be a unit quaternion, its norm is {norm:.6g}", path)
    return Rigid3.from_quaternion([float(v) / norm for v in q], t)


def _georeference(table, root: Path, path: Path) -> dict | None:
    if table is None:
        return None
    if "crs" not in table:
        raise InputError("[georeference] crs is required (e.g. 'EPSG:32633' or 'auto-utm')", path)
    out = {"crs": table["crs"], "gps": table.get("gps", "none"), "transform": table.get("transform"),
           "gcps": _path(root, table.get("gcps"), "[georeference] gcps"),
           "gps_along_track": table.get("gps_along_track", "estimate")}
    if out["gps_along_track"] not in ("estimate", "none"):
        raise InputError(f"[georeference] gps_along_track must be 'estimate' or 'none', got "
                         f"{out['gps_along_track']!r}", path)
    if out["gps"] not in ("none", "exif"):
        raise InputError(f"[georeference] gps must be 'none' or 'exif', got {out['gps']!r}", path)
    transform = out["transform"]
    if transform is not None and not (len(transform) == 4 and all(
            isinstance(row, list) and len(row) == 4 and all(isinstance(v, int | float) and not isinstance(v, bool)
                                                             for v in row) for row in transform)):
        shape = " x ".join(str(len(r)) if isinstance(r, list) else type(r).__name__ for r in transform)
        raise InputError(f"[georeference] transform must be 4 rows of 4 numbers, got rows of {shape}", path)
    if out["transform"] is None and out["gcps"] is None and out["gps"] == "none":
        raise InputError("[georeference] needs gcps, gps = 'exif' or a transform", path)
    return out


def _sequences(entries, root: Path, path: Path, text: str) -> list:
    from ..sequences.frames import SequenceSpec

    out = []
    for k, entry in enumerate(entries, start=1):
        if not isinstance(entry, dict):
            raise InputError("sequence must be [[sequence]] tables", path)
        _check_keys(entry, "sequence", text, path, occurrence=k)
        where = f"[[sequence]] {entry.get('name', k)!r}"
        for key in ("name", "frames"):
            if key not in entry:
                raise InputError(f"{where}: {key} is required", path)
        if entry.get("image") is None and entry.get("pose") is None:
            raise InputError(f"{where} has no pose: give image (a COLMAP image) or pose", path)
        pose = entry.get("pose")
        if pose is not None and (len(pose) != 7 or not all(isinstance(v, NUMBER) and not isinstance(v, bool)
                                                           for v in pose)):
            raise InputError(f"{where}: pose is seven numbers, qw, qx, qy, qz, tx, ty, tz", path)
        rate = entry.get("frame_rate_hz")
        if rate is not None and not rate > 0:
            raise InputError(f"{where}: frame_rate_hz must be positive, got {rate}", path)
        if (rate is None) == (entry.get("timestamps") is None):
            raise InputError(f"{where}: give frame_rate_hz or timestamps (one of them)", path)
        if entry["name"] in {s.name for s in out}:
            raise InputError(f"{where}: two sequences have this name", path)
        out.append(SequenceSpec(
            entry["name"], _path(root, entry["frames"], f"{where} frames"), entry.get("image"),
            tuple(float(v) for v in pose) if pose is not None else None, float(rate) if rate is not None else None,
            _path(root, entry.get("timestamps"), f"{where} timestamps"), float(entry.get("flash_time_s", 0.0)),
            _path(root, entry.get("cold_frame"), f"{where} cold_frame"), _modulation(entry, where, path)))
    return out


def _modulation(entry: dict, where: str, path: Path) -> float | None:
    f = entry.get("modulation_frequency_hz")
    if f is not None and not f > 0:
        raise InputError(f"{where}: modulation_frequency_hz must be positive, got {f}", path)
    return None if f is None else float(f)


def _thermography(table: dict, path: Path, bake: dict | None = None, sequences=()) -> dict:
    from ..sequences.thermography import checked_processes

    keys = SCHEMA["thermography"]
    out = {k: table.get(k, key.default) for k, key in keys.items()}
    out["ppt_frequencies_hz"] = table.get("ppt_frequencies_hz")
    if "process" not in table and sequences and all(s.modulation_frequency_hz for s in sequences):
        out["process"] = ["lockin"]  # periodic heating: TSR and PPT describe a pulse
    box = out["sound_area"] = table.get("sound_area")
    if box is not None and not isinstance(box, str) and (
            len(box) != 6 or not all(isinstance(v, NUMBER) and not isinstance(v, bool) for v in box)
            or not all(box[k] < box[k + 3] for k in range(3))):
        raise InputError("[thermography] sound_area is a box: xmin, ymin, zmin, xmax, ymax, zmax (each min below its "
                         f"max), got {box}", path)
    # a texture size the survey gives: [thermography] resolution, else [bake] resolution; else automatic
    out["resolution"] = table.get("resolution", (bake or {}).get("resolution"))
    if out["resolution"] == "auto":  # [bake] resolution = "auto": the sequence's own automatic size
        out["resolution"] = None
    if out["resolution"] is not None and not (isinstance(out["resolution"], int) and 16 <= out["resolution"] <= 16384):
        raise InputError(f"[thermography] resolution must be 16 to 16384, got {out['resolution']}", path)
    out["process"] = checked_processes(out["process"], "[thermography] process", path)
    if not 1 <= out["tsr_order"] <= 9:
        raise InputError(f"[thermography] tsr_order must be 1 to 9, got {out['tsr_order']}", path)
    freqs = out["ppt_frequencies_hz"]
    if freqs is not None and (not freqs or not all(isinstance(f, NUMBER) and f > 0 for f in freqs)):
        raise InputError("[thermography] ppt_frequencies_hz must be positive numbers", path)
    if not out["defect_z"] > 0 or not out["min_defect_area_m2"] >= 0:
        raise InputError("[thermography] defect_z must be positive and min_defect_area_m2 not negative", path)
    return out


def _check_paths(survey: Survey):
    for label, p, want_dir in (
        ("[reconstruction] colmap", survey.colmap, True),
        ("[reconstruction] mesh", survey.mesh, False),
        ("[reconstruction] points", survey.points, False),
        ("[thermal] images", survey.thermal_images, True),
        ("[radiometry] probes", survey.probes, False),
        ("[components] ifc", survey.ifc, False),
        ("[components] boxes", survey.component_boxes, False),
        ("[georeference] gcps", (survey.georeference or {}).get("gcps"), False),
    ):
        if p is None:
            continue
        if want_dir and not p.is_dir():
            raise InputError(f"{label}: folder not found: {p}", survey.path)
        if not want_dir and not p.is_file():
            raise InputError(f"{label}: file not found: {p}", survey.path)
