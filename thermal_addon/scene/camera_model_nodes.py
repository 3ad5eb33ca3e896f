"""The shared shader node group "Thermal Camera Model": light-frame direction -> thermal pixel.

It implements generic_model.py's formula (every COLMAP model) in Math nodes. Inputs are the
direction (Texture Coordinate > Normal inside a spot light's tree: unit vector from the light to
the shaded point in the light's own frame, -Z forward, +Y up) and the generic parameters; outputs
are the image UV for an Image Texture node (Blender images: v = 0 at the bottom row), the COLMAP
pixel coordinates and Inside (1 inside the image frame and in front of the camera, else 0).
"""

import math

import bpy

from ..camera.generic import INPUT_NAMES
from .node_math import NodeMath

GROUP_NAME = "Thermal Camera Model"
VERSION = 2  # bump when the formula changes: an existing group of an older version is rebuilt


def camera_model_group():
    group = bpy.data.node_groups.get(GROUP_NAME)
    if group is not None and group.get("thermal_version") == VERSION:
        return group
    if group is None:
        group = bpy.data.node_groups.new(GROUP_NAME, "ShaderNodeTree")
    else:
        group.nodes.clear()
        group.interface.clear()
    group["thermal_version"] = VERSION
    _build(group)
    return group


def _build(group):
    iface = group.interface
    iface.new_socket("Direction", in_out="INPUT", socket_type="NodeSocketVector")
    for name in INPUT_NAMES:
        iface.new_socket(name, in_out="INPUT", socket_type="NodeSocketFloat")
    for name, kind in (("UV", "NodeSocketVector"), ("Pixel X", "NodeSocketFloat"), ("Pixel Y", "NodeSocketFloat"),
                       ("Inside", "NodeSocketFloat")):
        iface.new_socket(name, in_out="OUTPUT", socket_type=kind)
    nodes = group.nodes
    gin = nodes.new("NodeGroupInput")
    gin.location = (-600, 0)
    gout = nodes.new("NodeGroupOutput")
    gout.location = (3000, 0)
    sep = nodes.new("ShaderNodeSeparateXYZ")
    sep.location = (-400, 200)
    group.links.new(gin.outputs["Direction"], sep.inputs[0])
    p = {name: gin.outputs[name] for name in INPUT_NAMES}
    m = NodeMath(group, x0=-200)

    # light frame (-Z forward, +Y up) -> COLMAP camera frame (z forward, y down)
    dx = sep.outputs[0]
    dy = m.mul(sep.outputs[1], -1.0)
    dz = m.mul(sep.outputs[2], -1.0)
    front = m.greater(dz, 1e-9)
    dz_safe = m.maximum(dz, 1e-9)
    u, v = m.div(dx, dz_safe), m.div(dy, dz_safe)
    r2 = m.madd(u, u, m.mul(v, v))
    r = m.maximum(m.sqrt(r2), 1e-12)

    # fisheye kinds work on theta-scaled coordinates
    is_fisheye = m.equals(p["kind"], 1.0)
    theta_scale = m.select(is_fisheye, m.div(m.atan(r), r), 1.0)
    qu, qv = m.mul(u, theta_scale), m.mul(v, theta_scale)
    q2 = m.madd(qu, qu, m.mul(qv, qv))

    num = m.poly(q2, [p["a1"], p["a2"], p["a3"], p["a4"], p["a5"], p["a6"]])
    den = m.poly(q2, [p["b1"], p["b2"], p["b3"]])
    rad = m.div(num, den)
    tar = p["tangential_after_radial"]
    bu = m.select(tar, m.mul(rad, qu), qu)
    bv = m.select(tar, m.mul(rad, qv), qv)
    b2 = m.madd(bu, bu, m.mul(bv, bv))
    b4 = m.mul(b2, b2)
    two_bu_bv = m.mul(2.0, m.mul(bu, bv))
    xd_poly = m.add(
        m.add(m.mul(rad, qu), m.mul(p["p1"], two_bu_bv)),
        m.add(m.mul(p["p2"], m.madd(2.0, m.mul(bu, bu), b2)), m.madd(p["sx1"], b2, m.mul(p["sx2"], b4))),
    )
    yd_poly = m.add(
        m.add(m.mul(rad, qv), m.mul(p["p2"], two_bu_bv)),
        m.add(m.mul(p["p1"], m.madd(2.0, m.mul(bv, bv), b2)), m.madd(p["sy1"], b2, m.mul(p["sy2"], b4))),
    )

    # purely radial kinds: xd = u * factor(r)
    omega = p["e1"]
    fov = m.div(m.atan(m.mul(m.mul(2.0, r), m.tan(m.mul(omega, 0.5)))), m.mul(r, m.maximum(omega, 1e-9)))
    fov = m.select(m.greater(omega, 1e-6), fov, 1.0)
    disc = m.sub(1.0, m.mul(4.0, m.mul(p["e1"], r2)))
    division = m.div(2.0, m.add(1.0, m.sqrt(m.maximum(disc, 0.0))))
    division_ok = m.greater(disc, -1e-12)
    eucm = m.div(1.0, m.madd(p["e1"], m.sqrt(m.madd(p["e2"], r2, 1.0)), m.sub(1.0, p["e1"])))
    factor = m.select(m.equals(p["kind"], 2.0), fov, m.select(m.equals(p["kind"], 3.0), division, eucm))
    is_poly = m.less(p["kind"], 1.5)
    xd = m.select(is_poly, xd_poly, m.mul(u, factor))
    yd = m.select(is_poly, yd_poly, m.mul(v, factor))
    px = m.madd(p["fx"], xd, p["cx"])
    py = m.madd(p["fy"], yd, p["cy"])
    valid = m.mul(front, m.select(m.equals(p["kind"], 3.0), division_ok, 1.0))

    # equirectangular: azimuth and elevation of the direction itself
    is_equi = m.equals(p["kind"], 5.0)
    horizontal = m.sqrt(m.madd(dx, dx, m.mul(dz, dz)))
    ex = m.mul(m.add(m.div(m.atan2(dx, dz), 2.0 * math.pi), 0.5), p["width"])
    ey = m.mul(m.sub(0.5, m.div(m.atan2(m.mul(dy, -1.0), horizontal), math.pi)), p["height"])
    px = m.select(is_equi, ex, px)
    py = m.select(is_equi, ey, py)
    valid = m.select(is_equi, 1.0, valid)

    inside = m.mul(
        m.mul(valid, m.mul(m.less(-1e-9, px), m.less(px, p["width"]))),
        m.mul(m.less(-1e-9, py), m.less(py, p["height"])),
    )
    combine = nodes.new("ShaderNodeCombineXYZ")
    combine.location = (2800, 200)
    group.links.new(m.div(px, p["width"]), combine.inputs[0])
    group.links.new(m.sub(1.0, m.div(py, p["height"])), combine.inputs[1])
    group.links.new(combine.outputs[0], gout.inputs["UV"])
    group.links.new(px, gout.inputs["Pixel X"])
    group.links.new(py, gout.inputs["Pixel Y"])
    group.links.new(inside, gout.inputs["Inside"])
