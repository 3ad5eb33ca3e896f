"""The review render of a twin made through the Blender operators, as a user of the panels makes
it (for docs/): Add Thermal Projectors, Bake Thermal Texture (which leaves the scene review
ready), then F12's render of the scene camera.

    .venv/bin/python tools/gui_review_render.py sample_scenes/facade/survey.toml docs/facade_gui_review.png

The operators run in-process with the bpy module, exactly as the panel buttons call them.
"""

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import extension_package  # noqa: E402  (the checkout as `thermal_twin`, as the tests load it)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("survey", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--resolution", type=int, default=1024, help="bake texture size (Bake panel)")
    parser.add_argument("--engine", default="projection", choices=("projection", "cameralight"))
    parser.add_argument("--width", type=int, default=960, help="width of the PNG written (the render is 1600 wide)")
    args = parser.parse_args(argv)
    extension_package.load()
    import bpy

    import thermal_twin

    thermal_twin.register()
    bpy.ops.wm.read_homefile(use_empty=True)
    s = bpy.context.scene.thermal
    s.survey_path = str(args.survey.resolve())
    t0 = time.perf_counter()
    bpy.ops.thermal.add_projectors()
    s.resolution, s.engine = args.resolution, args.engine
    bpy.ops.thermal.bake_texture()
    print(f"{s.last_result} ({time.perf_counter() - t0:.0f} s with Add Thermal Projectors)")
    scene = bpy.context.scene
    scene.render.filepath = str(args.png.resolve())
    scene.render.image_settings.file_format = "PNG"
    bpy.ops.render.render(write_still=True)  # F12 with the camera Make Review Ready set
    import cv2

    full = cv2.imread(str(args.png))
    height = round(full.shape[0] * args.width / full.shape[1])
    cv2.imwrite(str(args.png), cv2.resize(full, (args.width, height), interpolation=cv2.INTER_AREA),
                [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {args.png} ({args.width}x{height} of a {scene.render.resolution_x}x{scene.render.resolution_y} "
          f"render through {scene.camera.name})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
