"""Where a bake's CPU goes into the kernel: minor page faults and system time per phase and per view.

    .venv/bin/python bench/faults.py [--resolution 2048] [--engine projection] [--views 42] [--outputs]

One process, as the command line runs it (freed memory kept, base/process_memory.py;
--glibc-default for glibc's own malloc), the sample facade (noisy, median fusion unless --fusion, no
view cache), as `thermal bake` runs it: the scene build, the bake (its setup, then every view),
the outputs with --outputs. For each phase, and each view, it prints the seconds, the minor page
faults (getrusage's ru_minflt: a page of fresh memory the kernel hands out, 4 kB each) and the
kernel's CPU seconds (ru_stime) beside the user's (ru_utime). Memory reused from view to view
faults only once: after the first view the faults stay near zero. Page faults do not depend on
the machine's load; seconds do.
"""

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


class Meter:
    """Seconds, minor faults, user and kernel CPU seconds since the last reading."""

    def __init__(self):
        self.last = self._now()

    @staticmethod
    def _now():
        r = resource.getrusage(resource.RUSAGE_SELF)
        return time.perf_counter(), r.ru_minflt, r.ru_utime, r.ru_stime

    def lap(self) -> dict:
        now = self._now()
        d = [a - b for a, b in zip(now, self.last)]
        self.last = now
        return {"s": d[0], "faults": int(d[1]), "user_s": d[2], "sys_s": d[3]}


def line(name, lap):
    cpu = lap["user_s"] + lap["sys_s"]
    share = lap["sys_s"] / cpu if cpu > 0 else 0.0
    return (f"  {name:<22} {lap['s']:8.3f} s {lap['faults']:>9,} faults ({lap['faults'] * 4 / 1024:7.1f} MB) "
            f"user {lap['user_s']:7.3f} s kernel {lap['sys_s']:6.3f} s ({100 * share:4.1f} %)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=2048)
    parser.add_argument("--engine", choices=("cameralight", "projection"), default="projection")
    parser.add_argument("--views", type=int, default=42)
    parser.add_argument("--fusion", default="median", help="the survey's fusion mode (median keeps a value stack)")
    parser.add_argument("--outputs", action="store_true", help="write the outputs too")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--glibc-default", action="store_true",
                        help="leave glibc's malloc as it is (the command line keeps freed memory: process_memory.py)")
    args = parser.parse_args(argv)
    if not args.glibc_default:  # as `python -m thermal_addon` runs: before anything large is allocated
        from thermal_addon.base.process_memory import keep_freed_memory

        keep_freed_memory()

    total = Meter()
    meter = Meter()
    import extension_package  # noqa: F401  (the library as thermal_twin.thermal_addon)

    extension_package.load()
    import bpy

    from thermal_twin.thermal_addon.app import bake_run, survey_scene
    from thermal_twin.thermal_addon.app.twin_outputs import write_outputs
    from thermal_twin.thermal_addon.base.compiled import compiled_kernels
    from thermal_twin.thermal_addon.survey.schema import load_survey

    survey = load_survey(ROOT / "sample_scenes" / "facade" / "survey.toml").with_bake(
        resolution=args.resolution, engine=args.engine, fusion=args.fusion)
    bpy.ops.wm.read_homefile(use_empty=True)
    compiled_kernels()
    phases = {"start (imports, numba)": meter.lap()}
    sd = survey_scene.load_survey_scene(survey, slice(0, args.views))
    phases["scene build"] = meter.lap()
    per_view = []

    def progress(done, total_views, elapsed):
        per_view.append(meter.lap())

    result = bake_run.bake_survey(sd, progress=progress, modes=(survey.bake.fusion,))
    setup_first = per_view[0]
    phases["bake: setup + view 1"] = setup_first
    rest = {k: sum(v[k] for v in per_view[1:]) for k in setup_first}
    phases[f"bake: views 2-{len(per_view)}"] = rest
    if args.outputs:
        with tempfile.TemporaryDirectory() as tmp:
            meter.lap()
            write_outputs(Path(tmp) / "twin", sd, result, survey.bake.fusion)
            phases["outputs"] = meter.lap()
    phases["process"] = total.lap()
    if args.json:
        print(json.dumps({"phases": phases, "views": per_view, "timings": result.timings}))
        return
    print(f"facade, {args.engine}, {args.resolution}^2, {len(per_view)} views, {args.fusion} fusion, no cache")
    for name, lap in phases.items():
        print(line(name, lap))
    print("  per view (after the setup):")
    for k, lap in enumerate(per_view[1:], start=2):
        print(line(f"view {k}", lap))
    n = max(len(per_view) - 1, 1)
    print(line("mean of views 2..", {k: v / n for k, v in rest.items()}))


if __name__ == "__main__":
    main()
