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

from ..base.conventions import rotation_angle_deg
from ..base.errors import InputError
from ..geo.georeference import ROTATION_REFUSE_DEG
from ..io.pose_hints import read_pose_hints
from ..io.thermal_images import EXTENSIONS
from .write import toml_comment, toml_string

# DJI names a shot's thermal image *_T and its visible twin *_W (wide), *_V (visible) or *_Z (zoom)
_PAIR = re.compile(r"^(?P<base>.+)_(?P<kind>[TWVZ])$", re.IGNORECASE)
NADIR_PITCH_DEG = -75.0  # a gimbal pitched further down than this is a nadir (mapping) shot
MIN_PAIRS_FOR_RGB = 3  # RGB twins needed to reconstruct from them (and to solve a rig)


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
    gps: list = field(default_factory=list)  # (longitude, latitude, height) of each image with a position
    with_time: int = 0  # images with an EXIF capture time (harmonisation in time needs every one)
    nadir: int = 0  # shots with the gimbal pointing down
    with_pitch: int = 0

    @property
    def nadir_flight(self) -> bool:
        return self.with_pitch > 0 and self.nadir >= 0.8 * self.with_pitch


def _check_jpeg(path: Path) -> None:
    """A file named .jpg that is no JPEG, or one cut short, is named as such (not taken for an
    ordinary picture, nor left for the structure from motion to drop without a word)."""
    from PIL import Image

    with open(path, "rb") as fh:
        head = fh.read(16)
    if not head:
        raise InputError("the file is empty (0 bytes), not a JPEG", path)
    if not head.startswith(b"\xff\xd8\xff"):
        text = head.isascii() and all(32 <= c < 127 or c in (9, 10, 13) for c in head)
        raise InputError("not a JPEG: " + (f"it is text ({head[:12].decode()!r}...)" if text else
                                           f"it starts with the bytes {head[:4].hex(' ')}, a JPEG with ff d8 ff"),
                         path)
    try:
        with Image.open(path) as image:
            image.load()  # decodes every scan: a cut file raises here
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"a damaged or truncated JPEG ({exc})", path) from None


def _check_finite(path: Path, data) -> None:
    if np.asarray(data).dtype.kind not in "fiu":
        raise InputError(f"the array holds {np.asarray(data).dtype} values, not temperatures", path)
    if not np.isfinite(np.asarray(data)).any():
        raise InputError("the image holds no finite value (every pixel is NaN or infinite): no temperature to "
                         "use", path)


def _kind_of(path: Path) -> str:
    """What one file is, from its bytes (not only its name)."""
    suffix = path.suffix.lower()
    if suffix in (".jpg", ".jpeg"):
        from ..io.rjpeg import read_dji_raw

        _check_jpeg(path)
        head = path.read_bytes()[:200_000]
        if b"FLIR\x00" in head:
            return "flir_rjpeg"
        try:
            read_dji_raw(path)
            return "dji_rjpeg"
        except InputError:
            return "rgb"
    if suffix == ".npy":
        try:
            data = np.load(path, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(f"not a readable NPY array ({exc})", path) from None
        _check_finite(path, data)
        return "float"
    import cv2

    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH)
    if data is None:
        raise InputError("not a readable image", path)
    if data.dtype.kind == "f":
        _check_finite(path, data)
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
    from ..io.thermal_images import read_thermal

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
            inv.with_time += 1
        if hints.latitude_deg is not None:
            inv.with_gps += 1
            height = hints.absolute_altitude_m if hints.absolute_altitude_m is not None else hints.gps_altitude_m
            inv.gps.append((hints.longitude_deg, hints.latitude_deg, height or 0.0))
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
    resolution: int | str
    fusion: str
    notes: list[str] = field(default_factory=list)  # lines for the person, also the survey's header
    reconstruction: dict | None = None
    pairs: PairSetup | None = None  # RGB-first: the RGB model is `colmap`, the thermal camera and rig estimated
    harmonise: str = "none"
    georeference: bool = False  # [georeference] from the images' GPS (auto-utm)
    surface: str = "given"  # the mesh: "dense" (init's DSM), "sparse" (init's terrain) or "given" (--mesh)


