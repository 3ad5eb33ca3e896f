"""docs/survey.md and docs/survey.schema.json, generated from survey.SCHEMA (the parser's own
table), so the documentation and an editor's completion cannot drift from what is accepted.

    python tools/survey_docs.py    # rewrites both; tests/test_survey.py checks they are current
"""

from __future__ import annotations

import datetime
import json

from .schema import ARRAY_TABLES, SCHEMA, Key

_JSON_TYPES = {str: "string", int: "integer", float: "number", list: "array", bool: "boolean",
               datetime.date: "string"}


def _types(key: Key) -> list[type]:
    return list(key.type) if isinstance(key.type, tuple) else [key.type]


def _type_name(key: Key) -> str:
    names = {"str": "string", "int": "integer", "float": "number", "list": "array", "date": "date"}
    return " or ".join(dict.fromkeys(names.get(t.__name__, t.__name__) for t in _types(key)))


def _literal_default(key: Key) -> bool:
    """False for defaults said in words ("the survey folder's name"), True for values."""
    return not (isinstance(key.default, str) and key.default not in key.choices and " " in key.default)


def _default(key: Key) -> str:
    if key.required:
        return "required"
    if key.default is None:
        return "—"
    return f"`{key.default}`" if _literal_default(key) else key.default


def _table_title(name: str) -> str:
    if name == "":
        return "Top level"
    if name in ARRAY_TABLES:
        return f"[[{name}]]"
    return "[components.NAME]" if name == "components.*" else f"[{name}]"


def markdown() -> str:
    lines = [
        "# The survey file (survey.toml)",
        "",
        "One TOML file names every input and setting of a survey. Paths are relative to the file.",
        "Unknown keys, wrong types and numbers that are not finite are errors that name the key and",
        "its line, so a typo never falls back to a default silently. `thermal check survey.toml`",
        "lists every problem at once. An editor with TOML schema support (Even Better TOML, for",
        "instance) completes and checks keys with [survey.schema.json](survey.schema.json): put",
        '`#:schema ./survey.schema.json` (the path to it) on the first line of the survey.',
        "",
        "This page is generated from the parser's own table (`thermal_addon/survey/schema.py`, `SCHEMA`) by",
        "`tools/survey_docs.py`; a test fails when it is out of date.",
        "",
    ]
    for name, keys in SCHEMA.items():
        lines += [f"## {_table_title(name)}", ""]
        subtables = [k for k, key in keys.items() if key.type is None]
        values = {k: key for k, key in keys.items() if key.type is not None}
        if values:
            lines += ["| key | type | default | meaning |", "|---|---|---|---|"]
            for k, key in values.items():
                text = key.text + (f" ({', '.join(repr(c) for c in key.choices)})" if key.choices else "")
                text += f" ({key.range_text()})" if key.range_text() else ""
                unit = f" [{key.unit}]" if key.unit else ""
                lines.append(f"| `{k}` | {_type_name(key)}{unit} | {_default(key)} | {text} |")
            lines.append("")
        for k in subtables:
            title = "[components.NAME]" if k == "*" else f"[{name + '.' if name else ''}{k}]"
            lines.append(f"- {title}: {keys[k].text}")
        if subtables:
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def _json_key(key: Key) -> dict:
    kinds = sorted({_JSON_TYPES[t] for t in _types(key)})
    out: dict = {"description": key.text + (f" [{key.unit}]" if key.unit else "")}
    out["type"] = kinds[0] if len(kinds) == 1 else kinds
    if key.choices:
        out["enum"] = list(key.choices)
    if key.default is not None and not key.required and _literal_default(key):
        out["default"] = key.default
    if key.minimum is not None:  # JSON Schema's own bounds (a word such as 'auto' passes as a string)
        out["exclusiveMinimum" if key.exclusive_minimum else "minimum"] = key.minimum
    if key.maximum is not None:
        out["maximum"] = key.maximum
    return out


def _json_table(name: str) -> dict:
    keys = SCHEMA[name]
    props, required = {}, []
    for k, key in keys.items():
        if k == "*":
            continue
        if not name and k in ARRAY_TABLES:
            props[k] = {"description": key.text, "type": "array", "items": _json_table(k)}
        elif key.type is None:
            props[k] = {"description": key.text, **_json_table(f"{name}.{k}" if name else k)}
        else:
            props[k] = _json_key(key)
        if key.required:
            required.append(k)
    table: dict = {"type": "object", "properties": props}
    if "*" in keys:  # [components.NAME] tables beside the plain keys
        table["additionalProperties"] = {"description": keys["*"].text, **_json_table(f"{name}.*")}
    else:
        table["additionalProperties"] = False
    if required:
        table["required"] = required
    return table


def json_schema() -> dict:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "Thermal Twin survey.toml",
            **_json_table("")}


def json_text() -> str:
    return json.dumps(json_schema(), indent=2) + "\n"
