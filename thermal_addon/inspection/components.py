"""Building components: the table (name, type, emissivity, anomaly thresholds) and its survey form.

Faces carry a component id in the integer face attribute `thermal_component`; 0 means untagged,
ids >= 1 name rows of the table. The table lives on the Blender scene (scene/properties.py) and
is converted to these plain records for the statistics, the anomalies and the report.
"""

from __future__ import annotations

import colorsys
from dataclasses import asdict, dataclass, replace

from ..base.errors import InputError

ATTRIBUTE = "thermal_component"
UNTAGGED = 0
TYPES = ("wall", "window", "door", "roof", "balcony", "ground", "other")


@dataclass(frozen=True)
class Component:
    id: int
    name: str
    type: str = "other"  # one of TYPES (an IFC element's class is in ifc_class)
    emissivity: float = 0.95
    reflected_c: float | None = None  # reflected apparent temperature; None: the survey's air temperature
    warm_delta_c: float | None = 3.0  # anomaly: this much above the component median (None: off)
    cold_delta_c: float | None = 3.0  # anomaly: this much below the component median (None: off)
    warm_above_c: float | None = None  # anomaly: above this absolute temperature (replaces warm_delta_c)
    cold_below_c: float | None = None  # anomaly: below this absolute temperature (replaces cold_delta_c)
    colour: tuple = (0.5, 0.5, 0.5)
    ifc_guid: str = ""
    ifc_class: str = ""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["colour"] = list(self.colour)
        return d


# keys a survey may set in [components] (defaults for all) and in [components.NAME] (one component)
SETTING_KEYS = {
    "type": str,
    "emissivity": (int, float),
    "reflected_c": (int, float),
    "warm_delta_c": (int, float),
    "cold_delta_c": (int, float),
    "warm_above_c": (int, float),
    "cold_below_c": (int, float),
}


def guess_type(name: str) -> str:
    """Type from a material/object/group name ("Window_3" -> window); other when nothing matches."""
    low = name.lower()
    for kind in TYPES[:-1]:
        if kind in low:
            return kind
    for word, kind in (("glass", "window"), ("glazing", "window"), ("facade", "wall"), ("terrain", "ground"),
                       ("floor", "ground"), ("slab", "balcony")):
        if word in low:
            return kind
    return "other"


def distinct_colour(index: int) -> tuple:
    """Well separated hues (golden-ratio steps) for the component overlay."""
    h = (index * 0.618033988749895) % 1.0
    return colorsys.hsv_to_rgb(h, 0.55, 0.9)


def apply_settings(component: Component, defaults: dict, per_name: dict) -> Component:
    """The survey's [components] defaults, then its [components.NAME] table, over a component."""
    merged = {**defaults, **per_name.get(component.name, {})}
    values = {k: (float(v) if k != "type" else v) for k, v in merged.items() if k in SETTING_KEYS}
    out = replace(component, **values)
    validate(out)
    return out


def validate(c: Component):
    where = f"component {c.name!r}"
    if c.type not in TYPES:
        raise InputError(f"{where}: type must be one of {', '.join(TYPES)}, got {c.type!r}")
    if not 0.0 < c.emissivity <= 1.0:
        raise InputError(f"{where}: emissivity must be in (0, 1], got {c.emissivity}")
    for key in ("warm_delta_c", "cold_delta_c"):
        v = getattr(c, key)
        if v is not None and v <= 0:
            raise InputError(f"{where}: {key} must be > 0, got {v}")


def by_id(components) -> dict[int, Component]:
    return {c.id: c for c in components}


def emissivity_per_texel(ids, components, default: float = 1.0):
    """Emissivity and reflected temperature for every texel from its component id."""
    import numpy as np

    table = by_id(components)
    top = max([0, *table]) + 1
    e = np.full(top, default)
    refl = np.full(top, np.nan)
    for cid, c in table.items():
        e[cid] = c.emissivity
        refl[cid] = np.nan if c.reflected_c is None else c.reflected_c
    ids = np.clip(np.asarray(ids), 0, top - 1)
    return e[ids], refl[ids]
