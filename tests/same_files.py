"""Comparing generated files with committed ones across machines: floats to a stated tolerance,
integers exactly, never bytes of floats.

numpy, OpenCV, embree and pycolmap do not give bit-identical floats on every CPU (vector paths,
summation order), so a file regenerated elsewhere may differ from the committed one in the last
bits of its doubles. Two runs on one machine must still agree byte for byte; those tests compare
bytes themselves.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

REL = 1e-9  # poses, points, truth statistics, anything written from a double
FLOAT32_REL = 1e-6  # float32 images: a few units in the last place of a float32
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?|[-+]?(?:nan|inf(?:inity)?)\b", re.I)
TEXT_SUFFIXES = {".json", ".toml", ".csv", ".obj", ".mtl", ".txt"}


def close(a: float, b: float, rel: float = REL) -> bool:
    """|a - b| <= rel * max(|a|, |b|, 1): relative for large values, absolute near zero."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= rel * max(abs(a), abs(b), 1.0)


def text_differences(a: str, b: str, rel: float = REL) -> list[str]:
    """Where two texts differ beyond the tolerance: the words between numbers exactly, numbers by
    value (so 0.30000000000000004 and 0.3 agree, 0.31 and 0.3 do not)."""
    words_a, words_b = _NUMBER.split(a), _NUMBER.split(b)
    nums_a, nums_b = _NUMBER.findall(a), _NUMBER.findall(b)
    if words_a != words_b or len(nums_a) != len(nums_b):
        line = next((k for k, (x, y) in enumerate(zip(a.splitlines(), b.splitlines())) if
                     _NUMBER.sub("#", x) != _NUMBER.sub("#", y)), None)
        return [f"the text differs beyond its numbers (line {line + 1 if line is not None else '?'})"]
    return [f"{x} != {y}" for x, y in zip(nums_a, nums_b) if not close(float(x), float(y), rel)][:5]


def _image(path: Path) -> np.ndarray:
    import cv2

    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert data is not None, f"cannot read {path}"
    return data


def array_differences(a: np.ndarray, b: np.ndarray, rel: float) -> list[str]:
    """Integer arrays exactly; float arrays with the same NaNs and values within rel."""
    if a.shape != b.shape or a.dtype != b.dtype:
        return [f"shape/dtype {a.shape} {a.dtype} != {b.shape} {b.dtype}"]
    if not np.issubdtype(a.dtype, np.floating):
        bad = np.count_nonzero(a != b)
        return [f"{bad} integer values differ"] if bad else []
    a64, b64 = a.astype(np.float64), b.astype(np.float64)
    if not np.array_equal(np.isnan(a64), np.isnan(b64)):
        return [f"NaN at different places ({np.count_nonzero(np.isnan(a64) != np.isnan(b64))} values)"]
    ok = ~np.isnan(a64)
    scale = np.maximum(np.maximum(np.abs(a64[ok]), np.abs(b64[ok])), 1.0)
    err = np.abs(a64[ok] - b64[ok]) / scale
    return [f"largest relative difference {err.max():.3g} > {rel:g}"] if err.size and err.max() > rel else []


def colmap_differences(a: Path, b: Path) -> list[str]:
    """Two COLMAP models (binary or text) through pycolmap's text writer at full precision."""
    import pycolmap

    texts = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, model in enumerate((a, b)):
            out = Path(tmp) / str(k)
            out.mkdir()
            pycolmap.Reconstruction(str(model)).write_text(str(out))
            texts.append({p.name: p.read_text() for p in sorted(out.glob("*.txt"))})
    if sorted(texts[0]) != sorted(texts[1]):
        return [f"files {sorted(texts[0])} != {sorted(texts[1])}"]
    return [f"{name}: {d}" for name in texts[0] for d in text_differences(texts[0][name], texts[1][name])]


def file_differences(a: Path, b: Path) -> list[str]:
    suffix = a.suffix.lower()
    if suffix in TEXT_SUFFIXES:
        return text_differences(a.read_text(), b.read_text())
    if suffix == ".exr":
        return array_differences(_image(a), _image(b), FLOAT32_REL)
    if suffix in (".png", ".tif", ".tiff"):
        return array_differences(_image(a), _image(b), 0.0)
    if suffix == ".ply":
        import trimesh

        ma, mb = trimesh.load(a, process=False), trimesh.load(b, process=False)
        return (array_differences(np.asarray(ma.vertices), np.asarray(mb.vertices), FLOAT32_REL)
                + array_differences(np.asarray(ma.faces), np.asarray(mb.faces), 0.0))
    return [] if a.read_bytes() == b.read_bytes() else ["bytes differ (no numeric comparison for this kind)"]


def assert_same_outputs(reference: Path, produced: Path, names=None):
    """Every file of `produced` (or the relative paths `names`) matches the one in `reference`:
    COLMAP model folders as models, the rest by file_differences."""
    produced, reference = Path(produced), Path(reference)
    if names is None:
        names = sorted(p.relative_to(produced) for p in produced.rglob("*") if p.is_file())
    names = [Path(n) for n in names]
    problems = []
    models = sorted({n.parent for n in names if n.suffix == ".bin"})
    for model in models:
        problems += [f"{model}: {d}" for d in colmap_differences(reference / model, produced / model)]
    for name in names:
        if name.suffix == ".bin":
            continue
        if not (reference / name).is_file():
            problems.append(f"{name}: not in {reference}")
            continue
        problems += [f"{name}: {d}" for d in file_differences(reference / name, produced / name)]
    assert not problems, "generated files differ from the committed ones:\n" + "\n".join(problems)
