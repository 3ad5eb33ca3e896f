"""survey.toml parsing: paths, defaults, and errors that name the key and its line."""

import pytest

from thermal_twin.thermal_addon.errors import InputError
from thermal_twin.thermal_addon.survey import load_survey

GOOD = """
name = "Test"

[reconstruction]
colmap = "colmap"

[thermal]
images = "thermal"
pairing = "stem"
stem_replace = ["_W", "_T"]

[thermal.camera]
model = "PINHOLE"
width = 640
height = 512
params = [500.0, 500.0, 320.0, 256.0]

[thermal.rig]
rotation_wxyz = [1.0, 0.0, 0.0, 0.0]
translation = [0.045, 0.0, 0.0]

[bake]
resolution = 512
fusion = "median"
"""


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "colmap").mkdir()
    (tmp_path / "thermal").mkdir()
    return tmp_path


def test_good_survey(folder):
    (folder / "survey.toml").write_text(GOOD)
    s = load_survey(folder / "survey.toml")
    assert s.colmap == (folder / "colmap").resolve()
    assert s.thermal_camera.model == "PINHOLE" and s.bake.resolution == 512 and s.bake.fusion == "median"
    assert s.thermal_from_rgb.translation.tolist() == [0.045, 0.0, 0.0]
    assert s.stem_replace == ("_W", "_T")
    assert s.with_bake(resolution=256).bake.resolution == 256


@pytest.mark.parametrize(
    "edit, message",
    [
        (("fusion = \"median\"", "fusion = \"avg\""), "fusion must be one of"),
        (("[bake]", "[bake]\nsamples = 4"), "line 23: unknown key 'bake.samples'"),
        (("width = 640", "width = 640\nwidht = 1"), "line 15: unknown key 'thermal.camera.widht'"),
        (("params = [500.0, 500.0, 320.0, 256.0]", "params = [500.0]"), "PINHOLE takes 4 parameters"),
        (("colmap = \"colmap\"", "colmap = \"nowhere\""), "folder not found"),
        (("width = 640", "width = \"640\""), "wrong type"),
    ],
)
def test_bad_surveys_name_the_problem(folder, edit, message):
    (folder / "survey.toml").write_text(GOOD.replace(*edit))
    with pytest.raises(InputError) as err:
        load_survey(folder / "survey.toml")
    assert message in str(err.value) and str(folder / "survey.toml") in str(err.value)


def test_invalid_toml(folder):
    (folder / "survey.toml").write_text("name = \n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_survey(folder / "survey.toml")
