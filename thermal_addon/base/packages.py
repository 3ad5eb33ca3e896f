"""Messages for an optional package that is missing, said in the terms of where we run: inside
Blender (the extension, whose wheels a user cannot pip-install into) or on the command line."""

from __future__ import annotations

INSTALL_HINT = "Edit > Preferences > Get Extensions > Install from Disk"


def in_blender_extension() -> bool:
    """True when loaded by Blender as an extension (bl_ext.<repository>.thermal_twin)."""
    return (__package__ or "").startswith("bl_ext.")


def missing_package(what: str, package: str, pip_spec: str, bundled: bool, why_not: str = "",
                    instead: str = "") -> str:
    """What to say when `package` cannot be imported for `what`.

    bundled: the extension zip ships its wheels (then, in Blender, the zip is the wrong one);
    why_not: why the zip does not ship it; instead: what a user can do without it."""
    tail = f"; or {instead}" if instead else ""
    if not in_blender_extension():
        return f"{what} needs the Python package {package} (pip install {pip_spec}){tail}"
    if bundled:
        return (f"{what} needs {package}, which the extension bundles but could not load: install the extension "
                f"zip made for this platform ({INSTALL_HINT})")
    return f"{what} needs {package}, which the extension does not bundle" + (f" ({why_not})" if why_not else "") + tail
