"""Pictures for the README: one facade thermal image and the facade's truth on its UV atlas.

    python tools/sample_pictures.py   (writes docs/facade_thermal_view.png, docs/facade_truth_atlas.png)
"""

import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
import cv2  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import extension_package  # noqa: F401,E402  (the library as thermal_twin.thermal_addon)
from thermal_twin.thermal_addon.io.colormaps import false_colour  # noqa: E402
from thermal_twin.thermal_addon.io.outputs import add_legend  # noqa: E402

FACADE = ROOT / "sample_scenes" / "facade"


def main():
    docs = ROOT / "docs"
    docs.mkdir(exist_ok=True)
    raw = cv2.imread(str(FACADE / "thermal" / "IMG_0010_T.png"), cv2.IMREAD_UNCHANGED).astype(np.float64)
    t = raw * 0.01 - 100.0
    cv2.imwrite(str(docs / "facade_thermal_view.png"), add_legend(false_colour(t, 8.0, 24.0), 8.0, 24.0))
    truth = cv2.imread(str(FACADE / "truth_temperature.exr"), cv2.IMREAD_UNCHANGED)
    small = cv2.resize(truth, (640, 640), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(docs / "facade_truth_atlas.png"), add_legend(false_colour(small, 8.0, 22.0), 8.0, 22.0))


if __name__ == "__main__":
    main()
