"""Pictures for the README's "Active thermography": the plate's sequence twin rendered in Blender.

    .venv/bin/python tools/sequence_pictures.py   (writes docs/plate_sequence.png)

Runs `thermal sequence` on a fresh plate (sample_scenes/plate), adds its sequence twin to an empty
scene as Blender's Add Sequence Twin does, and renders it from the positions' mean direction:
the rise 0.4 s and 3 s after the flash, the TSR second-derivative map and the PPT phase at the
lowest frequency, with the curve chart of the middle defect below.
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import extension_package  # noqa: F401,E402
from sample_scenes.plate import generate as plate  # noqa: E402


def main():
    import bpy
    import cv2

    from thermal_twin.thermal_addon.app.cli import main as cli
    from thermal_twin.thermal_addon.io.colmap import read_model
    from thermal_twin.thermal_addon.report.charts import _text
    from thermal_twin.thermal_addon.scene.registration import ensure_registered
    from thermal_twin.thermal_addon.scene.review import preview_image
    from thermal_twin.thermal_addon.scene.sequence_view import add_sequence_twin, profile_sequence, shown_values

    ensure_registered()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        plate.generate(folder)
        assert cli(["sequence", str(folder / "survey.toml"), "--out", str(folder / "out")]) == 0
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        target = add_sequence_twin(scene, folder / "out")
        model = read_model(folder / "colmap" / "sparse" / "0")
        centres = [im.cam_from_world.centre for im in model.images.values()]
        s = scene.thermal
        tiles = []
        phase = min((m for m in s.sequence_maps_json.strip("[]").replace('"', "").split(", ")
                     if m.startswith("ppt_phase_")), key=lambda m: float(m[10:-2]))
        for display, what, label in (("RISE", int((0.4 + plate.FLASH_S) * plate.RATE_HZ), "rise 0.4 s after the flash"),
                                     ("RISE", int((3.0 + plate.FLASH_S) * plate.RATE_HZ), "rise 3 s after the flash"),
                                     ("MAP", "tsr_d2_max", "TSR: max of d2 ln T / d (ln t)^2"),
                                     ("MAP", phase, f"PPT phase at {phase[10:-2]} Hz (rad)")):
            s.sequence_display = display
            if display == "MAP":
                s.sequence_map = what
            else:
                s.sequence_position = 0
                scene.frame_set(what)
            _, vmin, vmax, _ = shown_values(scene)
            unit = "C" if display == "RISE" else ""
            tile = preview_image(target, centres, vmin, vmax, unit)
            tile = cv2.resize(tile, (tile.shape[1] // 2, tile.shape[0] // 2), interpolation=cv2.INTER_AREA)
            _text(tile, label, (10, 22), 0.55, (255, 255, 255))
            tiles.append(tile)
        centre = plate.surface_point(*plate.DEFECTS["middle"][:2])
        profile_sequence(scene, target, tuple(centre))
        chart = bpy.data.images["Thermal Point Profile"]
        w, h = chart.size
        px = np.empty(w * h * 4, np.float32)
        chart.pixels.foreach_get(px)
        rgb = np.clip(px.reshape(h, w, 4)[::-1, :, :3], 0, 1)
        chart_bgr = np.rint(rgb[..., ::-1] * 255).astype(np.uint8)
        width = tiles[0].shape[1] * 2
        top = np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])
        chart_bgr = cv2.resize(chart_bgr, (width, int(chart_bgr.shape[0] * width / chart_bgr.shape[1])))
        out = ROOT / "docs" / "plate_sequence.png"
        cv2.imwrite(str(out), np.vstack([top, chart_bgr]))
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