@dataclass
class PairSetup:
    """RGB + thermal pairs: the thermal camera and the rig, and how they were found."""

    rgb_suffix: str  # "_W": the RGB image of a shot is <base>_W, its thermal image <base>_T
    thermal_suffix: str
    solution: object  # rig_pairs.RigSolution: the hand-eye solve the refinement started from
    refinement: object  # rig_pairs.RigRefinement: the thermal camera and the rig (RGB reconstruction units)
    thermal_registered: int
    source: str  # how the rig was found, for the survey's comment

    @property
    def camera(self):
        return self.refinement.camera

    @property
    def rig(self):
        return self.refinement.rig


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
    lines += [f"# {toml_comment(note)}" for note in plan.notes]
    generic = inv.folder.name.lower() in ("images", "thermal", "ir", "img", "photos")
    lines += ["", f"name = {toml_string(inv.folder.parent.name if generic else inv.folder.name)}"]
    if inv.first:
        lines.append(f"date = {toml_string(inv.first[:10].replace(':', '-'))}  # the first capture time in the EXIF")
    pairs = plan.pairs
    lines += ["", "[reconstruction]",
              f"colmap = {toml_string(_toml_path(plan.colmap, out))}"
              + ("  # given to init" if not plan.reconstruction else
                 f"  # made by init: pycolmap SfM on the {len(inv.visible)} RGB images ({pairs.rgb_suffix})"
                 if pairs else "  # made by init: pycolmap SfM on these images"),
              f"mesh = {toml_string(_toml_path(plan.mesh, out))}  # " + SURFACE_COMMENTS[plan.surface]]
    if pairs:
        lines.append(f"rgb_images = {toml_string(_toml_path(inv.folder, out))}  # the RGB twins: review backgrounds")
    lines += ["", "[thermal]", f"images = {toml_string(_toml_path(inv.folder, out))}  # {n} thermal images "
                               f"({toml_comment(inv.kind)})"]
    if pairs:
        lines += ['pairing = "stem"  # each thermal image takes the pose of its RGB twin through the rig',
                  f"stem_replace = [{toml_string(pairs.rgb_suffix)}, {toml_string(pairs.thermal_suffix)}]  "
                  f"# <base>{toml_comment(pairs.rgb_suffix)} (RGB) pairs with "
                  f"<base>{toml_comment(pairs.thermal_suffix)} (thermal)"]
    else:
        lines.append('pairing = "colmap"  # the thermal images are the COLMAP images (the model was built from them)')
    lines += [f"format = {toml_string(plan.format)}",
              f"values = {toml_string(plan.values)}  # "
              + ("degrees C through DJI's conversion (dji-thermal-cli)" if plan.values == "celsius" and
                 plan.format == "dji_rjpeg" else "degrees C" if plan.values == "celsius" else
                 "raw sensor counts: add [radiometry] probes or slope/intercept for degrees C")]
    if plan.harmonise == "shading":
        lines.append('harmonise = "shading"  # an uncooled core drifts between its shutter corrections: each '
                     "view's offset and its shading across the frame against the others, in capture time "
                     "(held-out error on the real DJI survey 0.79 C against 1.36 C with none)")
    if pairs:
        cam, sol, ref = pairs.camera, pairs.solution, pairs.refinement
        t = pairs.rig.translation
        angle = rotation_angle_deg(pairs.rig.rotation)
        lines += ["", f"[thermal.camera]  # estimated by init from the {pairs.thermal_registered} registered thermal "
                  "images, refined with the rig",
                  f"model = {toml_string(cam.model)}", f"width = {cam.width}", f"height = {cam.height}",
                  "params = [" + ", ".join(f"{v:.9g}" for v in cam.params) + "]",
                  "", f"[thermal.rig]  # thermal_from_rgb, {pairs.source}: {np.linalg.norm(t):.4g} units between the "
                  f"optical centres, {angle:.3f} deg; {len(sol.pairs)} pairs, thermal reprojection "
                  f"{ref.rms_px:.2f} px RMS over {ref.observations} observations",
                  "rotation_wxyz = [" + ", ".join(f"{v:.12g}" for v in pairs.rig.quaternion_wxyz) + "]",
                  "translation = [" + ", ".join(f"{v:.9g}" for v in t) + "]  # reconstruction units"]
    lines += ["", "[bake]",
              (f"resolution = {toml_string(plan.resolution)}  # a texel about one image pixel on the surface (the "
               "views' pixel footprint), capped by memory" if plan.resolution == "auto" else
               f"resolution = {plan.resolution}  # texels per side of the temperature texture"),
              f"fusion = {toml_string(plan.fusion)}  # robust to reflections and single odd shots",
              "max_incidence_deg = 75  # samples seen more obliquely than this are dropped",
              'engine = "projection"  # the views projected on the CPU; "cameralight" is the Cycles reference '
              "(the same samples, slower)", ""]
    if plan.georeference:
        lines += ["[georeference]  # the flight in the world: `thermal georeference` prints the fit, `thermal ortho` "
                  "maps the twin",
                  'crs = "auto-utm"  # the UTM zone of the images\' GPS',
                  f'gps = "exif"  # the camera positions in {inv.with_gps} of {n} images\' EXIF/XMP', ""]
    return "\n".join(lines)


