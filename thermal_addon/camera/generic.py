"""Every COLMAP camera model as one generic forward model with fixed inputs.

The projector's node group ("Thermal Camera Model") implements this single formula in shader
nodes, so one node group serves every model; `generic_inputs()` maps a Camera's parameters onto
its inputs and `project_generic()` is the same formula in numpy, tested against cameras.py.

Kinds: 0 perspective (rational radial + tangential + thin prism), 1 fisheye (the same on
theta-scaled coordinates), 2 FOV, 3 division, 4 EUCM, 5 equirectangular.
  rho^2 = |q|^2, with q = (u, v) or its theta-scaled version for fisheye kinds
  rad   = (1 + a1 rho^2 + ... + a6 rho^12) / (1 + b1 rho^2 + b2 rho^4 + b3 rho^6)
  b     = q (tangential on undistorted coordinates) or rad * q (tangential_after_radial)
  xd    = rad q_x + 2 p1 b_x b_y + p2 (|b|^2 + 2 b_x^2) + sx1 |b|^2 + sx2 |b|^4   (y alike)
"""

from __future__ import annotations

import numpy as np

from .models import Camera

INPUT_NAMES = (
    "kind", "tangential_after_radial", "fx", "fy", "cx", "cy", "width", "height",
    "a1", "a2", "a3", "a4", "a5", "a6", "b1", "b2", "b3", "p1", "p2", "sx1", "sx2", "sy1", "sy2", "e1", "e2",
)


def generic_inputs(camera: Camera) -> dict[str, float]:
    g = dict.fromkeys(INPUT_NAMES, 0.0)
    g["width"], g["height"] = float(camera.width), float(camera.height)
    name, e = camera.model, list(camera.extra)
    if name == "EQUIRECTANGULAR":
        g["kind"] = 5.0
        return g
    g["fx"], g["fy"] = camera.focal
    g["cx"], g["cy"] = camera.principal_point
    if name in ("SIMPLE_RADIAL", "RADIAL"):
        g.update(zip(("a1", "a2"), e))
    elif name == "OPENCV":
        g["a1"], g["a2"], g["p1"], g["p2"] = e
    elif name == "FULL_OPENCV":
        g["a1"], g["a2"], g["p1"], g["p2"], g["a3"], g["b1"], g["b2"], g["b3"] = e
    elif name in ("OPENCV_FISHEYE", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "SIMPLE_FISHEYE", "FISHEYE"):
        g["kind"] = 1.0
        g.update(zip(("a1", "a2", "a3", "a4"), e))
    elif name == "THIN_PRISM_FISHEYE":
        g["kind"] = 1.0
        k1, k2, p1, p2, k3, k4, sx1, sy1 = e
        g.update(a1=k1, a2=k2, a3=k3, a4=k4, p1=p1, p2=p2, sx1=sx1, sy1=sy1)
    elif name == "RAD_TAN_THIN_PRISM_FISHEYE":
        g["kind"], g["tangential_after_radial"] = 1.0, 1.0
        g.update(zip(("a1", "a2", "a3", "a4", "a5", "a6"), e[:6]))
        p0, p1, s0, s1, s2, s3 = e[6:]
        g.update(p1=p1, p2=p0, sx1=s0, sx2=s1, sy1=s2, sy2=s3)
    elif name == "FOV":
        g["kind"], g["e1"] = 2.0, e[0]
    elif name in ("SIMPLE_DIVISION", "DIVISION"):
        g["kind"], g["e1"] = 3.0, e[0]
    elif name == "EUCM":
        g["kind"], g["e1"], g["e2"] = 4.0, e[0], e[1]
    elif name not in ("SIMPLE_PINHOLE", "PINHOLE"):
        raise ValueError(f"no generic mapping for {name}")
    return {k: float(v) for k, v in g.items()}


def project_generic(g: dict, directions) -> tuple[np.ndarray, np.ndarray]:
    """Directions in the COLMAP camera frame -> (pixels (N, 2), inside-image flag), like the nodes."""
    d = np.asarray(directions, dtype=np.float64)
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    w, h = g["width"], g["height"]
    if g["kind"] == 5.0:
        x = (np.arctan2(dx, dz) / (2 * np.pi) + 0.5) * w
        y = (0.5 - np.arctan2(-dy, np.hypot(dx, dz)) / np.pi) * h
        px = np.stack([x, y], axis=1)
        return px, _inside(px, w, h, np.ones(len(d), bool))
    front = dz > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = dx / dz, dy / dz
        r2 = u * u + v * v
        r = np.sqrt(r2)
        if g["kind"] == 1.0:
            s = np.where(r > 1e-12, np.arctan(r) / np.maximum(r, 1e-12), 1.0)
            u, v = u * s, v * s
            r2 = u * u + v * v
            r = np.sqrt(r2)
        if g["kind"] in (0.0, 1.0):
            num = 1 + r2 * (g["a1"] + r2 * (g["a2"] + r2 * (g["a3"] + r2 * (g["a4"] + r2 * (g["a5"] + r2 * g["a6"])))))
            rad = num / (1 + r2 * (g["b1"] + r2 * (g["b2"] + r2 * g["b3"])))
            bx, by = (rad * u, rad * v) if g["tangential_after_radial"] else (u, v)
            rb2 = bx * bx + by * by
            xd = rad * u + 2 * g["p1"] * bx * by + g["p2"] * (rb2 + 2 * bx * bx) + g["sx1"] * rb2 + g["sx2"] * rb2 * rb2
            yd = rad * v + 2 * g["p2"] * bx * by + g["p1"] * (rb2 + 2 * by * by) + g["sy1"] * rb2 + g["sy2"] * rb2 * rb2
        else:
            if g["kind"] == 2.0:
                om = g["e1"]
                rr = np.maximum(r, 1e-9)
                factor = np.arctan(2 * rr * np.tan(om / 2)) / (rr * om) if abs(om) > 1e-6 else np.ones_like(r)
            elif g["kind"] == 3.0:
                disc = 1 - 4 * g["e1"] * r2
                front &= disc >= 0
                factor = 2 / (1 + np.sqrt(np.maximum(disc, 0)))
            else:
                alpha, beta = g["e1"], g["e2"]
                factor = 1 / (alpha * np.sqrt(beta * r2 + 1) + (1 - alpha))
            xd, yd = u * factor, v * factor
        px = np.stack([g["fx"] * xd + g["cx"], g["fy"] * yd + g["cy"]], axis=1)
    return px, _inside(px, w, h, front)


def _inside(px, w, h, ok):
    with np.errstate(invalid="ignore"):
        return ok & (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
