"""The Blender layer of the library: everything here imports bpy.

PropertyGroups, node groups and the CLI command are registered from here (registration.py),
so the CLI, which runs without the extension's register(), finds them too.
"""