SURFACE_COMMENTS = {
    "dense": "made by init: a dense surface (DSM) from the thermal frames, the sparse terrain where the "
             "matching is weak (held-out error on the real DJI survey 0.67 C against 0.73 C for the terrain)",
    "sparse": "made by init: a 2.5D terrain over the sparse points",
    "given": "given to init"}
SURFACES = ("auto", "dense", "sparse")


def plan_survey(images, out, colmap=None, mesh=None, matcher: str | None = None, progress=None,
                surface: str = "auto") -> Plan:
    """Inventory, SfM and terrain as needed; returns the plan (writes DIR/reconstruction/ when it
    reconstructs). progress(text) is told each stage. surface, without a mesh: "dense" (a DSM from
    the frames, geo/dsm.py), "sparse" (the terrain over the sparse points), or "auto": dense for a
    nadir flight of thermal frames that are the model's images, else sparse."""
    from ..geo.reconstruct import reconstruct, terrain_from_model

    if surface not in SURFACES:
        raise InputError(f"--surface must be one of {', '.join(SURFACES)}, got {surface!r}")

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
    rgb_first = len(inv.visible) >= MIN_PAIRS_FOR_RGB
    if inv.visible:
        notes.append(f"{len(inv.visible)} RGB twins of the thermal shots found by their names (_W/_V/_Z): "
                     + ("the geometry comes from the RGB images (more pixels, more texture) and the thermal camera "
                        "and rig from the pairs" if rgb_first else
                        f"fewer than {MIN_PAIRS_FOR_RGB}, so init reconstructs from the thermal images"))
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
                                     "terrain" if mesh is None else "none", progress=say,
                                     names=[p.name for p in inv.visible] if rgb_first else None)
        reconstruction["seconds_total"] = time.perf_counter() - t
        notes.append(f"SfM registered {reconstruction['registered']} of {reconstruction['images']} "
                     f"{'RGB ' if rgb_first else ''}images, "
                     f"{reconstruction['points']} points, "
                     f"{reconstruction['mean_reprojection_error_px']:.2f} px mean reprojection error")
        colmap = Path(reconstruction["sparse"])
        if mesh is None:
            mesh = Path(reconstruction["mesh"])
    colmap = Path(colmap)
    pairs = None
    if rgb_first and (reconstruction is not None or _model_holds(colmap, inv.visible)):
        pairs = pair_setup(inv, colmap, out / "reconstruction" / "thermal", matcher, say)
        notes.append(f"thermal camera: {pairs.camera.model} from {pairs.thermal_registered} thermal images; rig "
                     f"{pairs.source} ({len(pairs.solution.pairs)} pairs)"
                     + (f"; left out: {', '.join(sorted(pairs.solution.left_out))}" if pairs.solution.left_out else ""))
    made = "given"
    if mesh is None or reconstruction is not None and Path(mesh) == Path(reconstruction.get("mesh", "")):
        made = "sparse"
        if mesh is None:
            mesh = terrain_from_model(colmap, out / "terrain.obj")
        if surface == "dense" or surface == "auto" and inv.nadir_flight and pairs is None:
            if pairs is not None:
                raise InputError("--surface dense needs the thermal frames to be the model's images; with RGB + "
                                 "thermal pairs the model is the RGB images' (give --mesh, or --surface sparse)")
            from ..geo.dsm import dsm_from_model

            say("dense surface: SGBM on neighbouring frames")
            try:
                mesh, dense = dsm_from_model(colmap, inv.folder, Path(mesh).with_name("dsm.obj"), progress=say)
            except InputError as exc:
                if surface == "dense":
                    raise
                notes.append(f"no dense surface ({exc}): the sparse terrain instead")
            else:
                made = "dense"
                notes.append(f"mesh: a dense surface (DSM) from the thermal frames, {len(dense.pairs)} stereo pairs, "
                             f"{dense.used.sum() / max(1, np.isfinite(dense.height).sum()):.0%} of its cells matched, "
                             "the sparse terrain in the rest (right for a nadir flight; for facades give --mesh)")
    if made == "sparse":
        notes.append("mesh: a 2.5D terrain over the sparse points " + (
            "(right for a nadir flight)" if inv.nadir_flight else
            "(poor for facades and oblique views: give --mesh, e.g. a photogrammetry mesh)"))
    harmonise = "none"
    if inv.kind == "dji_rjpeg" and inv.with_time == len(inv.thermal) and len(inv.thermal) >= 3:
        harmonise = "shading"  # every DJI thermal core we know of is uncooled (drifts, shutter corrections)
        notes.append("DJI's uncooled core: per-view offsets and shading in capture time (harmonise = \"shading\")")
    elif inv.kind == "dji_rjpeg":
        notes.append(f"capture times in {inv.with_time} of {len(inv.thermal)} images: no harmonisation in time")
    georeference = inv.with_gps >= 3  # a similarity needs three positions
    roll = _gps_rotation_sigma_deg(inv.gps) if georeference else None
    if roll is not None and roll > ROTATION_REFUSE_DEG:
        georeference = False
        notes.append(f"GPS in {inv.with_gps} images, but along one line: they would fix the rotation about it only "
                     f"to +-{roll:.1f} deg, so no [georeference] (add gcps = ... to place this flight)")
    elif georeference:
        notes.append(f"GPS in {inv.with_gps} images: georeferenced from it ([georeference] crs = \"auto-utm\")")
    return Plan(inv, colmap, Path(mesh), values, fmt, "auto", "median", notes, reconstruction, pairs,
                harmonise=harmonise, georeference=georeference, surface=made)


