"""Per-view bake results on disk: resumable bakes, shards, and fusing shards bit for bit.

Each baked view's decoded samples (texel indices, values, weights, incidence cosines, the seen
mask, its record) go to DIR/cache/<key>.npz, written atomically. The key hashes everything the
samples depend on: the view (thermal image bytes, camera model, pose) and the bake (mesh file
bytes, resolution, incidence limit, edge margins, lookup, no-data, units, cache format). A run
that finds a view's key skips its Cycles bake and adds the stored arrays, in the same view order,
to the same accumulators: a resumed run, or `fuse` over shards baked on several machines, gives
the very floats of one uninterrupted run.

Every entry carries a SHA-256 of its arrays, checked on read: an entry that is truncated, damaged
or altered is named (a warning), dropped and its view baked again, never used.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..base.errors import InputError

FORMAT = 2  # 2: entries carry a checksum of their arrays
MANIFEST = "manifest.json"


def file_digest(path: Path, _memo={}) -> str:  # noqa: B006 - a per-process memo of file hashes
    path = Path(path)
    stat = path.stat()
    memo_key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if memo_key not in _memo:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        _memo[memo_key] = h.hexdigest()
    return _memo[memo_key]


def bake_key(survey, mesh_digest: str) -> str:
    """What every view's samples of this survey depend on, besides the view itself (components
    count: their edges set sample weights)."""
    b = survey.bake
    parts = {"format": FORMAT, "mesh": mesh_digest, "resolution": b.resolution, "max_incidence": b.max_incidence_deg,
             "edge_margin_px": b.edge_margin_px, "component_edge_px": b.component_edge_px, "lookup": b.lookup,
             "engine": b.engine,
             "nodata": survey.nodata, "values": survey.values, "format_in": survey.format,
             "components": survey.component_source, "ifc": file_digest(survey.ifc) if survey.ifc else None}
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def view_key(base: str, view) -> str:
    cam = view.camera
    parts = [base, view.name, file_digest(view.image_path), cam.model, cam.width, cam.height, list(cam.params),
             np.asarray(view.thermal_from_world.matrix(), np.float64).round(12).tolist()]
    return hashlib.sha256(json.dumps(parts, default=str).encode()).hexdigest()[:32]


class ViewCache:
    """DIR/cache of one bake configuration (base key)."""

    def __init__(self, folder, base: str, survey_path=None, settings=None):
        self.folder = Path(folder)
        self.base = base
        self.survey_path = str(survey_path) if survey_path else None
        self.settings = settings or {}  # the bake flags of this run, so that `fuse` can repeat them
        self.hits = 0
        self.stored = 0
        self.damaged: list[dict] = []  # entries found damaged and dropped (their views baked again)
        self.warn = None  # callable(message) to tell the user at once; the summary keeps them too

    def summary(self) -> dict:
        return {"folder": str(self.folder), "views_from_cache": self.hits, "views_baked": self.stored,
                "damaged": self.damaged}

    def _drop(self, path: Path, reason: str):
        path.unlink(missing_ok=True)
        self.damaged.append({"file": str(path), "reason": reason})
        if self.warn is not None:
            self.warn(f"{path}: damaged cache entry ({reason}); dropped, its view is baked again")

    def prepare(self, covered: np.ndarray):
        """Make the folder, drop leftovers of killed writers, record the manifest (checked: a cache
        of another texel layout is an error, never silently mixed in)."""
        self._check_folder()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"the view cache folder cannot be made ({exc.strerror or exc})", self.folder) from None
        for leftover in self.folder.glob(".*.tmp*"):
            leftover.unlink(missing_ok=True)
        layout = hashlib.sha256(np.ascontiguousarray(covered, np.int64).tobytes()).hexdigest()
        manifest = self.folder / MANIFEST
        old = _read_manifest(manifest) if manifest.exists() else {}
        if old is None:  # unreadable: nothing in the folder can be checked against this bake
            for entry in self.folder.glob("*.npz"):
                self._drop(entry, f"{MANIFEST} of the cache is damaged")
            old = {}
        if old:
            if old.get("base") == self.base and old.get("layout") not in (None, layout):
                raise InputError("the cached views were baked on another texel layout (delete the cache)", manifest)
        _write_atomic(manifest, json.dumps({"base": self.base, "layout": layout, "survey": self.survey_path,
                                            "settings": self.settings, "format": FORMAT}, indent=2).encode())

    def _check_folder(self):
        if self.folder.exists() and not self.folder.is_dir():
            raise InputError("the view cache folder is a file (remove it, or bake with --no-cache)", self.folder)

    def path(self, view) -> Path:
        return self.folder / f"{view_key(self.base, view)}.npz"

    def load(self, view, n_covered: int):
        """(record dict, seen, idx, value, weight, cos) or None."""
        path = self.path(view)
        if not path.exists():
            return None
        if not path.is_file():
            raise InputError("a view cache entry is not a file (remove it)", path)
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {name: z[name] for name in _ARRAYS}
                stored = bytes(z["checksum"]).decode("ascii")
            if stored != _checksum(arrays):
                raise ValueError("its checksum does not match its content")
            record = json.loads(bytes(arrays["record"]).decode())
            seen = np.unpackbits(arrays["seen"], count=n_covered).astype(bool)
            idx = arrays["idx"]
            lengths = {len(arrays[k]) for k in ("idx", "value", "weight", "cos")}
            if len(lengths) != 1 or (idx.size and (idx.min() < 0 or idx.max() >= n_covered)):
                raise ValueError("its arrays do not fit this bake's texels")
        except Exception as exc:  # a damaged zip, array or record raises anything from EOFError to KeyError
            self._drop(path, f"{type(exc).__name__}: {exc}")
            return None
        self.hits += 1
        return record, seen, idx, arrays["value"], arrays["weight"], arrays["cos"]

    def store(self, view, record, seen, idx, value, weight, cos):
        import io

        arrays = {"record": np.frombuffer(json.dumps(asdict(record)).encode(), np.uint8),
                  "seen": np.packbits(seen), "idx": idx, "value": value, "weight": weight, "cos": cos}
        buf = io.BytesIO()
        np.savez(buf, checksum=np.frombuffer(_checksum(arrays).encode("ascii"), np.uint8), **arrays)
        _write_atomic(self.path(view), buf.getvalue())
        self.stored += 1


    # A view's edge weights (its depth map's work, the bulk of building the scene) beside its
    # samples: a rerun makes its projectors from them. Same key, so the same dependencies; not
    # *.npz, which names the samples (fuse gathers those, and counts them as baked views).
    def weights_path(self, view) -> Path:
        return self.folder / f"{view_key(self.base, view)}.weights"

    def load_weights(self, view, shape) -> np.ndarray | None:
        self._check_folder()
        path = self.weights_path(view)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                weights, stored = z["weights"], bytes(z["checksum"]).decode("ascii")
            if stored != hashlib.sha256(weights.tobytes()).hexdigest() or weights.shape != tuple(shape):
                raise ValueError("its checksum or shape does not match")
        except Exception as exc:  # a damaged zip raises anything from EOFError to KeyError
            self._drop(path, f"{type(exc).__name__}: {exc}")
            return None
        return weights

    def store_weights(self, view, weights: np.ndarray):
        import io

        weights = np.ascontiguousarray(weights, np.float32)
        self.folder.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        np.savez_compressed(buf, weights=weights,
                            checksum=np.frombuffer(hashlib.sha256(weights.tobytes()).hexdigest().encode(), np.uint8))
        _write_atomic(self.weights_path(view), buf.getvalue())


_ARRAYS = ("record", "seen", "idx", "value", "weight", "cos")


def _checksum(arrays: dict) -> str:
    """SHA-256 over each array's dtype, shape and bytes, in a fixed order."""
    h = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _read_manifest(path: Path) -> dict | None:
    """The cache manifest, or None when it is not a readable JSON object."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _write_atomic(path: Path, data: bytes):
    """Write to a temporary name beside `path`, then rename; the temporary file never outlives a
    failure (a full disk, a killed write leaves it only for the next prepare() to remove)."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def gather(shards, out_cache: Path, one_survey: bool = True) -> dict:
    """Copy (hard-link when possible) the cached views of several shard folders into one cache;
    returns the shards' manifests. Refused, naming the shard, before anything is copied: a shard
    given twice, shards whose samples differ (mesh, resolution, margins, ...), and with one_survey
    shards that name different surveys (their views would be left out of the twin without a word).
    The fusion mode is not in the samples, so shards of different modes can be fused."""
    seen = {}
    for shard in shards:
        key = Path(shard).resolve()
        if key in seen:
            raise InputError(f"given twice (also as {seen[key]})", Path(shard))
        seen[key] = shard
    manifests = []
    for shard in shards:
        m = Path(shard) / "cache" / MANIFEST
        if not m.is_file():
            raise InputError(f"no cache/{MANIFEST} (not a bake output folder)", Path(shard))
        manifest = _read_manifest(m)
        if manifest is None or "base" not in manifest:
            raise InputError("the shard's cache manifest is damaged (bake the shard again)", m)
        manifests.append(manifest)
    first = manifests[0]
    for shard, m in zip(shards, manifests):
        if m["base"] != first["base"] or m.get("layout") != first.get("layout"):
            said = sorted(k for k in set(m.get("settings", {})) | set(first.get("settings", {}))
                          if m.get("settings", {}).get(k) != first.get("settings", {}).get(k) and k != "fusion")
            which = f" ({', '.join(said)})" if said else ""
            raise InputError(f"baked with other settings{which} or another mesh than {shards[0]}: "
                             "only shards of one bake can be fused", Path(shard))
        if one_survey and _same_path(m.get("survey")) != _same_path(first.get("survey")):
            raise InputError(f"baked from the survey {m.get('survey')}, and {shards[0]} from {first.get('survey')}: "
                             "only shards of one survey can be fused (--survey names it, if the shards name one "
                             "survey at two paths)", Path(shard))
    out_cache.mkdir(parents=True, exist_ok=True)
    for shard in shards:
        for f in (Path(shard) / "cache").glob("*.npz"):
            dst = out_cache / f.name
            if dst.exists():
                continue
            try:
                os.link(f, dst)
            except OSError:
                _write_atomic(dst, f.read_bytes())
    return manifests


def _same_path(path):
    """A manifest's survey path as one file is named wherever it was written from."""
    return None if not path else str(Path(path).resolve())
