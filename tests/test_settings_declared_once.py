"""Each bake setting is declared once, in the survey schema's Key table (issue #32): the survey's
check (BakeSettings.validated), the Bake panel's properties and the CLI's flags take its default,
choices and bounds from there, and these tests fail on any difference between them."""

import math
from dataclasses import fields

import pytest

from thermal_twin.thermal_addon.app.cli import build_parser
from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.survey.schema import SCHEMA, BakeSettings

BAKE = SCHEMA["bake"]


def _check(name, value):
    BakeSettings(**{name: value}).validated("test:")


@pytest.mark.parametrize("name", [k for k, key in BAKE.items() if key.minimum is not None or key.maximum is not None])
def test_the_survey_check_refuses_exactly_outside_the_declared_bounds(name):
    key = BAKE[name]
    step = 1 if key.type is int or key.type == (int, str) else 1e-9
    if key.minimum is not None:
        if key.exclusive_minimum:
            with pytest.raises(InputError, match=f"{name} must be"):
                _check(name, key.minimum)
            _check(name, key.minimum + step)
        else:
            _check(name, key.minimum)
            with pytest.raises(InputError, match=f"{name} must be"):
                _check(name, key.minimum - step)
    if key.maximum is not None:
        _check(name, key.maximum)
        with pytest.raises(InputError, match=f"{name} must be"):
            _check(name, key.maximum + step)
    if step != 1:
        with pytest.raises(InputError, match=f"{name} must be"):
            _check(name, math.nan)
    for word in key.words:
        _check(name, word)


@pytest.mark.parametrize("name", [k for k, key in BAKE.items() if key.choices])
def test_the_survey_check_takes_exactly_the_declared_choices(name):
    for choice in BAKE[name].choices:
        _check(name, choice)
    with pytest.raises(InputError, match=f"{name} must be one of"):
        _check(name, "no such choice")


def test_the_bake_settings_defaults_are_the_keys_defaults():
    assert {f.name: f.default for f in fields(BakeSettings)} == {f.name: BAKE[f.name].default
                                                                  for f in fields(BakeSettings)}


def _flag(parser, command, dest):
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    return next((a for a in sub._actions if a.dest == dest), None)


def test_the_command_line_offers_the_declared_choices():
    parser = build_parser()
    for command in ("bake", "validate"):
        for dest in ("fusion", "engine", "device"):
            flag = _flag(parser, command, dest)
            assert flag is not None and tuple(flag.choices) == BAKE[dest].choices, (command, dest)
    assert tuple(_flag(parser, "fuse", "fusion").choices) == BAKE["fusion"].choices


@pytest.mark.blender
def test_the_bake_panel_properties_are_the_declared_keys(blender):
    """Every Bake panel property that is a [bake] key (and [thermal] harmonise) has the key's
    default, its choices in order, and its bounds; the panel hands all of them to the bake."""
    from thermal_twin.thermal_addon.scene.properties import panel_bake_settings

    rna = blender.context.scene.thermal.bl_rna.properties
    keys = {**{name: BAKE[name] for name in BAKE}, "harmonise": SCHEMA["thermal"]["harmonise"]}
    held = [name for name in keys if name in rna]
    assert set(held) >= {"resolution", "fusion", "max_incidence_deg", "min_views", "device", "lookup",
                         "edge_margin_px", "component_edge_px", "chunks", "engine", "harmonise"}
    for name in held:
        key, prop = keys[name], rna[name]
        if key.choices:
            assert [item.identifier for item in prop.enum_items] == list(key.choices), name
            assert prop.default == key.default, name
            continue
        assert prop.default == pytest.approx(key.default), name
        if key.minimum is not None:
            assert prop.hard_min == pytest.approx(key.minimum), name
        if key.maximum is not None:
            assert prop.hard_max == pytest.approx(key.maximum), name
    s = blender.context.scene.thermal
    s.lookup, s.chunks, s.edge_margin_px, s.component_edge_px = "nearest", 3, 4.5, 1.5
    settings = panel_bake_settings(s)
    assert (settings.lookup, settings.chunks, settings.edge_margin_px, settings.component_edge_px) == (
        "nearest", 3, 4.5, 1.5)
    s.max_incidence_deg = 0.0  # the panel's bound is the key's minimum; the exclusive 0 is refused at the bake
    with pytest.raises(InputError, match="Bake panel: max_incidence_deg must be in"):
        panel_bake_settings(s)
