"""Test setup: the repository root is the extension package, loaded as `thermal_twin` (extension_package.py).

Blender tests run in-process with the bpy module; the `blender` fixture resets the file per
test with read_homefile(use_empty=True), which keeps registered add-ons (factory settings would not).
"""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _datasets_tool():
    import importlib.util

    spec = importlib.util.spec_from_file_location("thermal_twin_datasets", ROOT / "tools" / "datasets.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


DATASETS = _datasets_tool().data_root()  # $THERMAL_TWIN_DATA, ../shared/datasets or .datasets (make datasets)
os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
sys.path.insert(0, str(ROOT))  # extension_package and sample_scenes

import extension_package  # noqa: E402  (loads the checkout as `thermal_twin`: the only import path)

extension_package.load()


def dataset(*parts) -> Path:
    """A path inside the datasets folder; a missing dataset is a failure, never a skip."""
    path = DATASETS.joinpath(*parts)
    assert path.exists(), f"dataset missing: {path} (make datasets fetches them)"
    return path


def dji_frames(folder: Path, n: int, step: int = 1) -> Path:
    """The real flight's first n R-JPEGs (one leg), or with step every step-th (across its legs),
    copied into folder."""
    import shutil

    folder.mkdir(parents=True)
    for p in sorted(dataset("dji_m2ea_nadir", "images").glob("*_T.JPG"))[::step][:n]:
        shutil.copy(p, folder / p.name)
    return folder


def dji_model_of(images: Path, folder: Path) -> Path:
    """The shared DJI model cut to the frames in `images` (by stem; its images are named .png)
    and the points two of them see, written to folder: a model of the whole flight makes a
    surface of its whole footprint for a few frames' share of it."""
    import pycolmap

    model = pycolmap.Reconstruction(str(dataset("dji_m2ea_nadir", "colmap_sparse")))
    stems = {p.stem for p in images.iterdir()}
    for image in list(model.images.values()):
        if Path(image.name).stem not in stems:
            model.deregister_frame(image.frame_id)
    for point_id in [i for i, p in model.points3D.items() if p.track.length() < 2]:
        model.delete_point3D(point_id)
    folder.mkdir(parents=True)
    model.write(str(folder))
    return folder


def tiny_survey_copy(folder: Path, extra: str = "", top: str = "", thermal: str = "") -> Path:
    """The tiny pinhole survey (degrees C) written into `folder` with its paths made absolute, plus
    TOML: `top` before every table, `thermal` inside [thermal], `extra` at the end."""
    tiny = ROOT / "sample_scenes" / "tiny" / "pinhole"
    text = (tiny / "survey.toml").read_text()
    for key, rel in (("colmap", "colmap/sparse/0"), ("mesh", "mesh.obj"), ("images", "thermal")):
        text = text.replace(f'{key} = "{rel}"', f'{key} = "{(tiny / rel).as_posix()}"')
    text = text.replace("[thermal]\n", "[thermal]\n" + thermal)
    survey = folder / "survey.toml"
    survey.write_text(top + text + extra)
    return survey


@pytest.fixture(scope="session", autouse=True)
def shared_frame_cache(tmp_path_factory):
    """One folder of decoded frames for the whole run (frame_cache.py), made fresh by each run:
    DJI's conversion to degrees C, which a dozen tests of the real flight each paid again for the
    same files in their own tmp_path, runs once per file. An entry is keyed by the file's bytes and
    the decoder's settings and holds the very floats a decode gives (tests/test_frame_cache.py,
    which also undoes this where it counts the decodes of a survey's own folder). Subprocesses
    inherit it; nothing is written to the user's cache."""
    patch = pytest.MonkeyPatch()
    patch.setenv("THERMAL_TWIN_FRAME_CACHE", str(tmp_path_factory.mktemp("thermal_frames")))
    yield
    patch.undo()


@pytest.fixture(scope="session")
def addon():
    """The whole extension (operators and panels too) registered in-process."""
    import thermal_twin

    thermal_twin.register()
    yield thermal_twin
    thermal_twin.unregister()


@pytest.fixture
def blender(addon):
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    yield bpy
    bpy.ops.wm.read_homefile(use_empty=True)


TINY = ROOT / "sample_scenes" / "tiny" / "pinhole"  # the tiny pinhole survey, degrees C
MODEL = "colmap/sparse/0"  # its COLMAP model, relative to it


@pytest.fixture
def tiny(tmp_path):
    """A copy of the tiny survey's folder (relative paths) to spoil."""
    import shutil

    dst = tmp_path / "tiny"
    shutil.copytree(TINY, dst)
    return dst


def run(capsys, *argv):
    """The CLI in-process: (exit code, stdout, stderr), never a traceback."""
    from thermal_twin.thermal_addon.app.cli import main

    capsys.readouterr()
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return code, out, err


def real_survey(folder: Path, bake: str, images=None) -> Path:
    """survey.toml in `folder` for the real DJI flight: its COLMAP model, the terrain made from its
    sparse points (terrain.obj beside the survey), the R-JPEGs in degrees C (`images`: another
    folder of them), and the given [bake] lines."""
    from thermal_twin.thermal_addon.geo.reconstruct import terrain_from_model

    sparse = dataset("dji_m2ea_nadir", "colmap_sparse")
    terrain_from_model(sparse, folder / "terrain.obj")
    path = folder / "survey.toml"
    path.write_text(f"""[reconstruction]
colmap = "{sparse}"
mesh = "terrain.obj"
[thermal]
images = "{images or dataset("dji_m2ea_nadir", "images")}"
pairing = "colmap"
format = "dji_rjpeg"
values = "celsius"
[bake]
{bake}
""")
    return path
