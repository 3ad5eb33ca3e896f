"""The projector's generic formula (what the node group computes) equals every exact model."""

import numpy as np
import pytest
from test_cameras import H, W, params_for

from thermal_twin.thermal_addon.camera.generic import generic_inputs, project_generic
from thermal_twin.thermal_addon.camera.models import MODELS, Camera


@pytest.mark.parametrize("name", sorted(MODELS))
def test_generic_formula_matches_exact_model(name):
    cam = Camera(name, W, H, params_for(name))
    rng = np.random.default_rng(1)
    xy = np.column_stack([rng.uniform(0, W, 4000), rng.uniform(0, H, 4000)])
    rays = cam.ray_from_img(xy)
    ok = np.all(np.isfinite(rays), axis=1)
    px, inside = project_generic(generic_inputs(cam), rays[ok])
    assert inside.all()
    assert np.max(np.abs(px - xy[ok])) <= 1e-6


def test_outside_and_behind_are_flagged():
    cam = Camera("PINHOLE", W, H, [400.0, 400.0, 320.0, 256.0])
    px, inside = project_generic(generic_inputs(cam), [[0, 0, 1.0], [0, 0, -1.0], [10.0, 0, 1.0]])
    assert inside.tolist() == [True, False, False]
