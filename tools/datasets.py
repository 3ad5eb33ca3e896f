"""Put the real datasets where the tests find them, and check every file's SHA-256.

    python tools/datasets.py [--check]

The folder is $THERMAL_TWIN_DATA, else ../shared/datasets beside the checkout when present, else
.datasets/ in the checkout. datasets/sources.json names each file's public source (a repository
at a pinned commit) or its copy in this repository; a missing file is downloaded (or copied) and
checked, a file whose digest differs is named and the run fails (nothing is overwritten: a
folder given to us is not ours to change).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ROOT / "datasets" / "sources.json"
RAW_URL = "https://raw.githubusercontent.com/{repo}/{commit}/{source}"
ENV = "THERMAL_TWIN_DATA"


def data_root() -> Path:
    """Where the datasets are (or go)."""
    if os.environ.get(ENV):
        return Path(os.environ[ENV]).expanduser()
    shared = ROOT.parent / "shared" / "datasets"
    return shared if shared.is_dir() else ROOT / ".datasets"


def sources() -> list[dict]:
    return json.loads(SOURCES.read_text())["files"]


def sha256(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()  # the standard library's streamed digest


def _download(url: str) -> bytes:
    with urllib.request.urlopen(url, timeout=60) as response:  # noqa: S310 (a fixed https URL)
        return response.read()


def fetch(entry: dict, dst: Path, download=_download) -> None:
    """One file into dst (atomically), from this repository or its pinned public source."""
    if "in_repository" in entry:
        data = (ROOT / entry["in_repository"]).read_bytes()
    else:
        data = download(RAW_URL.format(**entry))
    if hashlib.sha256(data).hexdigest() != entry["sha256"]:
        raise SystemExit(f"{entry['path']}: the downloaded file's SHA-256 is not the pinned one; not written")
    dst.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=dst.parent, delete=False) as tmp:
        tmp.write(data)
    os.replace(tmp.name, dst)


def ensure(root: Path | None = None, check_only: bool = False, download=_download) -> list[str]:
    """Problems (empty: every file present with its pinned digest). Missing files are fetched
    unless check_only."""
    root = data_root() if root is None else root
    problems = []
    for entry in sources():
        path = root / entry["path"]
        if not path.is_file():
            if check_only:
                problems.append(f"{path}: missing")
                continue
            print(f"fetching {entry['path']}", file=sys.stderr)
            try:
                fetch(entry, path, download)
            except (OSError, SystemExit) as exc:
                problems.append(f"{path}: could not be fetched ({exc})")
                continue
        if sha256(path) != entry["sha256"]:
            problems.append(f"{path}: its SHA-256 differs from datasets/sources.json (a different or damaged file)")
    return problems


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check; fetch nothing")
    args = parser.parse_args(argv)
    root = data_root()
    problems = ensure(root, check_only=args.check)
    for p in problems:
        print(f"error: {p}", file=sys.stderr)
    if not problems:
        print(f"datasets ok in {root} ({len(sources())} files)")
    return 2 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
