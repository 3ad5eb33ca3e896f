"""Build the extension zip(s) with Blender's own builder (bl_pkg's blender_ext.py in the bpy wheel).

The manifest's `wheels` list is the truth: each listed file is downloaded with pip for its own
platform (parsed from the file name), then `blender_ext.py build --split-platforms` writes one
zip per platform into the output folder, and `validate` checks each.

Two variants (--variant, default both):
- platform: thermal_twin-<version>-<platform>.zip, GPL-3.0-or-later only, without
  dji-thermal-cli (AGPL-3.0-only, a licence the Blender Extensions platform does not list). DJI
  R-JPEGs still read as raw counts; degrees C need the package installed beside Blender, and
  the message says so.
- full: full/thermal_twin-<version>-<platform>.zip, the manifest as it is: dji-thermal-cli
  bundled, the licence declared as GPL-3.0-or-later AND AGPL-3.0-only (GPL-3.0 section 13
  allows the combination; the combined work is under both).

    python tools/build_extension.py --out dist [--platforms linux-x64] [--variant full]
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PLATFORM_TAGS = {
    "linux-x64": ("manylinux", "x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx", "arm64"),
}


def bl_pkg_cli() -> tuple[Path, Path]:
    import importlib.util

    spec = importlib.util.find_spec("bpy")  # found, not imported: the builder runs without Blender
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("the bpy module is not installed (run make venv)")
    base = Path(list(spec.submodule_search_locations)[0])
    scripts = next(base.glob("*/scripts"), None)
    if scripts is None:
        raise SystemExit(f"no scripts folder inside {base}")
    return scripts / "addons_core/bl_pkg/cli/blender_ext.py", scripts / "modules/_bpy_internal/extensions/tags.py"


def wheel_platform(filename: str) -> str | None:
    tags = filename[:-4].split("-")[-1]
    for platform, needles in PLATFORM_TAGS.items():
        if all(n in tags for n in needles):
            return platform
    return None  # pure Python: every platform


def pip_platforms(filename: str) -> list[str]:
    tags = filename[:-4].split("-")[-1]
    return tags.split(".") if tags != "any" else []


def download_wheels(manifest: dict, wheel_dir: Path, platforms: set[str]):
    wheel_dir.mkdir(parents=True, exist_ok=True)
    for rel in manifest["wheels"]:
        name = Path(rel).name
        platform = wheel_platform(name)
        if platform is not None and platform not in platforms:
            continue
        if (wheel_dir / name).is_file():
            continue
        dist, version = name.split("-")[:2]
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
               # the manifest names each file exactly; dji-thermal-cli declares 3.12 but runs on 3.11
               "--ignore-requires-python", "--python-version", "3.11", "-d", str(wheel_dir),
               f"{dist.replace('_', '-')}=={version}"]
        for tag in pip_platforms(name):
            cmd += ["--platform", tag]
        subprocess.run(cmd, check=True)
        if not (wheel_dir / name).is_file():
            raise SystemExit(f"pip did not produce {name}; the manifest and PyPI disagree")


AGPL_WHEELS = ("dji_thermal_cli-",)  # left out of the platform variant
VARIANTS = ("platform", "full")


def variant_manifest(manifest_text: str, variant: str) -> str:
    """The manifest of a variant: the platform one without the AGPL wheels and with the licence
    the platform accepts; the full one as written (its licence names both)."""
    if variant == "full":
        return manifest_text
    text = re.sub(r'^\s*"\./wheels/(' + "|".join(re.escape(w) for w in AGPL_WHEELS) + r')[^"]*",\s*$\n', "",
                  manifest_text, flags=re.M)
    return re.sub(r"^license\s*=.*$", 'license = ["SPDX:GPL-3.0-or-later"]', text, flags=re.M)


def staged_source(manifest_text: str, platforms: set[str], wheel_dir: Path, stage: Path) -> Path:
    """A copy of the package whose manifest lists only the wanted platforms (a subset build)."""
    wanted = [p for p in PLATFORM_TAGS if p in platforms]
    text = re.sub(r"^platforms\s*=.*$", "platforms = [" + ", ".join(f'"{p}"' for p in wanted) + "]",
                  manifest_text, flags=re.M)

    def keep(match):
        name = Path(match.group(1)).name
        plat = wheel_platform(name)
        return match.group(0) if plat is None or plat in platforms else ""

    text = re.sub(r'^\s*"(\./wheels/[^"]+)",\s*$\n', keep, text, flags=re.M)
    ignore = shutil.ignore_patterns(".git", ".venv", "dist", "wheels", "__pycache__", "tests", "bench", "tools",
                                    "sample_scenes", "docs", "out", ".*cache", "datasets", ".datasets")
    shutil.copytree(ROOT, stage, ignore=ignore)
    (stage / "blender_manifest.toml").write_text(text)
    listed = {Path(w).name for w in tomllib.loads(text)["wheels"]}
    shutil.copytree(wheel_dir, stage / "wheels", ignore=lambda _, names: [n for n in names if n not in listed])
    return stage


def build(out: Path, platforms: set[str], variant: str = "platform") -> list[Path]:
    """The zips of one variant (the full one into out/full/)."""
    manifest_text = variant_manifest((ROOT / "blender_manifest.toml").read_text(), variant)
    manifest = tomllib.loads(manifest_text)
    wheel_dir = ROOT / "wheels"
    download_wheels(manifest, wheel_dir, platforms)
    cli, tags = bl_pkg_cli()
    out = (out / "full" if variant == "full" else out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        source = staged_source(manifest_text, platforms, wheel_dir, Path(tmp) / "thermal_twin")
        subprocess.run([sys.executable, str(cli), "build", "--source-dir", str(source), "--output-dir", str(out),
                        "--split-platforms", "--valid-tags", str(tags)], check=True)
    zips = [out / f"{manifest['id']}-{manifest['version']}-{p.replace('-', '_')}.zip" for p in PLATFORM_TAGS
            if p in platforms]
    for z in zips:
        subprocess.run([sys.executable, str(cli), "validate", str(z), "--valid-tags", str(tags)], check=True)
    return zips


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="dist", type=Path)
    parser.add_argument("--platforms", default=",".join(PLATFORM_TAGS),
                        help="comma-separated subset of " + ", ".join(PLATFORM_TAGS))
    parser.add_argument("--variant", default="both", choices=(*VARIANTS, "both"),
                        help="platform: without the AGPL package (listable on extensions.blender.org); full: with it")
    args = parser.parse_args(argv)
    platforms = set(args.platforms.split(","))
    unknown = platforms - set(PLATFORM_TAGS)
    if unknown:
        parser.error(f"unknown platforms: {', '.join(sorted(unknown))}")
    for variant in VARIANTS if args.variant == "both" else (args.variant,):
        for z in build(args.out, platforms, variant):
            print(f"{z} ({variant}, {z.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