GPS_NOISE_M = 0.5  # a drone's GNSS fixes within one flight, 1 sigma per axis (the real DJI survey's fit: 0.46 m)


def _gps_rotation_sigma_deg(gps: list) -> float | None:
    """How well a flight's GPS positions fix a georeference's rotation (1 sigma, degrees) at
    GPS_NOISE_M: the same layout test `thermal georeference` refuses a fit by. One straight leg
    leaves the roll about it to the noise. None where the positions cannot be projected."""
    from ..geo.georeference import Similarity, precision, utm_zone

    try:
        from pyproj import Transformer
    except ImportError:
        return None
    lonlat = np.asarray(gps, np.float64)
    to_utm = Transformer.from_crs("EPSG:4979", f"EPSG:{utm_zone(*np.median(lonlat[:, :2], axis=0))}",
                                  always_xy=True)
    xyz = np.column_stack(to_utm.transform(lonlat[:, 0], lonlat[:, 1], lonlat[:, 2]))
    if not np.all(np.isfinite(xyz)):
        return None
    identity = Similarity(1.0, np.eye(3), np.zeros(3))
    return precision(xyz, xyz, identity, GPS_NOISE_M)[0]


def _model_holds(colmap: Path, visible: list[Path]) -> bool:
    """Whether a given COLMAP model is of the RGB twins (then it is the RGB-first geometry)."""
    from ..io.colmap import read_model

    names = {im.name for im in read_model(colmap).images.values()}
    return sum(p.name in names for p in visible) >= MIN_PAIRS_FOR_RGB


def _base(name: str) -> tuple[str, str] | None:
    m = _PAIR.match(Path(name).stem)
    return (m["base"], "_" + m["kind"]) if m else None


