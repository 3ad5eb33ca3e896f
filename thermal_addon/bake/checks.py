"""The checks a bake's input and result must pass, shared by `thermal bake` and the Bake panel so
that both doors refuse the same things with the same words."""

from __future__ import annotations

import numpy as np

from ..base.errors import InputError


class EmptyTwin(InputError):
    """No texel was seen by enough views: nothing to write."""


def check_min_views(min_views: int, n_views: int, key: str = "[bake] min_views", path=None):
    """A texel needs min_views views: more than there are leaves every texel without data."""
    if min_views > n_views:
        raise InputError(f"{key} = {min_views}, but the survey has {n_views} views", path)


def check_seen(fused_value: np.ndarray, min_views: int, key: str = "[bake] min_views", path=None,
               what: str = "texel of the mesh"):
    """An EmptyTwin when no fused value is finite (no texel seen by min_views views)."""
    if not np.isfinite(fused_value).any():
        raise EmptyTwin(f"no {what} was seen by at least {min_views} view(s) ({key}): every view's pose, camera "
                        "or settings leave the twin empty", path)
