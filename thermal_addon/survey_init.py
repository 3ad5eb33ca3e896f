"""`thermal init IMAGES --out DIR`: from a folder of images to a survey file that says why.

It looks at what the folder holds (DJI or FLIR radiometric JPEGs, 16-bit counts, float images,
RGB/thermal pairs by their DJI names), reads the metadata (camera, capture times, GPS, gimbal
pitch), runs the structure from motion when no COLMAP model is given, makes a terrain mesh when
no mesh is given, and writes DIR/survey.toml with a comment on every choice. No Blender needed.
"""

from __future__ import annotations

import importlib.util
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .pose_hints import read_pose_hints
from .thermal_images import EXTENSIONS

# DJI names a shot's thermal image *_T and its visible twin *_W (wide), *_V (visible) or *_Z (zoom)
_PAIR = re.compile(r"^(?P<base>.+)_(?P<kind>[TWVZ])$", re.IGNORECASE)
NADIR_PITCH_DEG = -75.0  # a gimbal pitched further down than this is a nadir (mapping) shot


@dataclass
class Inventory:
    folder: Path
    kind: str  # dji_rjpeg | flir_rjpeg | counts | float | rgb
    thermal: list[Path]
    visible: list[Path] = field(default_factory=list)  # RGB twins of the thermal shots (DJI names)
    cameras: list[str] = field(default_factory=list)  # "DJI MAVIC2-ENTERPRISE-ADVANCED", ...
    size: tuple[int, int] | None = None  # thermal width, height
    first: str | None = None  # capture times
    last: str | None = None
    with_gps: int = 0
    nadir: int = 0  # shots with the gimbal pointing down
    with_pitch: int = 0

    @property
    def nadir_flight(self) -> bool:
        return self.with_pitch > 0 and self.nadir >= 0.8 * self.with_pitch


def _kind_of(path: Path) -> str:
    """What one file is, from its bytes (not only its name)."""
    suffix = path.suffix.lower()
    if suffix in (".jpg", ".jpeg"):
        from .rjpeg import read_dji_raw

        head = path.read_bytes()[:200_000]
        if b"FLIR\x00" in head:
            return "flir_rjpeg"
        try:
            read_dji_raw(path)
            return "dji_rjpeg"
        except InputError:
            return "rgb"
    if suffix == ".npy":
        return "float"
    import cv2

    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH)
    if data is None:
        raise InputError("not a readable image", path)
    if data.dtype == np.uint16:
        return "counts"
    if data.dtype in (np.float32, np.float64):
        return "float"
    return "rgb"


def inventory(folder) -> Inventory:
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("image folder not found", folder)
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in EXTENSIONS)
    if not files:
        raise InputError("no images (JPEG, PNG, TIFF, EXR, NPY) in the folder", folder)
    kinds = {p: _kind_of(p) for p in files}
    thermal_kinds = sorted({k for k in kinds.values() if k != "rgb"})
    if not thermal_kinds:
        raise InputError("no thermal images here: every image is an ordinary 8-bit picture (radiometric JPEGs, "
                         "16-bit counts or float images are needed)", folder)
    if len(thermal_kinds) > 1:
        raise InputError(f"thermal images of several kinds in one folder ({', '.join(thermal_kinds)}): put each "
                         "camera's images in a folder of its own", folder)
    thermal = [p for p in files if kinds[p] != "rgb"]
    stems = {p.stem.upper(): p for p in files}
    visible = []
    for p in thermal:
        m = _PAIR.match(p.stem)
        if m and m["kind"].upper() == "T":
            twin = next((stems.get(f"{m['base']}_{k}".upper()) for k in "WVZ" if f"{m['base']}_{k}".upper() in stems),
                        None)
            if twin is not None and kinds[twin] == "rgb":
                visible.append(twin)
    inv = Inventory(folder, thermal_kinds[0], thermal, visible)
    _read_metadata(inv)
    return inv


