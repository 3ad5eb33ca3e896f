"""Run in a fresh process with BLENDER_USER_RESOURCES set: install the zip, enable, disable, enable.

Prints one JSON line with what it saw; test_extension_install.py asserts on it.
"""

import json
import sys

import bpy

MODULE = "bl_ext.user_default.thermal_twin"


def registered(names):
    return {name: hasattr(bpy.types, name) for name in names}


def cli_registered():
    module = sys.modules.get(MODULE + ".thermal_addon.app.cli")
    return bool(module and module.blender_command_registered())


def main():
    import addon_utils  # Blender's scripts/modules are on sys.path only once bpy is imported

    zip_path, expected, castle = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
    seen = {}
    result = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
    seen["install"] = sorted(result)
    seen["after_install"] = registered(expected)
    seen["cli_after_install"] = cli_registered()
    addon_utils.disable(MODULE, default_set=True)
    seen["after_disable"] = registered(expected)
    seen["cli_after_disable"] = cli_registered()
    addon_utils.enable(MODULE, default_set=True)
    seen["after_enable"] = registered(expected)
    seen["cli_after_enable"] = cli_registered()
    bpy.ops.wm.read_homefile(use_empty=True)
    seen["operator"] = sorted(bpy.ops.thermal.import_colmap(directory=castle))
    seen["cameras"] = len([o for o in bpy.data.objects if o.type == "CAMERA"])
    print("RESULT " + json.dumps(seen))


main()
