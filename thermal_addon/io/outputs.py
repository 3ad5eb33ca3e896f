"""Output files, written atomically (a temporary file in the same folder, then os.replace).

Textures on disk are in the usual top-down order, so UV (0, 0) is the bottom-left corner of the
picture as displayed; arrays from Blender (row 0 at the bottom) are flipped here and only here.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..base.errors import InputError
from .colormaps import DEFAULT, false_colour

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")


@contextmanager
def atomic_path(path: Path):
    """Yields a temporary path beside `path`, in a private folder of its own (so the file does not
    exist yet: writers that back up an existing file make no backup, and it is created with the
    process's usual permissions); on success it replaces `path`, on failure nothing is left."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        tmp = folder / path.name
        yield tmp
        os.replace(tmp, path)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def check_file_targets(paths):
    """Each file a run is to write can take a file: none is a folder (an InputError naming it)."""
    for path in map(Path, paths):
        if path.is_dir() and not path.is_symlink():
            raise InputError("is a folder, where this run writes a file: move it or give another --out", path)


@contextmanager
def staged_files(paths):
    """A set of files in one folder written all or nothing: yields {path: where to write it}, all in
    one private staging folder beside them; when the block ends without error they replace their
    targets together. If any rename of that swap fails, those already renamed go back and the
    previous files return: the folder holds the whole previous set or the whole new one."""
    paths = [Path(p) for p in paths]
    if len({p.parent.resolve() for p in paths}) != 1:
        raise ValueError("staged_files writes into one folder")
    check_file_targets(paths)
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".staging.", dir=paths[0].parent))
    try:
        yield {p: stage / p.name for p in paths}
        _swap_files(stage, paths)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _swap_files(stage: Path, paths: list[Path]):
    previous = stage / ".previous"
    previous.mkdir()
    moved, placed = [], []
    try:
        check_file_targets(paths)  # again: a folder may have appeared while the files were made
        for p in paths:
            if p.exists() or p.is_symlink():
                os.replace(p, previous / p.name)
                moved.append(p)
        for p in paths:
            os.replace(stage / p.name, p)
            placed.append(p)
    except BaseException:
        for p in placed:
            os.replace(p, stage / p.name)
        for p in moved:
            os.replace(previous / p.name, p)
        raise


def write_exr(path: Path, blender_rows: np.ndarray):
    """A float32 single-channel EXR from an array in Blender row order."""
    import cv2

    data = np.ascontiguousarray(np.asarray(blender_rows, np.float32)[::-1])
    with atomic_path(path) as tmp:
        ok = cv2.imwrite(str(tmp), data, [cv2.IMWRITE_EXR_TYPE, cv2.IMWRITE_EXR_TYPE_FLOAT,
                                          cv2.IMWRITE_EXR_COMPRESSION, cv2.IMWRITE_EXR_COMPRESSION_ZIP])
        if not ok:
            raise OSError(f"could not write {path}")


def read_exr(path: Path) -> np.ndarray:
    """An EXR written by write_exr, back in Blender row order."""
    import cv2

    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if data is None:
        raise OSError(f"could not read {path}")
    return data[::-1]


def write_json(path: Path, data: dict):
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=_jsonable) + "\n")


def png_bytes(image_bgr: np.ndarray) -> bytes:
    """A uint8 BGR (or grey) image encoded as PNG, in memory. zlib's level 3 with PNG's row
    filters: OpenCV's default without a level (run-length coding) made a false-colour texture
    14 times larger in the same time."""
    import cv2

    ok, data = cv2.imencode(".png", image_bgr, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise OSError("could not encode an image as PNG")
    return data.tobytes()


def write_png(path: Path, image_bgr: np.ndarray):
    import cv2

    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), image_bgr):
            raise OSError(f"could not write {path}")


