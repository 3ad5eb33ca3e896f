"""The Flamenco job type compiles into shard tasks and a fuse task that depends on all of them.

Flamenco's Manager runs job-type scripts in its own JavaScript engine with `author`, `path` and
the job injected; here Node runs the file with stand-ins that record what it authors."""

import json
import shutil
import subprocess

from conftest import ROOT

HARNESS = r"""
const fs = require("fs"), vm = require("vm"), path = require("path");
const tasks = [];
const author = {
  Task: (name, type) => { const t = {name, type, commands: [], deps: []};
    t.addCommand = (c) => t.commands.push(c); t.addDependency = (d) => t.deps.push(d.name); return t; },
  Command: (name, params) => ({name, params}),
};
const job = {settings: JSON.parse(process.argv[2]), addTask: (t) => tasks.push(t)};
const context = {author, path, job, console};
vm.createContext(context);
vm.runInContext(fs.readFileSync(process.argv[1], "utf8") + "\n;compileJob(job); this.JT = JOB_TYPE;", context);
console.log(JSON.stringify({tasks, settings: context.JT.settings.map((s) => s.key)}));
"""


def _compile(settings):
    node = shutil.which("node")
    assert node, "Node.js is needed to run the Flamenco job type (it is on this machine kind)"
    out = subprocess.run([node, "-e", HARNESS, str(ROOT / "flamenco" / "thermal_twin_bake.js"), json.dumps(settings)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_shards_then_fuse_with_the_cli_arguments():
    settings = {"survey": "/farm/facade/survey.toml", "views": 42, "shard_size": 8, "output_root": "/farm/out",
                "resolution": 1024, "fusion": ""}
    got = _compile(settings)
    assert got["settings"][:4] == ["survey", "views", "shard_size", "output_root"]
    tasks = got["tasks"]
    shards, fuse = tasks[:-1], tasks[-1]
    assert len(shards) == 6 and fuse["name"] == "fuse"
    assert fuse["deps"] == [t["name"] for t in shards]
    ranges = []
    for k, task in enumerate(shards):
        (cmd,) = task["commands"]
        assert cmd["name"] == "blender-render" and cmd["params"]["exe"] == "{blender}"
        args = cmd["params"]["args"]
        assert args[:4] == ["--command", "thermal", "bake", "/farm/facade/survey.toml"]
        assert args[args.index("--out") + 1] == f"/farm/out/shards/{k:04d}"
        assert "--cache-only" in args and args[args.index("--resolution") + 1] == "1024"
        assert "--fusion" not in args
        ranges.append(args[args.index("--views") + 1])
    assert ranges == ["0:8", "8:16", "16:24", "24:32", "32:40", "40:42"]
    fuse_args = fuse["commands"][0]["params"]["args"]
    assert fuse_args[:3] == ["--command", "thermal", "fuse"]
    assert fuse_args[3:9] == [f"/farm/out/shards/{k:04d}" for k in range(6)]
    assert fuse_args[9:] == ["--out", "/farm/out", "--survey", "/farm/facade/survey.toml"]


def test_the_arguments_are_the_cli_that_the_tests_run():
    """The shard and fuse command lines parse with the CLI's own parser."""
    from thermal_twin.thermal_addon.app.cli import build_parser

    got = _compile({"survey": "s.toml", "views": 3, "shard_size": 2, "output_root": "o", "resolution": 0,
                    "fusion": "median"})
    parser = build_parser()
    for task in got["tasks"]:
        args = parser.parse_args(task["commands"][0]["params"]["args"][2:])
        assert args.command in ("bake", "fuse")
        if args.command == "bake":
            assert args.cache_only and args.fusion == "median" and args.resolution is None
