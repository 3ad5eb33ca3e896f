"""One dependency list: every wheel the extension zip bundles is the version the venv pins, so the
tests run against what users get."""

import re
import tomllib

from conftest import ROOT


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def pins() -> dict[str, str]:
    out = {}
    for file in ("requirements.txt", "requirements-nodeps.txt"):
        for line in (ROOT / file).read_text().splitlines():
            line = line.split("#", 1)[0].strip()
            if line:
                name, version = line.split("==")
                out[_norm(name)] = version.strip()
    return out


def bundled() -> dict[str, set[str]]:
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    out: dict[str, set[str]] = {}
    for wheel in manifest["wheels"]:
        dist, version = wheel.rsplit("/", 1)[-1].split("-")[:2]
        out.setdefault(_norm(dist), set()).add(version)
    return out


def test_every_bundled_wheel_is_the_pinned_version():
    pinned, wheels = pins(), bundled()
    unpinned = sorted(set(wheels) - set(pinned))
    assert not unpinned, f"bundled but not pinned in requirements*.txt: {unpinned}"
    differ = {d: (sorted(v), pinned[d]) for d, v in wheels.items() if v != {pinned[d]}}
    assert not differ, f"the zip and the venv disagree (zip, venv): {differ}"


def test_every_platform_gets_every_compiled_package():
    """A package with a compiled wheel has one for each platform the manifest names."""
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    tags = {"linux-x64": "x86_64", "windows-x64": "win_amd64", "macos-arm64": "arm64"}
    compiled: dict[str, set[str]] = {}
    for wheel in manifest["wheels"]:
        name = wheel.rsplit("/", 1)[-1]
        dist, platform_tag = name.split("-")[0], name[:-4].split("-")[-1]
        if platform_tag != "any":
            compiled.setdefault(dist, set()).update(p for p, t in tags.items() if t in platform_tag)
    missing = {d: sorted(set(manifest["platforms"]) - got) for d, got in compiled.items()
               if set(manifest["platforms"]) - got}
    assert not missing, missing
