"""The one reader of the JSON files the commands read (a twin's report.json, ...): a file that is
missing, unreadable, not UTF-8, not JSON (cut short by a full disk or a kill, edited by hand) or
not the kind of value expected is an InputError naming it, never a traceback."""

from __future__ import annotations

import json
from pathlib import Path

from ..base.errors import InputError


def read_json(path, expect: type | None = dict, what: str = "JSON file"):
    """The value in the JSON file `path`; expect: the type the top-level value must have (None: any)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"the {what} is missing", path) from None
    except UnicodeDecodeError:
        raise InputError(f"the {what} is not UTF-8 text (damaged, or not this file)", path) from None
    except OSError as exc:
        raise InputError(f"cannot read the {what} ({exc.strerror or exc})", path) from None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        cut = " (it ends early: cut short?)" if exc.pos >= len(text.rstrip()) else ""
        raise InputError(f"the {what} is not valid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}{cut}; "
                         "make it again (e.g. bake into the folder again)", path) from None
    except RecursionError:
        raise InputError(f"the {what} is nested too deeply to read", path) from None
    if expect is not None and not isinstance(value, expect):
        raise InputError(f"the {what} holds a JSON {type(value).__name__}, not the "
                         f"{'object' if expect is dict else expect.__name__} expected", path)
    return value