def _read_metadata(inv: Inventory):
    from .thermal_images import read_thermal

    first = read_thermal(inv.thermal[0], "dji_rjpeg" if inv.kind == "dji_rjpeg" else "auto") \
        if inv.kind != "flir_rjpeg" else None
    if first is not None:
        inv.size = (int(first.shape[1]), int(first.shape[0]))
    stamps, cameras = [], set()
    for p in inv.thermal:
        if p.suffix.lower() not in (".jpg", ".jpeg"):
            continue
        try:
            hints = read_pose_hints(p)
        except InputError:
            continue
        if hints.captured_at:
            stamps.append(hints.captured_at)
        if hints.latitude_deg is not None:
            inv.with_gps += 1
        if hints.gimbal_pitch_deg is not None:
            inv.with_pitch += 1
            inv.nadir += hints.gimbal_pitch_deg <= NADIR_PITCH_DEG
        if hints.camera_make or hints.camera_model:
            cameras.add(" ".join(filter(None, (hints.camera_make, hints.camera_model))))
    inv.cameras = sorted(cameras)
    if stamps:
        inv.first, inv.last = min(stamps), max(stamps)


def have_dji_celsius() -> bool:
    return importlib.util.find_spec("dji_thermal_cli") is not None


@dataclass
class Plan:
    """What init decided, each with the reason written beside it in the survey."""

    inventory: Inventory
    colmap: Path
    mesh: Path
    values: str
    format: str
    resolution: int
    fusion: str
    notes: list[str] = field(default_factory=list)  # lines for the person, also the survey's header
    reconstruction: dict | None = None


def _toml_path(path: Path, base: Path) -> str:
    try:
        return path.resolve().relative_to(base.resolve()).as_posix()
    except ValueError:
        return path.resolve().as_posix()


def survey_text(plan: Plan, out: Path) -> str:
    inv = plan.inventory
    n = len(inv.thermal)
    lines = ["# Thermal Twin survey written by `thermal init`. Every choice is said here; change any of them,",
             "# then `thermal check` this file. All keys: docs/survey.md.", "#"]
    lines += [f"# {note}" for note in plan.notes]
    generic = inv.folder.name.lower() in ("images", "thermal", "ir", "img", "photos")
    lines += ["", f'name = "{inv.folder.parent.name if generic else inv.folder.name}"']
    if inv.first:
        lines.append(f'date = "{inv.first[:10].replace(":", "-")}"  # the first capture time in the EXIF')
    lines += ["", "[reconstruction]",
              f'colmap = "{_toml_path(plan.colmap, out)}"'
              + ("  # made by init: pycolmap SfM on these images" if plan.reconstruction else "  # given to init"),
              f'mesh = "{_toml_path(plan.mesh, out)}"'
              + ("  # made by init: a 2.5D terrain over the sparse points" if plan.reconstruction or
                 plan.mesh.name == "terrain.obj" else "  # given to init"),
              "", "[thermal]",
              f'images = "{_toml_path(inv.folder, out)}"  # {n} thermal images ({inv.kind})',
              'pairing = "colmap"  # the thermal images are the COLMAP images (the model was built from them)',
              f'format = "{plan.format}"',
              f'values = "{plan.values}"  # '
              + ("degrees C through DJI's conversion (dji-thermal-cli)" if plan.values == "celsius" and
                 plan.format == "dji_rjpeg" else "degrees C" if plan.values == "celsius" else
                 "raw sensor counts: add [radiometry] probes or slope/intercept for degrees C"),
              "", "[bake]",
              f"resolution = {plan.resolution}  # texels per side of the temperature texture",
              f'fusion = "{plan.fusion}"  # robust to reflections and single odd shots',
              "max_incidence_deg = 75  # samples seen more obliquely than this are dropped", ""]
    return "\n".join(lines)