def _jsonable(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def add_legend(image_rgb: np.ndarray, vmin: float, vmax: float, unit: str = "C", cmap: str = DEFAULT,
               note: str | None = None) -> np.ndarray:
    """A colour bar with five labelled ticks on the right of a float sRGB image; returns BGR uint8.
    note: a line under the bar saying what its range is (e.g. "2-98 %": percentiles, so values
    beyond the ends exist and are drawn in the end colours)."""
    import cv2

    h, w = image_rgb.shape[:2]
    bar_w, pad = 28, 70
    below = 22 if note else 0
    canvas = np.full((h + below, w + bar_w + pad + 20, 3), 1.0)
    canvas[:h, :w] = image_rgb
    ramp = np.linspace(vmax, vmin, h - 40)[:, None].repeat(bar_w, 1)
    canvas[20:h - 20, w + 10:w + 10 + bar_w] = false_colour(ramp, vmin, vmax, cmap)
    out = np.rint(np.clip(canvas, 0, 1) * 255).astype(np.uint8)[..., ::-1].copy()
    for k in range(5):
        value = vmax - k * (vmax - vmin) / 4
        y = 20 + int(k * (h - 41) / 4)
        cv2.putText(out, f"{value:.1f} {unit}", (w + 14 + bar_w, y + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                    cv2.LINE_AA)
    if note:
        cv2.putText(out, note, (w + 10, h + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def display_range(values: np.ndarray) -> tuple[float, float]:
    """2nd to 98th percentile of the finite values: the default false-colour range."""
    finite = values[np.isfinite(values)]
    if not finite.size:
        return 0.0, 1.0
    lo, hi = np.percentile(finite, [2, 98])
    return float(lo), float(hi if hi > lo else lo + 1.0)


# --- an output folder holds one run's files ------------------------------------------------------

INCOMPLETE = "INCOMPLETE"  # present only while a run swaps its files in; says which run and what
OUTPUTS_MANIFEST = ".thermal_outputs.json"  # the files the last run wrote (the next run replaces those)
LOCK = ".thermal_lock"  # held (flock) by the run writing into the folder; says which run that is
_held: dict[str, int] = {}  # folders this process holds, and how deep (a fuse's bake is inside its own lock)
_made: set[str] = set()  # of those, the ones made for the run (they did not exist before it)


def check_output_folder(out: Path, inputs=()):
    """The output folder is a folder that takes files, or can be made where a folder takes files,
    and holds none of `inputs` (the run's input files and folders); else an InputError naming it.
    Nothing is made here: a run that fails later leaves no folder."""
    out = Path(out)
    refuse_holding_inputs(out, inputs)
    marker = out / INCOMPLETE
    if marker.is_file() and not _is_marker(marker):  # an ordinary name: the user's file, which a swap would delete
        raise InputError(f"holds {INCOMPLETE}, which no run of ours wrote (a run marks its swap with a file of that "
                         "name): move it, or give another --out", marker)
    probe = out
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        raise InputError("the output folder is a file" if probe == out else
                         f"the output folder cannot be made: {probe} is a file", out)
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise InputError(f"the output folder cannot be written ({exc.strerror or exc})", out) from None


def _is_marker(path: Path) -> bool:
    """Whether `path` is a swap's INCOMPLETE marker (write_json of its files and pid)."""
    try:
        return isinstance(json.loads(path.read_text()).get("files"), list)
    except (OSError, ValueError, AttributeError, UnicodeDecodeError):
        return False


def refuse_holding_inputs(out: Path, inputs):
    """A run replaces the files it finds in its output folder (the last run's, by name): a folder
    that is, or holds at any depth, one of the run's inputs would lose the user's files (a mesh.ply,
    a mesh.obj, the thermal images), so it is refused, naming the folder and the input."""
    where = Path(out).resolve()
    for given in inputs:
        path = Path(given).resolve()
        if path == where or where in path.parents:
            what = "is" if path == where else "holds"
            raise InputError(f"the output folder {what} {path}, an input of this run: a run replaces the files in its "
                             "output folder, so give it a folder of its own (e.g. a new folder beside the survey)",
                             out)


def require_complete(folder: Path):
    """Readers of a twin refuse a folder whose last run was interrupted while swapping files in."""
    if (Path(folder) / INCOMPLETE).exists():
        raise InputError(f"the last run into this folder was interrupted ({INCOMPLETE} is there): run it again",
                         folder)


@contextmanager
def staged_outputs(out: Path, replaces=(), whole_run: bool = True):
    """Yields a private folder inside `out` for a run's files; when the block ends without error
    they replace the previous run's files (those its manifest lists) in `out`, else they are
    dropped and `out` is untouched. `replaces`: the names the run may write, refused now, before it
    writes anything, where `out` holds a file of that name that no run of ours wrote (refuse_unlisted).
    whole_run=False (a run that rewrites some of a twin's files, like `report`) swaps
    its files in and leaves the others. The swap itself is a few renames under an INCOMPLETE marker:
    a run killed then leaves the marker, and readers refuse the folder until a run completes."""
    out = Path(out)
    refuse_unlisted(out, files=replaces)
    with _private_stage(out) as stage:
        yield stage
        _swap_in(stage, out, whole_run)


@contextmanager
def run_stage(out: Path, folders=()):
    """A private folder inside `out` for what a run makes before its outputs are staged (the
    projector images of its scene build, which a bake reads from there): removed when the run
    ends, whatever is left in it; the outputs' stage moves in what the run keeps. `folders`: the
    output folders the run will swap in, refused now, before any work, if `out` holds a folder of
    that name that no run of ours wrote (the swap would replace it)."""
    out = Path(out)
    refuse_unlisted(out, folders=folders)  # (the folder itself is checked by _private_stage)
    with _private_stage(out) as stage:
        yield stage


def refuse_unlisted(out: Path, files=(), folders=()):
    """An InputError naming the first of `files` and `folders` (names a run writes) that `out`
    holds although no earlier run of ours wrote it (no outputs manifest lists it): the run would
    replace a user's file. Called before any work where the names are known (the scene build's
    stage), and again by the swap itself for every name the run made."""
    out = Path(out)
    ours = set(_previous_outputs(out))
    for names, kind in ((folders, "a folder"), (files, "a file")):
        for name in names:
            if (out / name).exists() and name not in ours:
                raise InputError(f"holds {name}, which no earlier run wrote, and this run writes {kind} of that "
                                 "name: move it, or give another --out", out / name)


_live: set[str] = set()  # this process's staging folders still in use (not a killed run's leftovers)


@contextmanager
def _private_stage(out: Path):
    check_output_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    drop_leftover_stages(out)
    stage = Path(tempfile.mkdtemp(prefix=".staging.", dir=out))
    _live.add(str(stage))
    try:
        yield stage
    finally:
        _live.discard(str(stage))
        shutil.rmtree(stage, ignore_errors=True)


def drop_leftover_stages(out: Path):
    """The staging folders of runs killed before their swap (never part of the outputs) removed;
    called by a run holding the folder (output_lock), also one that finds its twin up to date."""
    for leftover in Path(out).glob(".staging.*"):
        if str(leftover) not in _live:
            shutil.rmtree(leftover, ignore_errors=True)


def written_files(folder: Path) -> list[Path]:
    """The files and folders the last run swapped into `folder` (its outputs manifest)."""
    return [Path(folder) / name for name in _previous_outputs(Path(folder))]


def refuse_replacing(paths, force: bool, keep=()):
    """Files a command writes where the user names them (export's FILE, ortho's set of five): one
    that is, or lies inside, one of `keep` (a twin's own files, its survey's inputs) is refused
    whatever --force says; one that exists is replaced only with force. An InputError naming it."""
    keep = [Path(k).resolve() for k in keep]
    for path in map(Path, paths):
        where = path.resolve()
        for k in keep:
            if where == k or k in where.parents:
                raise InputError(f"is {'' if where == k else 'inside '}{k}, a file of the twin or an input of its "
                                 "survey: give another --out", path)
    for path in map(Path, paths):
        if path.is_dir():
            raise InputError("is a folder: --out names the file to write", path)
    if not force:
        for path in map(Path, paths):
            if path.exists():
                raise InputError("is there already: --force replaces it, or give another --out", path)


def _swap_in(stage: Path, out: Path, whole_run: bool):
    """The stage's files and folders (a folder is one output, replaced whole) into `out`: only
    what an earlier run of ours wrote is replaced or removed, never a user's file or folder."""
    new = sorted(p.name for p in stage.iterdir())
    previous = _previous_outputs(out)
    recorded = _previous_digests(out)
    for name in new:
        target = out / name
        if not target.is_dir() or target.is_symlink():
            continue
        if not ((stage / name).is_dir() and name in previous):
            raise InputError("is a folder, where this run writes its output of that name: move it or give another "
                             "--out", target)
        # an earlier run's folder is replaced whole: only if it holds nothing but what that run wrote
        theirs = set(recorded.get(name, {}).get("files", {}))
        extra = sorted(rel for rel in (f.relative_to(target).as_posix() for f in target.rglob("*") if f.is_file())
                       if rel not in theirs)
        if extra:
            raise InputError(f"holds {extra[0]}, which no earlier run wrote, and this run replaces the folder "
                             "whole: move it, or give another --out", target)
    refuse_unlisted(out, files=new)
    old = previous if whole_run else []
    # each file's size and digest, so a rerun can tell a damaged or replaced output from the one written
    digests = {} if whole_run else dict(recorded)
    digests.update({name: output_record(stage / name) for name in new})
    write_json(out / INCOMPLETE, {"files": new, "pid": os.getpid()})
    retired = stage / ".retired"  # the previous run's folders, removed with the stage
    retired.mkdir()
    for name in sorted(set(old) - set(new)):
        _retire(out / name, retired)
    for name in new:
        if (stage / name).is_dir():
            _retire(out / name, retired)
        os.replace(stage / name, out / name)
    files = new if whole_run else sorted(set(previous) | set(new))
    write_json(out / OUTPUTS_MANIFEST, {"files": files, "digests": {n: digests[n] for n in files if n in digests}})
    (out / INCOMPLETE).unlink()


def _retire(path: Path, retired: Path):
    """An output of the previous run out of the way: a file deleted, a folder moved into `retired`."""
    if path.is_dir() and not path.is_symlink():
        os.replace(path, retired / path.name)
    else:
        path.unlink(missing_ok=True)


def output_record(path: Path) -> dict:
    """A file's record (file_record), or a folder's: the record of each file in it, by relative path."""
    path = Path(path)
    if not path.is_dir():
        return file_record(path)
    return {"files": {f.relative_to(path).as_posix(): file_record(f) for f in sorted(path.rglob("*")) if f.is_file()}}


def file_record(path: Path) -> dict:
    """A file's size and SHA-256, as the outputs manifest keeps them."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return {"size": Path(path).stat().st_size, "sha256": h.hexdigest()}


def intact_outputs(out: Path) -> bool:
    """Every file the last run swapped into `out` is there with the size and digest it was written
    with (a manifest without digests, from an older version, cannot say so: not intact)."""
    out = Path(out)
    try:
        manifest = json.loads((out / OUTPUTS_MANIFEST).read_text())
        files, digests = manifest["files"], manifest["digests"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    if (out / INCOMPLETE).exists() or not isinstance(files, list) or not isinstance(digests, dict):
        return False
    for name in files:
        want = digests.get(name)
        if not isinstance(want, dict) or not _intact(out / str(name), want):
            return False
    return True


def _intact(path: Path, want: dict) -> bool:
    if isinstance(want.get("files"), dict):  # a folder: each of its files as written
        return path.is_dir() and all(isinstance(w, dict) and _intact(path / rel, w) for rel, w in want["files"].items())
    if not path.is_file() or path.stat().st_size != want.get("size"):
        return False  # the size first: a cut file is found without reading it
    return file_record(path)["sha256"] == want.get("sha256")


def _previous_digests(out: Path) -> dict:
    try:
        digests = json.loads((out / OUTPUTS_MANIFEST).read_text()).get("digests", {})
    except (OSError, ValueError, AttributeError):
        return {}
    return digests if isinstance(digests, dict) else {}


def _previous_outputs(out: Path) -> list[str]:
    """What the last run wrote: its manifest, or (an interrupted swap) the marker's list too."""
    names = set()
    for meta in (out / OUTPUTS_MANIFEST, out / INCOMPLETE):
        try:
            names.update(json.loads(meta.read_text()).get("files", []))
        except (OSError, ValueError, AttributeError):
            continue
    return sorted(n for n in names if "/" not in n and n not in (OUTPUTS_MANIFEST, INCOMPLETE))


# --- one run at a time in a folder ---------------------------------------------------------------


class FolderBusy(InputError):
    """Another run is writing into the output folder."""


@contextmanager
def output_lock(out: Path):
    """Holds the output folder for this run: a second run into it (another process, here or on a
    machine sharing the storage) is refused at once, naming the folder and the run holding it,
    rather than waiting: a bake can hold a folder for hours, and two runs into one folder are a
    mistake to fix, not a queue. The lock is an flock on out/.thermal_lock (released by the system
    when its process dies, so a killed run never blocks the next); the file says which run holds
    it and goes when the run ends. A folder this made for a run that failed is removed again."""
    out = Path(out)
    key = str(out.resolve())
    if _held.get(key):
        _held[key] += 1
        try:
            yield
        finally:
            _held[key] -= 1
        return
    check_output_folder(out)
    made = [p for p in (out, *out.parents) if not p.exists()]  # from the folder up to the first that exists
    out.mkdir(parents=True, exist_ok=True)
    fd = _lock_file(out)
    _held[key] = 1
    if made:
        _made.add(key)
    try:
        yield
    finally:
        del _held[key]
        _made.discard(key)
        try:
            (out / LOCK).unlink(missing_ok=True)  # while still holding it: no run can have it under that name
        except OSError:
            pass  # Windows keeps an open file: it stays, unlocked, as a killed run's does
        finally:
            os.close(fd)
        for folder in made:  # only those the run left empty
            try:
                folder.rmdir()
            except OSError:
                break


def made_for_this_run(out: Path) -> bool:
    """The held output folder did not exist before this run (its lock made it)."""
    return str(Path(out).resolve()) in _made


def _lock_file(out: Path) -> int:
    """An open descriptor of out/LOCK, locked by this process; FolderBusy when another run has it."""
    path = out / LOCK
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        if not _try_lock(fd):
            holder = _holder(fd)
            os.close(fd)
            raise FolderBusy(f"another run is writing into this folder ({holder}): wait for it to end, or give "
                             "this run a folder of its own", out)
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:  # else the run before removed the file between our open and our lock: take the new one
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, json.dumps({"pid": os.getpid(), "command": " ".join(sys.argv[1:])[:500] or sys.argv[0],
                             "started": time.strftime("%Y-%m-%d %H:%M:%S %Z")}).encode())
    return fd


def _try_lock(fd: int) -> bool:
    try:
        import fcntl
    except ImportError:  # Windows: a byte-range lock on the file's first byte
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
            return True
        except OSError:
            return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False


def _holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
        return f"pid {info['pid']}, started {info['started']}: {info['command']}"
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return "a run that has not said which yet"


def holds_output(folder_of):
    """Decorator: the run holds its output folder (folder_of(*args, **kwargs)) while it runs."""
    def decorate(run):
        @functools.wraps(run)
        def locked(*args, **kwargs):
            with output_lock(Path(folder_of(*args, **kwargs))):
                return run(*args, **kwargs)
        return locked
    return decorate