def pair_setup(inv: Inventory, rgb_model: Path, work: Path, matcher: str | None, say) -> PairSetup:
    """The thermal camera and the rig of RGB + thermal pairs. No DJI file we know of carries the
    infrared-to-visible extrinsics (their calibration tags describe each image alone), so the rig
    comes from the pairs: a second structure from motion of the thermal images alone (its bundle
    adjustment also gives the thermal intrinsics), then the hand-eye solve of rig_pairs against
    the RGB model's poses."""
    import shutil

    import cv2

    from ..calibration.rig_pairs import refine_rig, rig_from_pairs
    from ..geo.reconstruct import equalised_for_features, reconstruct
    from ..io.colmap import read_model
    from ..io.thermal_images import read_thermal

    rgb = read_model(rgb_model)
    rgb_poses, rgb_suffixes = {}, []
    for im in rgb.images.values():
        if (b := _base(im.name)) is not None:
            rgb_poses[b[0]] = im.cam_from_world
            rgb_suffixes.append(b[1])
    images8 = work.parent / f"{work.name}_images8"  # beside the model: a reconstruction never writes into its images
    shutil.rmtree(work, ignore_errors=True)
    shutil.rmtree(images8, ignore_errors=True)
    images8.mkdir(parents=True)
    say(f"init: thermal images for features ({len(inv.thermal)})")
    thermal_suffix = {}
    for p in inv.thermal:
        values = read_thermal(p, "dji_rjpeg" if inv.kind == "dji_rjpeg" else "auto")
        cv2.imwrite(str(images8 / f"{p.stem}.png"), equalised_for_features(values))
        if (b := _base(p.name)) is not None:
            thermal_suffix[b[0]] = b[1]
    chosen = matcher or ("sequential" if len(inv.thermal) > 60 else "exhaustive")
    by_hand = ("the thermal camera and the rig cannot be found from the pairs: write [thermal.camera] and "
               "[thermal.rig] into the survey by hand (docs/survey.md)")
    try:
        summary = reconstruct(images8, work, chosen, "OPENCV", True, "none", progress=say,
                              refine_principal_point=True)
    except InputError as exc:
        raise InputError(f"the thermal images alone give no reconstruction ({str(exc).split(': ', 1)[-1]}); "
                         + by_hand, inv.folder) from None
    finally:
        shutil.rmtree(images8, ignore_errors=True)
    thermal = read_model(Path(summary["sparse"]))
    thermal_poses = {b[0]: im.cam_from_world for im in thermal.images.values() if (b := _base(im.name))}
    # a typical viewing distance in RGB units: a rotation error is weighed by what it moves there
    xyz = rgb.points.xyz[:: max(1, len(rgb.points.xyz) // 4000)]
    depth = float(np.median([np.median(np.linalg.norm(xyz - pose.centre, axis=1)) for pose in rgb_poses.values()]))
    try:
        solution = rig_from_pairs(rgb_poses, thermal_poses, depth)
    except InputError as exc:
        raise InputError(f"{exc}; {by_hand}", inv.folder) from None
    say(f"init: rig bundle adjustment over {len(solution.pairs)} pairs")
    image, track, xy = [], [], []
    for im in thermal.images.values():
        if (b := _base(im.name)) is not None and b[0] in solution.pairs:
            image.append(np.full(len(im.points2d), solution.pairs.index(b[0])))
            track.append(im.point3d_ids)
            xy.append(im.points2d)
    _, track = np.unique(np.concatenate(track), return_inverse=True)
    refinement = refine_rig(solution.rig, next(iter(thermal.cameras.values())),
                            [rgb_poses[b] for b in solution.pairs], np.concatenate(image), track, np.concatenate(xy),
                            depth)
    rgb_suffix = max(set(rgb_suffixes), key=rgb_suffixes.count)
    t_suffix = [thermal_suffix[b] for b in solution.pairs if b in thermal_suffix]
    return PairSetup(rgb_suffix, max(set(t_suffix), key=t_suffix.count) if t_suffix else "_T", solution,
                     refinement, summary["registered"],
                     "estimated by init from the pairs (a thermal-only reconstruction, a hand-eye solve against "
                     "the RGB poses, then a rig bundle adjustment)")
