"""Write calibration results back into survey.toml, keeping everything else as the user wrote it.

A table ([thermal.camera], [radiometry]) is replaced as a block of text: its header up to the
next header; comments and the other tables stay byte for byte. Written atomically.
"""

from __future__ import annotations

import re
from pathlib import Path

from ..base.errors import InputError
from ..camera.models import Camera
from ..io.outputs import atomic_path

_HEADER = re.compile(r"^\s*\[\s*([^\]]+?)\s*\]\s*(#.*)?$")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def toml_string(value) -> str:
    """A TOML basic string, quotes included, that reads back as `value` (TOML 1.0: the quote, the
    backslash and the control characters escaped): folder names may hold any of them. tomli-w
    would do it, but is not among the project's packages."""
    out = []
    for ch in str(value):
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_comment(text) -> str:
    """Text for after a '#': a comment ends at the line's end, so line breaks in it become spaces."""
    return re.sub(r"[\x00-\x1f\x7f]", " ", str(text))


def replace_table(text: str, table: str, body: str) -> str:
    """text with the [table] block replaced by `body` (appended at the end when missing)."""
    lines = text.splitlines(keepends=True)
    start = end = None
    for i, line in enumerate(lines):
        m = _HEADER.match(line)
        if m and start is None and m.group(1) == table:
            start = i
        elif m and start is not None:
            end = i
            break
    block = f"[{table}]\n{body.rstrip()}\n"
    if start is None:
        sep = "" if text.endswith("\n\n") or not text else ("\n" if text.endswith("\n") else "\n\n")
        return text + sep + block
    end = len(lines) if end is None else end
    tail = lines[end:]
    return "".join(lines[:start]) + block + ("\n" if tail else "") + "".join(tail)


def _write(path: Path, text: str):
    import tomllib

    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:  # never write a survey we could not read back
        raise InputError(f"refusing to write an unreadable survey ({exc})", path) from None
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _number(value: float) -> str:
    """A value as TOML, with no more digits than it holds: a float32 (what Blender's properties and
    matrices keep) as the shortest decimal that gives it back ("500.0001", not "500.0001171978131"),
    any other float as its own repr."""
    import numpy as np

    value = float(value)
    single = np.float32(value)
    return str(single) if np.isfinite(single) and float(single) == value else repr(value)


def _decimals(value: float, places: int) -> str:
    return repr(round(float(value), places) + 0.0)  # + 0.0: no "-0.0"


def write_thermal_camera(path, camera: Camera):
    path = Path(path)
    body = (f'model = "{camera.model}"\nwidth = {camera.width}\nheight = {camera.height}\n'
            f"params = [{', '.join(_number(p) for p in camera.params)}]\n")
    _write(path, replace_table(path.read_text(encoding="utf-8"), "thermal.camera", body))


def write_rig(path, thermal_from_rgb):
    """[thermal.rig] rotation_wxyz / translation (thermal_from_rgb)."""
    path = Path(path)
    q = thermal_from_rgb.quaternion_wxyz
    # Blender's poses are float32 (about 1e-7 on a unit quaternion and per unit of a camera's
    # coordinates, more after composing two): the digits beyond 6 decimals are their rounding noise
    body = (f"rotation_wxyz = [{', '.join(_decimals(v, 6) for v in q)}]\n"
            f"translation = [{', '.join(_decimals(v, 6) for v in thermal_from_rgb.translation)}]\n")
    _write(path, replace_table(path.read_text(encoding="utf-8"), "thermal.rig", body))


def write_radiometric_line(path, slope: float, intercept: float, keep_probes: str | None = None):
    """[radiometry] slope/intercept. The table's other keys (air_temperature_c) stay; its probes
    file (keep_probes, else the one the table names), which a known line replaces, is kept as a
    comment for the record."""
    import tomllib

    path = Path(path)
    text = path.read_text(encoding="utf-8")
    try:
        old = tomllib.loads(text).get("radiometry", {})
    except tomllib.TOMLDecodeError:
        old = {}
    keep_probes = keep_probes or old.get("probes")
    body = f"slope = {_number(slope)}\nintercept = {_number(intercept)}\n"
    for key, value in old.items():
        if key not in ("probes", "slope", "intercept") and isinstance(value, (int, float)):
            body += f"{key} = {_number(value)}\n"
    if keep_probes:
        body = f"# fitted from probes = {keep_probes!r}\n" + body
    _write(path, replace_table(text, "radiometry", body))
