"""Load this checkout as the `thermal_twin` package: one import path for tests, benches, tools and
the sample generators, the same name the extension has in Blender (bl_ext.<repo>.thermal_twin).

The repository root is the extension package (its __init__.py is the add-on), but its folder can
have any name, so it is loaded by path. Everything outside the extension then imports the library
as `thermal_twin.thermal_addon...`, and one process never holds two copies of a module.
"""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
NAME = "thermal_twin"


def load():
    """The `thermal_twin` package of this checkout (imported once per process)."""
    if NAME in sys.modules:
        return sys.modules[NAME]
    spec = importlib.util.spec_from_file_location(NAME, ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[NAME] = module
    spec.loader.exec_module(module)
    return module


load()
