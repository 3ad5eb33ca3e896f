"""The command line: `python -m thermal_addon ...` and `blender -b -c thermal ...` run this.

The only code that reads argparse. The extension's register() registers `thermal` as a Blender
command line command (register_blender_command); `python -m thermal_addon` calls main().

Exit codes (DESIGN.md): 0 done, 1 failed while running, 2 bad input (the message names the file
and the problem). Commands that need Blender import the scene layer only when they run.
"""

from __future__ import annotations

import argparse
import errno
import re
import sys
import traceback
from pathlib import Path

from .. import __version__
from ..base.errors import Cancelled, InputError
from ..survey.schema import SCHEMA
from .requests import (
    BakeRequest,
    ClusterRequest,
    ExportRequest,
    FuseRequest,
    GeoreferenceRequest,
    InitRequest,
    OrthoRequest,
    Overrides,
    ProfileRequest,
    ReportRequest,
    SequenceRequest,
    ValidateRequest,
    optional_path,
)

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
# the [bake] flags' choices: the survey keys' own (survey/schema.py declares each setting once)
FUSION_MODES, DEVICES, ENGINES = (SCHEMA["bake"][k].choices for k in ("fusion", "device", "engine"))
# options whose value is a list of numbers, which may start with a minus sign ("--at -0.4,0,1")
NUMBER_LISTS = ("--at", "--bounds")
_NUMBER_LIST = re.compile(r"-[0-9.][0-9.eE+-]*(,[-+]?[0-9.][0-9.eE+-]*)*")


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so a Blender session survives a typo."""

    def error(self, message):
        raise InputError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="thermal", description="Thermal Twin: thermal digital twins in Blender.")
    parser.add_argument("--version", action="version", version=f"Thermal Twin {__version__}")
    parser.add_argument("--verbose", action="store_true", help="show tracebacks and Blender's own messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    check = sub.add_parser("check", help="validate a survey file and its inputs")
    check.add_argument("survey", help="survey.toml")
    check.add_argument("--json", action="store_true", help="machine-readable summary")

    info = sub.add_parser("info", help="summarise a COLMAP model (cameras, images, points, error)")
    info.add_argument("colmap", help="folder with a COLMAP model (binary or text)")
    info.add_argument("--json", action="store_true", help="machine-readable summary")

    cal = sub.add_parser("calibrate", help="calibrate the thermal camera from heated-target images")
    cal.add_argument("survey", help="survey.toml ([thermal.camera] is written with --write)")
    cal.add_argument("--targets", required=True, help="folder of target images (16-bit PNG/TIFF, EXR, NPY)")
    cal.add_argument("--pattern", choices=("chessboard", "circles"), default="chessboard")
    cal.add_argument("--size", default="9x6", help="inner corners (chessboard) or circles per row x rows")
    cal.add_argument("--spacing", type=float, default=0.05, help="square or circle spacing in metres")
    cal.add_argument("--model", choices=("OPENCV", "FULL_OPENCV", "OPENCV_FISHEYE"), default="FULL_OPENCV")
    cal.add_argument("--write", action="store_true", help="write the result into the survey's [thermal.camera]")
    cal.add_argument("--json", action="store_true", help="machine-readable summary")

    rec = sub.add_parser("reconstruct", help="structure from motion (pycolmap) and a terrain mesh from images")
    rec.add_argument("images", help="folder of images (the thermal or RGB images of the survey)")
    rec.add_argument("--out", required=True, help="output folder (sparse/0, terrain.obj)")
    rec.add_argument("--matcher", choices=("exhaustive", "sequential"), default="exhaustive",
                     help="exhaustive for up to a few hundred images, sequential for flight lines")
    rec.add_argument("--camera-model", default="OPENCV", dest="camera_model", help="COLMAP camera model to fit")
    rec.add_argument("--per-image-camera", action="store_true", dest="per_image_camera",
                     help="one camera per image instead of one shared camera")
    rec.add_argument("--mesh", choices=("terrain", "none"), default="terrain",
                     help="terrain: a 2.5D Delaunay mesh of the points (nadir surveys)")
    rec.add_argument("--json", action="store_true", help="machine-readable summary")

    init = sub.add_parser("init", help="a survey from a folder of images: SfM, terrain, survey.toml, check")
    init.add_argument("images", help="folder of thermal images (DJI R-JPEG, 16-bit counts, float TIFF/EXR/NPY)")
    init.add_argument("--out", required=True, help="folder for survey.toml, the reconstruction and the twin")
    init.add_argument("--colmap", help="use this COLMAP model instead of running the structure from motion")
    init.add_argument("--mesh", help="use this mesh instead of a terrain from the sparse points")
    init.add_argument("--surface", choices=("auto", "dense", "sparse"), default="auto",
                      help="without --mesh: dense (a DSM from the thermal frames by SGBM, the sparse terrain where "
                           "the matching is weak), sparse (the terrain over the sparse points), auto (dense for a "
                           "nadir flight)")
    init.add_argument("--matcher", choices=("exhaustive", "sequential"),
                      help="SfM matching (default: exhaustive up to 60 images, sequential beyond)")
    init.add_argument("--bake", action="store_true", help="go on and bake the twin into OUT/twin")
    init.add_argument("--force", action="store_true", help="overwrite an existing OUT/survey.toml")
    init.add_argument("--json", action="store_true", help="machine-readable summary")

    bake = sub.add_parser("bake", help="bake the survey's thermal images into textures (needs bpy)")
    bake.add_argument("survey", help="survey.toml")
    bake.add_argument("--out", required=True, help="output folder")
    bake.add_argument("--resolution", type=_resolution, help="texture size in texels, or 'auto' (overrides "
                     "[bake])")
    bake.add_argument("--fusion", choices=FUSION_MODES)
    bake.add_argument("--max-incidence", type=float, dest="max_incidence_deg", metavar="DEG")
    bake.add_argument("--views", metavar="A:B", help="bake only views A..B-1 (a shard)")
    bake.add_argument("--device", choices=DEVICES)
    bake.add_argument("--engine", choices=ENGINES,
                      help="cameralight: Cycles bakes each view (the reference); projection: computed on the CPU")
    bake.add_argument("--no-cache", action="store_true", dest="no_cache",
                      help="do not read or write DIR/cache (per-view results that make a run resumable)")
    bake.add_argument("--force", action="store_true",
                      help="bake even when DIR already holds this very run (the view cache is still used)")
    bake.add_argument("--cluster", metavar="ADDRESS",
                      help="spread view shards over this Dask scheduler (tcp://host:8786), then fuse here")
    bake.add_argument("--shard-size", type=int, dest="shard_size",
                      help=f"views per cluster task (default {ClusterRequest.shard_size})")
    bake.add_argument("--worker-python", dest="worker_python",
                      help="the Python with bpy on the cluster's workers (default: this one)")
    bake.add_argument("--cache-only", action="store_true", dest="cache_only",
                      help="bake the views into DIR/cache only (a shard for fuse or a cluster)")
    bake.add_argument("--json", action="store_true", help="machine-readable summary")

    shard = sub.add_parser("bake-request", help="run a bake request file (what bake --cluster's workers run)")
    shard.add_argument("request", help="a BakeRequest as JSON (DIR/shards/NNNN/request.json)")
    shard.add_argument("--json", action="store_true", help="machine-readable summary")

    val = sub.add_parser("validate", help="hold views out, predict them from the twin of the others, report the error")
    val.add_argument("survey", help="survey.toml")
    val.add_argument("--out", required=True, help="output folder: the twin, validation.json, residual pictures")
    pick = val.add_mutually_exclusive_group()
    pick.add_argument("--holdout", type=int, metavar="N", help="hold out N views spread over the flight (default 8)")
    pick.add_argument("--views", metavar="LIST", help="hold out these views: names or 0-based indices, comma-separated")
    val.add_argument("--resolution", type=_resolution, help="texture size in texels, or 'auto' (overrides "
                     "[bake])")
    val.add_argument("--fusion", choices=FUSION_MODES)
    val.add_argument("--device", choices=DEVICES)
    val.add_argument("--engine", choices=ENGINES)
    val.add_argument("--no-cache", action="store_true", dest="no_cache", help="do not read or write DIR/cache")
    val.add_argument("--json", action="store_true", help="machine-readable summary")

    fuse = sub.add_parser("fuse", help="fuse shards (bake --views A:B into several folders) into one result")
    fuse.add_argument("shards", nargs="+", help="output folders of the shard bakes")
    fuse.add_argument("--out", required=True, help="output folder of the fused result")
    fuse.add_argument("--survey", help="survey.toml (default: the one the shards were baked from)")
    fuse.add_argument("--fusion", choices=FUSION_MODES,
                      help="fusion mode (default: the shards' own, or the survey's when the shards differ)")
    fuse.add_argument("--json", action="store_true", help="machine-readable summary")

    report = sub.add_parser("report", help="statistics, anomalies and report files of a baked twin, again")
    report.add_argument("twin", help="folder a bake wrote (holds thermal_twin.blend)")
    report.add_argument("--survey", help="apply this survey's [components] settings first (new thresholds)")
    report.add_argument("--out", help="output folder (default: the twin's folder)")
    report.add_argument("--json", action="store_true", help="machine-readable summary")

    geo = sub.add_parser("georeference", help="the survey's [georeference] fit and residuals, without baking")
    geo.add_argument("survey", help="survey.toml")
    geo.add_argument("--json", action="store_true", help="machine-readable summary")

    seq = sub.add_parser("sequence", help="active thermography: each [[sequence]] mapped onto the twin, processed")
    seq.add_argument("survey", help="survey.toml with [[sequence]] tables")
    seq.add_argument("--out", required=True, help="output folder: <map>.exr, <position>.h5, report.json")
    seq.add_argument("--process", metavar="LIST", help="tsr,ppt,contrast (default: [thermography] process)")
    seq.add_argument("--resolution", type=_resolution, help="texture size in texels, or 'auto' (overrides "
                     "[bake])")
    seq.add_argument("--no-cache", action="store_true", dest="no_cache", help="map every position again")
    seq.add_argument("--json", action="store_true", help="machine-readable summary")

    ortho = sub.add_parser("ortho", help="true orthophoto of a georeferenced twin: a temperature GeoTIFF (COG)")
    ortho.add_argument("twin", help="folder a bake of a survey with [georeference] wrote")
    ortho.add_argument("--gsd", type=float, help="ground sample distance, in the CRS's units (metres; default: the "
                       "views' own, the median pixel footprint on the twin, to two figures)")
    ortho.add_argument("--bounds", metavar="W,S,E,N", help="area in the CRS (default: the twin and "
                       "the views' ground footprints)")
    ortho.add_argument("--out", required=True, help="the GeoTIFF to write (ortho.png, .pgw, .prj and _legend.png "
                                                 "beside it)")
    ortho.add_argument("--force", action="store_true", help="replace the set's files where they are already")
    ortho.add_argument("--json", action="store_true", help="machine-readable summary")

    prof = sub.add_parser("profile", help="every view's reading at a 3D point of a baked twin (mesh or points)")
    prof.add_argument("twin", help="folder a bake wrote")
    prof.add_argument("--at", required=True, metavar="X,Y,Z", help="the point, in the twin's reconstruction frame "
                      "(with --crs: easting, northing, height in the twin's CRS)")
    prof.add_argument("--crs", action="store_true", help="--at is in the CRS of a georeferenced twin")
    prof.add_argument("--radius", type=float, metavar="R", help="point twins: also the fused values within R")
    prof.add_argument("--survey", help="survey.toml (default: the one the twin was baked from)")
    prof.add_argument("--json", action="store_true", help="machine-readable summary")

    export = sub.add_parser("export", help="one deliverable of a baked twin: glb (viewers), ifc (BIM), csv")
    export.add_argument("twin", help="folder a bake wrote")
    export.add_argument("--format", required=True, choices=("glb", "ifc", "csv"))
    export.add_argument("--out", required=True, help="file to write")
    export.add_argument("--force", action="store_true", help="replace FILE if it is already there")
    export.add_argument("--json", action="store_true", help="machine-readable summary")
    return parser


def _joined_number_lists(argv: list) -> list:
    """argparse takes "-0.4,0,1" after --at for an option (only a lone negative number passes as a
    value): such a value is joined to its option ("--at=-0.4,0,1"), as the user meant."""
    out = []
    for arg in argv:
        if out and out[-1] in NUMBER_LISTS and _NUMBER_LIST.fullmatch(arg):
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


# a write that failed for want of room or of permission: with no file named, the run's output is meant
WRITE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG)


def main(argv=None) -> int:
    argv = _joined_number_lists(list(sys.argv[1:] if argv is None else argv))
    verbose = "--verbose" in argv
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help and --version exit through argparse
            return int(exc.code or 0)
        if args.command is None:
            parser.print_help()
            return EXIT_OK
        from .console import quiet

        with quiet(args.verbose):
            return _COMMANDS[args.command](args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Cancelled as exc:
        print(f"cancelled: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:  # a full disk, a file that vanished under us: one line naming the file
        where, during = (f"{exc.filename}: " if exc.filename else ""), ""
        out = getattr(locals().get("args"), "out", None)
        if not exc.filename and out and exc.errno in WRITE_ERRNOS:  # numpy, OpenCV, plyfile name no file
            where, during = f"{out}: ", " (while writing this run's outputs there)"
        print(f"error: {where}{exc.strerror or exc}{during}", file=sys.stderr)
        if verbose:
            traceback.print_exc()
        return EXIT_FAILED
    except Exception as exc:
        if verbose:
            traceback.print_exc()
        print(f"error: failed while running ({type(exc).__name__}: {exc})"
              + ("" if verbose else "; --verbose shows where"), file=sys.stderr)
        return EXIT_FAILED


def _cmd_check(args) -> int:
    from ..survey.check import check_survey
    from .georeference_run import check_georeference

    survey, problems, warnings = check_survey(args.survey)
    if not problems:  # the fit needs a model and images that load
        geo_problems, geo_warnings = check_georeference(survey)
        problems, warnings = problems + geo_problems, warnings + geo_warnings
    summary = {"survey": str(args.survey), "name": getattr(survey, "name", None), "ok": not problems,
               "problems": problems, "warnings": warnings}
    if getattr(args, "json", False):
        _emit(args, summary, "")
    else:
        from .console import console

        for line in [f"error: {p}" for p in problems] + [f"warning: {w}" for w in warnings]:
            console.line(line)
        if not problems:
            _emit(args, summary, f"{args.survey}: ok" + (f" ({len(warnings)} warnings)" if warnings else ""))
    return EXIT_BAD_INPUT if problems else EXIT_OK


def _cmd_info(args) -> int:
    from ..io.colmap import mean_reprojection_error, read_model

    model = read_model(args.colmap)
    summary = {
        "path": str(model.path),
        "format": model.format,
        "layout": model.layout,
        "cameras": {cid: {"model": c.model, "width": c.width, "height": c.height} for cid, c in model.cameras.items()},
        "images": len(model.images),
        "points": len(model.points),
        "mean_reprojection_error_px": mean_reprojection_error(model),
    }
    text = (
        f"{model.path} ({model.format}, {model.layout}): {len(model.cameras)} cameras, {len(model.images)} images, "
        f"{len(model.points)} points, mean reprojection error {summary['mean_reprojection_error_px']:.4f} px"
    )
    _emit(args, summary, text)
    return EXIT_OK


def _cmd_calibrate(args) -> int:

    from ..calibration.geometric import calibrate_camera
    from ..io.thermal_images import EXTENSIONS, read_thermal
    from ..survey.write import write_thermal_camera

    survey = Path(args.survey)
    if not survey.is_file():
        raise InputError("survey file not found", survey)
    try:
        size = tuple(int(v) for v in args.size.lower().split("x"))
        assert len(size) == 2
    except (ValueError, AssertionError):
        raise InputError(f"--size takes COLSxROWS, got {args.size!r}") from None
    folder = Path(args.targets)
    if not folder.is_dir():
        raise InputError("target image folder not found", folder)
    files = [p for p in sorted(folder.iterdir()) if p.suffix.lower() in EXTENSIONS and p.suffix.lower() != ".jpg"]
    images = {p.name: read_thermal(p) for p in files}
    result = calibrate_camera(images, args.model, args.pattern, size, args.spacing)
    cam = result.camera
    summary = {"model": cam.model, "width": cam.width, "height": cam.height, "params": list(cam.params),
               "rms_px": result.rms_px, "per_image_rms_px": result.per_image_rms_px, "rejected": result.rejected,
               "written": bool(args.write)}
    if args.write:
        write_thermal_camera(survey, cam)
    lines = [f"{cam.model} {cam.width}x{cam.height}: " + ", ".join(
        f"{n} {v:.6g}" for n, v in zip(cam.spec.params_info, cam.params)),
        f"RMS {result.rms_px:.3f} px over {len(result.per_image_rms_px)} images"]
    lines += [f"rejected {name}: {why}" for name, why in result.rejected.items()]
    if args.write:
        lines.append(f"wrote [thermal.camera] into {survey}")
    _emit(args, summary, "\n".join(lines))
    return EXIT_OK


def _cmd_reconstruct(args) -> int:
    from ..geo.reconstruct import reconstruct
    from .console import console

    summary = reconstruct(args.images, args.out, args.matcher, args.camera_model, not args.per_image_camera,
                          args.mesh, progress=console.line)
    _emit(args, summary, f"{summary['registered']} of {summary['images']} images registered, {summary['points']} "
                         f"points: {summary['sparse']}" + (f", mesh {summary['mesh']}" if "mesh" in summary else ""))
    return EXIT_OK


def _resolution(text: str):
    """--resolution N, or 'auto' (a texel about one image pixel, [bake] resolution's own choice)."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a number of texels or 'auto', not {text!r}") from None


def _cmd_init(args) -> int:
    from .console import console
    from .init_run import plan_init, write_init

    request = InitRequest(Path(args.images), Path(args.out), optional_path(args.colmap), optional_path(args.mesh),
                          args.matcher, bake=args.bake, force=args.force, surface=args.surface)
    result = write_init(request, plan_init(request, progress=console.line))
    for line in [f"error: {p}" for p in result.problems] + [f"warning: {w}" for w in result.warnings]:
        console.line(line)
    survey_path, out, summary = result.survey, request.out, result.summary()
    if result.problems:
        _emit(args, summary, f"wrote {survey_path}, but check finds problems (above)")
        return EXIT_BAD_INPUT
    if not request.bake:
        _emit(args, summary, "\n".join(result.notes + [f"wrote {survey_path} (checked: ok)", "bake it with:",
                                                         f"  {result.bake_command}"]))
        return EXIT_OK
    from .bake_run import run_bake

    console.line("\n".join(result.notes + [f"wrote {survey_path} (checked: ok); baking into {out / 'twin'}"]))
    summary["twin"] = run_bake(BakeRequest(survey_path, out / "twin"))["out"]
    _emit(args, summary, f"outputs in {summary['twin']}")
    return EXIT_OK


def _overrides(args) -> Overrides:
    """The [bake] flags a command has (None where not given, or where the command has no such flag)."""
    return Overrides(**{name: getattr(args, name, None) for name in Overrides.names()})


def _cmd_bake(args) -> int:
    request = BakeRequest(Path(args.survey), Path(args.out), _overrides(args), views=args.views,
                          use_cache=not args.no_cache, force=args.force, cache_only=args.cache_only)
    if args.cluster is not None:
        if not args.cluster.strip():
            raise InputError("--cluster needs the Dask scheduler's address (tcp://HOST:8786)")
        if args.views or args.no_cache or args.cache_only:
            raise InputError("--cluster shards the views itself and fuses them here (no --views, no --cache-only), "
                             "through the cache (no --no-cache)")
        from .cluster import bake_on_cluster

        size = {} if args.shard_size is None else {"shard_size": args.shard_size}
        report = bake_on_cluster(ClusterRequest(request, args.cluster, worker_python=args.worker_python, **size))
    else:
        for given, flag in ((args.shard_size, "--shard-size"), (args.worker_python, "--worker-python")):
            if given is not None:
                raise InputError(f"{flag} is for --cluster (the views per cluster task, the workers' Python)")
        from .bake_run import run_bake

        report = run_bake(request)
    if report.get("up_to_date"):
        _emit(args, report, f"{report['out']}: up to date (the survey, its inputs, the settings and the code are "
                            "those of its last run): nothing to do; --force bakes it again")
        return EXIT_OK
    if request.cache_only:  # a shard: its views in its cache, no twin
        cache = report.get("cache", {})
        _emit(args, report, f"views {args.views or 'all'} in {cache.get('folder')}: {cache.get('views_baked', 0)} "
                            f"baked, {cache.get('views_from_cache', 0)} there already (fuse makes the twin)")
        return EXIT_OK
    wall = report.get("timings", {}).get("wall_s")
    _emit(args, report, _flat_field_lines(report) + f"outputs in {report['out']}"
          + (f" ({wall:.0f} s)" if wall is not None else ""))
    return EXIT_OK


def _flat_field_lines(report: dict) -> str:
    """The harmonisation's flat-field line (flat_field.flat_field_line) and a newline, or ""."""
    from ..radiometry.flat_field import flat_field_line

    line = flat_field_line(report.get("harmonisation", {}).get("flat_field"))
    return line + "\n" if line else ""


def _cmd_bake_request(args) -> int:
    from .bake_run import run_bake

    path = Path(args.request)
    try:
        request = BakeRequest.from_json(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot be read: {exc.strerror or exc}", path) from None
    except (ValueError, TypeError, KeyError) as exc:
        raise InputError(f"not a bake request ({type(exc).__name__}: {exc})", path) from None
    report = run_bake(request)
    _emit(args, report, f"views {request.views or 'all'} baked into {request.out}")
    return EXIT_OK


PREDICTED = {"smooth": " + predicted offset", "shading": " + predicted offset and shading"}


def _cmd_validate(args) -> int:
    from .validate_run import run_validate

    report = run_validate(ValidateRequest(Path(args.survey), Path(args.out), _overrides(args), args.holdout,
                                          args.views, use_cache=not args.no_cache))
    v = report["validation"]
    lines = [f"{'view':<32} {'pixels':>8} {'mean|e|':>8} {'median':>8} {'RMSE':>8} {'offset':>8}  ({v['units']}, "
             f"twin of the other views{PREDICTED.get(v['harmonise'], '')})"]
    for row in v["per_view"] + [{"view": "pooled", **v["pooled"]}]:
        f = row["predicted"]
        lines.append(f"{row['view']:<32} {f.get('pixels', 0):>8} " + " ".join(
            f"{f.get(k, float('nan')):>8.2f}" for k in ("mean_abs", "median_abs", "rmse", "offset")))
    pooled = v["pooled"]
    lines.append(f"own offset removed: mean |e| {pooled['own_offset_removed'].get('mean_abs', float('nan')):.2f}; "
                 f"views in the bake: mean |e| {pooled['in_bake'].get('mean_abs', float('nan')):.2f}")
    lines.append(_flat_field_lines(report) + f"outputs in {report['out']}")
    _emit(args, report, "\n".join(lines))
    return EXIT_OK


def _cmd_georeference(args) -> int:
    import math

    from .georeference_run import run_georeference

    r = run_georeference(GeoreferenceRequest(Path(args.survey)))
    rot = r["rotation"]
    yaw = math.degrees(math.atan2(rot[1][0], rot[0][0]))
    lines = [f"{r['crs_name']} ({r['crs']}); from {', '.join(r['sources'])}",
             f"scale {r['scale']:.6f}, rotation about up {yaw:.3f} deg, translation "
             + ", ".join(f"{v:.3f}" for v in r["translation"]),
             "local offset (float32 consumers subtract it): " + ", ".join(f"{v:.0f}" for v in r["local_offset"])]
    for title, rows in (("control", r["residuals"]), ("check", r["check_errors"])):
        for name, e in rows.items():
            loo = f"  left out {e['loo_error_m']:.3f} m" if "loo_error_m" in e else ""
            lines.append(f"  {title:<7} {name:<24} dE {e['east_m']:+.3f}  dN {e['north_m']:+.3f}  dH {e['up_m']:+.3f}"
                         f"  |e| {e['error_m']:.3f} m{loo}")
    for o in r["outliers"]:
        lines.append(f"  outlier {o['name']:<24} |e| {o['error_m']:.3f} m against the fit of the others (left out)")
    if r["rms_m"] is not None:
        lines.append(f"RMS {r['rms_m']:.3f} m over the control points"
                     + (f"; check points RMS {r['check_rms_m']:.3f} m" if r["check_rms_m"] is not None else ""))
    if r.get("precision"):
        p = r["precision"]
        lines.append(f"the points' layout fixes the rotation to +-{p['rotation_deg']:.3f} deg and the scale to "
                     f"+-{p['scale_ppm']:.0f} ppm (1 sigma); blunders judged in {p['judged_on']}")
    lag = r.get("gps_along_track")
    if lag:
        lines.append(f"GPS {lag['offset_m']:+.2f} m along the flight direction (shutter-to-fix latency or lever arm), "
                     f"estimated from {lag['cameras']} cameras; RMS without it {lag['rms_without_m']:.3f} m")
    for w in r.get("warnings", []):
        lines.append(f"warning: {w}")
    _emit(args, r, "\n".join(lines))
    return EXIT_OK


def _cmd_sequence(args) -> int:
    from .sequence_run import run_sequence

    process = tuple(p.strip() for p in args.process.split(",")) if args.process else None
    r = run_sequence(SequenceRequest(Path(args.survey), Path(args.out), process, args.resolution,
                                     use_cache=not args.no_cache))
    lines = [f"{p['name']}: {p['frames']} frames, {p['seen_texels']} texels"
             + (" (from the cache)" if p["cached"] else f", mapped in {p['map_s']:.1f} s") for p in r["positions"]]
    for name, found in r["defects"].items():
        lines.append(f"{name}: {len(found)} defect(s)" + "".join(
            f"\n  at {', '.join(f'{c:.3f}' for c in d['centroid'])}, {d['area_m2'] * 1e4:.1f} cm2, z {d['peak_z']:+.1f}"
            + (f", TSR peak {d['tsr_d2_time_s']:.2f} s" if "tsr_d2_time_s" in d else "") for d in found))
    lines.append(f"outputs in {r['out']}")
    _emit(args, r, "\n".join(lines))
    return EXIT_OK


def _cmd_ortho(args) -> int:
    from .ortho_run import run_ortho

    r = run_ortho(OrthoRequest(Path(args.twin), Path(args.out), args.gsd, args.bounds, force=args.force))
    w, s, e, n = r["bounds"]
    _emit(args, r, f"{r['width']} x {r['height']} pixels at {r['gsd']:g} in {r['crs']}, {100 * r['coverage']:.1f} % "
                   f"with a temperature ({r['value_range'][0]:.2f} to {r['value_range'][1]:.2f} {r['units']}; "
                   f"{r['twin_pixels']:,} from the twin, {r['view_pixels']:,} from the views where it has no texel)\n"
                   f"bounds W {w:.2f} S {s:.2f} E {e:.2f} N {n:.2f}\nwrote {r['out']} and "
                   + ", ".join(r["files"][1:]))
    return EXIT_OK


def _cmd_profile(args) -> int:
    from .profile_run import run_profile

    r = run_profile(ProfileRequest(Path(args.twin), args.at, args.crs, args.radius, optional_path(args.survey)))
    u = r["units"]
    lines = [f"point {', '.join(f'{c:.3f}' for c in r['point'])} reconstruction frame ({r['target']} twin, "
             f"{r['distance']:.3f} from --at)"]
    if "point_crs" in r:
        lines.append(f"      {', '.join(f'{c:.3f}' for c in r['point_crs'])} in {r['crs']} (E, N, H, metres)")
    around = r.get("around")
    if around:
        stats = (f": mean {around['mean']:.2f}, min {around['min']:.2f}, max {around['max']:.2f}"
                 if around.get("fused_points") else "")
        lines.append(f"within {around['radius']:g}: {around['points']} points, {around['fused_points']} fused{stats}")
    for e in r["entries"]:
        reading = f"{e['value']:10.2f} {u}" if e["value"] is not None else f"{'-':>10}   "
        inc = f"{e['incidence_deg']:5.1f} deg" if e["incidence_deg"] is not None else ""
        lines.append(f"  {e['view']:<28} {reading} {inc:>9}  {e['reason'] or 'used'}")
    median = f"median {r['median']:.2f} {u}" if r["median"] is not None else "no view reads this point"
    lines.append(f"{r['views_used']} of {len(r['entries'])} views used; {median}")
    _emit(args, r, "\n".join(lines))
    return EXIT_OK


def _cmd_fuse(args) -> int:
    from .bake_run import run_fuse

    report = run_fuse(FuseRequest(tuple(Path(s) for s in args.shards), Path(args.out), optional_path(args.survey),
                                  args.fusion))
    _emit(args, report, f"fused {len(report['views']['used'])} views into {report['out']}")
    return EXIT_OK


def _cmd_report(args) -> int:
    from .twin_commands import run_report

    report = run_report(ReportRequest(Path(args.twin), optional_path(args.survey), optional_path(args.out)))
    _emit(args, report, f"report in {report['out']}: {len(report['components'])} components, "
                        f"{len(report['anomalies'])} anomalies")
    return EXIT_OK


def _cmd_export(args) -> int:
    from .twin_commands import run_export

    summary = run_export(ExportRequest(Path(args.twin), args.format, Path(args.out), force=args.force))
    _emit(args, summary, f"wrote {summary['out']}")
    return EXIT_OK


def _emit(args, data: dict, text: str):
    from .console import console

    if getattr(args, "json", False):
        import json

        print(json.dumps(data, indent=2, default=str), file=console.out, flush=True)
    elif text:
        print(text, file=console.out, flush=True)


_COMMANDS = {"init": _cmd_init, "check": _cmd_check, "info": _cmd_info, "calibrate": _cmd_calibrate, "bake": _cmd_bake,
             "bake-request": _cmd_bake_request,
             "reconstruct": _cmd_reconstruct,
             "validate": _cmd_validate, "profile": _cmd_profile, "georeference": _cmd_georeference,
             "ortho": _cmd_ortho, "sequence": _cmd_sequence,
             "fuse": _cmd_fuse, "report": _cmd_report,
             "export": _cmd_export}


# --- `blender -b -c thermal ...`: registered by the extension's register() ------------------------

_blender_command = {"handle": None}


def register_blender_command():
    import bpy

    if _blender_command["handle"] is None and hasattr(bpy.utils, "register_cli_command"):
        _blender_command["handle"] = bpy.utils.register_cli_command("thermal", blender_command)


def unregister_blender_command():
    import bpy

    if _blender_command["handle"] is not None:
        bpy.utils.unregister_cli_command(_blender_command["handle"])
        _blender_command["handle"] = None


def blender_command_registered() -> bool:
    return _blender_command["handle"] is not None


def blender_command(argv) -> int:
    """What `blender -b -c thermal ARGS` runs."""
    return main(list(argv))
