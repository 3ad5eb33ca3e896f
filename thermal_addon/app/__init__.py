"""The application layer: what composes the pure modules and the Blender layer into jobs.

survey_scene (scene building), bake_run (the headless bake, fuse), twin_outputs (a twin's files),
twin_commands (report/export of a baked twin), cluster (Dask shards), cli (the only argparse).
It imports both layers below it; neither imports it (tests/test_layers.py guards that).
"""