def plan_survey(images, out, colmap=None, mesh=None, matcher: str | None = None, progress=None) -> Plan:
    """Inventory, SfM and terrain as needed; returns the plan (writes DIR/reconstruction/ when it
    reconstructs). progress(text) is told each stage."""
    from .reconstruct import reconstruct, terrain_from_model

    say = progress or (lambda text: None)
    out = Path(out)
    inv = inventory(images)
    notes = [f"{len(inv.thermal)} thermal images in {inv.folder}: {inv.kind}"
             + (f", {inv.size[0]}x{inv.size[1]}" if inv.size else "")
             + (f", from {', '.join(inv.cameras)}" if inv.cameras else "")]
    if inv.first:
        notes.append(f"captured {inv.first} to {inv.last}; GPS in {inv.with_gps} of {len(inv.thermal)}")
    if inv.with_pitch:
        notes.append(f"gimbal pointing down (pitch <= {NADIR_PITCH_DEG:g} deg) in {inv.nadir} of {inv.with_pitch}: "
                     + ("a nadir (mapping) flight" if inv.nadir_flight else "oblique views"))
    if inv.visible:
        notes.append(f"{len(inv.visible)} RGB twins of the thermal shots found by their names (_W/_V/_Z); init "
                     "reconstructs from the thermal images: RGB-first reconstruction with a rig is not built yet")
    if inv.kind == "flir_rjpeg":
        raise InputError("FLIR radiometric JPEGs: thermal init does not set these up yet; write the survey by hand "
                         "(docs/survey.md) with format = \"flir_rjpeg\"", inv.folder)
    fmt = {"dji_rjpeg": "dji_rjpeg", "counts": "auto", "float": "auto"}[inv.kind]
    if inv.kind == "dji_rjpeg":
        values = "celsius" if have_dji_celsius() else "raw"
        notes.append("degrees C through DJI's conversion with each file's own emissivity, distance and humidity"
                     if values == "celsius" else
                     "raw counts: dji-thermal-cli (DJI's conversion to degrees C) is not installed here")
    else:
        values = "raw" if inv.kind == "counts" else "celsius"
        notes.append("16-bit counts: raw values" if inv.kind == "counts" else "float images: taken as degrees C")
    reconstruction = None
    if colmap is None:
        if len(inv.thermal) < 3:
            raise InputError(f"structure from motion needs at least 3 thermal images, found {len(inv.thermal)}",
                             inv.folder)
        chosen = matcher or ("sequential" if len(inv.thermal) > 60 else "exhaustive")
        notes.append(f"no COLMAP model given: pycolmap SfM, {chosen} matching "
                     + ("(a long flight: neighbours in name order)" if chosen == "sequential" else
                        "(every pair: fine up to a few hundred images)"))
        t = time.perf_counter()
        reconstruction = reconstruct(inv.folder, out / "reconstruction", chosen, "OPENCV", True,
                                     "terrain" if mesh is None else "none", progress=say)
        reconstruction["seconds_total"] = time.perf_counter() - t
        notes.append(f"SfM registered {reconstruction['registered']} of {reconstruction['images']} images, "
                     f"{reconstruction['points']} points, "
                     f"{reconstruction['mean_reprojection_error_px']:.2f} px mean reprojection error")
        colmap = Path(reconstruction["sparse"])
        if mesh is None:
            mesh = Path(reconstruction["mesh"])
    colmap = Path(colmap)
    if mesh is None:
        mesh = terrain_from_model(colmap, out / "terrain.obj")
    if reconstruction is not None or Path(mesh).name == "terrain.obj":
        notes.append("mesh: a 2.5D terrain over the sparse points " + (
            "(right for a nadir flight)" if inv.nadir_flight else
            "(poor for facades and oblique views: give --mesh, e.g. a photogrammetry mesh)"))
    return Plan(inv, colmap, Path(mesh), values, fmt, 1024 if len(inv.thermal) <= 100 else 2048, "median",
                notes, reconstruction)

