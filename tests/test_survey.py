"""survey.toml parsing: paths, defaults, and errors that name the key and its line."""

import tomllib

import pytest
from conftest import ROOT

from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.survey.schema import load_survey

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


def test_the_survey_docs_and_json_schema_are_generated_from_the_parser():
    """docs/survey.md and docs/survey.schema.json are what tools/survey_docs.py writes from
    survey.SCHEMA now: regenerate them (the message says how) when a key changes."""
    from thermal_twin.thermal_addon.survey import docs as survey_docs

    docs = ROOT / "docs"
    assert (docs / "survey.md").read_text() == survey_docs.markdown(), "run tools/survey_docs.py"
    assert (docs / "survey.schema.json").read_text() == survey_docs.json_text(), "run tools/survey_docs.py"
    from thermal_twin.thermal_addon.survey.schema import SCHEMA

    for table, keys in SCHEMA.items():
        for key in keys:
            if key != "*":
                assert f"`{key}`" in (docs / "survey.md").read_text() or keys[key].type is None, (table, key)


def test_every_sample_survey_validates_against_the_json_schema_and_typos_do_not():
    import jsonschema

    from thermal_twin.thermal_addon.survey import docs as survey_docs

    schema = survey_docs.json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    surveys = sorted((ROOT / "sample_scenes").rglob("survey*.toml"))
    assert len(surveys) >= 6
    for path in surveys:
        data = tomllib.loads(path.read_text())
        errors = list(validator.iter_errors(data))
        assert not errors, (path, [e.message for e in errors])
    data = tomllib.loads((ROOT / "sample_scenes/facade/survey.toml").read_text())
    data["bake"]["fusoin"] = "median"
    assert any("fusoin" in e.message for e in validator.iter_errors(data))
    data = tomllib.loads((ROOT / "sample_scenes/facade/survey.toml").read_text())
    data["bake"]["fusion"] = "avg"
    assert any("avg" in e.message for e in validator.iter_errors(data))
