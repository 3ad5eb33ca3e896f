"""Screenshot of a report.html in headless Chromium (Debian's `chromium` package), for docs/.

    python tools/report_screenshot.py out/facade/report.html docs/report_screenshot.png

The page is self-contained (plots embedded), so Chromium needs no network and no server.
"""

import argparse
import shutil
import subprocess
import sys
from pathlib import Path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("html", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--size", default="1200,3000", help="window WIDTH,HEIGHT in CSS pixels")
    args = parser.parse_args(argv)
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        print("error: Chromium not found (Debian: apt-get install chromium)", file=sys.stderr)
        return 2
    if not args.html.is_file():
        print(f"error: {args.html}: file not found", file=sys.stderr)
        return 2
    args.png.parent.mkdir(parents=True, exist_ok=True)
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           f"--window-size={args.size}", f"--screenshot={args.png.resolve()}", args.html.resolve().as_uri()]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if done.returncode != 0 or not args.png.is_file():
        print(done.stderr, file=sys.stderr)
        return 1
    print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
