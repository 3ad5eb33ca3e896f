"""Whether a twin folder already holds the result of this very run, so a rerun can stop at once.

A run is named by a key over everything its outputs depend on: the survey file's text, the bake
settings after the command line's overrides, the content of every input file the survey names
(mesh, COLMAP model, thermal and RGB images, probes, IFC, point cloud, GCPs, ... : any path in the
parsed survey, folders file by file), and the code (this package's sources and the Blender
version). report.json keeps the key; a rerun whose key matches, into a folder whose files are all
there with the size and digest its outputs manifest recorded (a cut, edited or missing output is
baked again), reports the folder as up to date without importing Blender. Content, not
modification times: a copied or touched file is the same input, an edited one is not.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from ..io.outputs import INCOMPLETE, OUTPUTS_MANIFEST, drop_leftover_stages, intact_outputs

FORMAT = "thermal-twin-run-1"
_PACKAGE = Path(__file__).resolve().parents[2]  # the extension: thermal_addon/, __init__.py, manifest
_code: str | None = None


def _paths(value, out: set):
    if isinstance(value, Path):
        out.add(value)
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            _paths(getattr(value, f.name), out)
    elif isinstance(value, dict):
        for v in value.values():
            _paths(v, out)
    elif isinstance(value, (list, tuple)):
        for v in value:
            _paths(v, out)


def _files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if path.is_dir():
        return sorted(p for p in path.rglob("*") if p.is_file() and not any(part.startswith(".")
                                                                           for part in p.relative_to(path).parts))
    return []


def _digest(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()  # the standard library's streamed digest


def code_fingerprint() -> str:
    """The extension's Python sources and manifest, and the Blender that runs them."""
    global _code
    if _code is None:
        import importlib.metadata
        import sys

        h = hashlib.sha256()
        for p in sorted(_PACKAGE.glob("thermal_addon/**/*.py")) + [_PACKAGE / "__init__.py",
                                                                   _PACKAGE / "blender_manifest.toml"]:
            if p.is_file():
                h.update(p.relative_to(_PACKAGE).as_posix().encode() + b"\0" + p.read_bytes())
        if "bpy" in sys.modules:  # inside Blender, or bpy already loaded
            h.update(sys.modules["bpy"].app.version_string.encode())
        else:
            try:
                h.update(importlib.metadata.version("bpy").encode())
            except importlib.metadata.PackageNotFoundError:
                pass
        _code = h.hexdigest()
    return _code


def input_paths(survey) -> list[Path]:
    """Every file or folder a survey names, and the survey file itself: what a run reads."""
    paths: set[Path] = {survey.path}
    _paths(survey, paths)
    return sorted(Path(p) for p in paths)


def run_key(survey, settings: dict, out: Path) -> str:
    """The key of baking `survey` with `settings` (JSON-able) into `out`. Files inside `out` (the
    view cache, the last run's outputs) are not inputs."""
    out = Path(out).resolve()
    files = sorted({f.resolve() for p in input_paths(survey) for f in _files(p)})
    h = hashlib.sha256(FORMAT.encode())
    h.update(code_fingerprint().encode())
    h.update(json.dumps({"bake": dataclasses.asdict(survey.bake), "settings": settings}, sort_keys=True,
                        default=str).encode())
    for f in files:
        if out == f or out in f.parents:
            continue
        h.update(f"{f}\0{f.stat().st_size}\0{_digest(f)}\n".encode())
    return h.hexdigest()


def up_to_date(out: Path, key: str) -> dict | None:
    """The folder's report when its last run had this key and all its files are there as written;
    then the staging folders of runs killed in it since are dropped too (the caller holds the
    folder: run_bake, bake_on_cluster), as a run that bakes drops them."""
    out = Path(out)
    try:
        report = json.loads((out / "report.json").read_text())
    except (OSError, ValueError):
        return None
    if report.get("run_key") != key or (out / INCOMPLETE).exists():
        return None
    try:
        files = json.loads((out / OUTPUTS_MANIFEST).read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if "report.json" not in files or not intact_outputs(out):  # every file that run swapped in, as it was written
        return None
    drop_leftover_stages(out)
    return report
