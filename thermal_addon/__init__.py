"""Thermal Twin's library: pure modules (numpy, OpenCV, pycolmap, trimesh) beside `scene/` (bpy).

It never imports from the extension's `operators/` or `panels/`, so it also runs as a plain
package: `python -m thermal_addon ...` (with the bpy module for the Blender stages).
"""

import tomllib
from pathlib import Path

MANIFEST = Path(__file__).resolve().parent.parent / "blender_manifest.toml"


def _manifest_version() -> str:
    try:
        with open(MANIFEST, "rb") as fh:
            return tomllib.load(fh)["version"]
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return "unknown"


__version__ = _manifest_version()
