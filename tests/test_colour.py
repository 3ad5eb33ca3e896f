"""One false colour everywhere: matplotlib's inferno (and its siblings) bin for bin in the legend,
preview.png, the GLB, the report and Blender's review material."""

import numpy as np
import pytest

from thermal_twin.thermal_addon.io import colormaps


@pytest.mark.parametrize("name", colormaps.NAMES)
def test_tables_and_lookup_are_matplotlibs(name):
    from matplotlib import colormaps as mpl
    from matplotlib.colors import Normalize

    cmap = mpl[name]
    assert np.abs(colormaps.table(name) - cmap(np.arange(256))[:, :3]).max() < 1e-8
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.uniform(-5, 25, 5000), [0.0, 20.0, 10.0, -1e9, 1e9], np.linspace(0, 20, 257)])
    theirs = cmap(Normalize(0.0, 20.0)(values))[:, :3]
    assert np.abs(colormaps.false_colour(values, 0.0, 20.0, name) - theirs).max() < 1e-12
    # the bytes (the GLB's texture, the point cloud's colours): matplotlib's colours to 8 bits the
    # way Blender rounds a float pixel, NaN mid grey, in RGB or OpenCV's BGR order
    values[::7] = np.nan
    theirs = np.floor(cmap(Normalize(0.0, 20.0)(values))[:, :3] * 255 + 0.5)
    theirs[np.isnan(values)] = 128
    got = colormaps.false_colour_bytes(values.reshape(-1, 1), 0.0, 20.0, name)
    assert got.dtype == np.uint8 and got.shape == (len(values), 1, 3)
    assert np.array_equal(got[:, 0], theirs)
    assert np.array_equal(colormaps.false_colour_bytes(values, 0.0, 20.0, name, bgr=True), theirs[:, ::-1])


def test_srgb_transfer_functions_are_inverse_and_standard():
    c = np.linspace(0, 1, 1001)
    assert np.abs(colormaps.linear_to_srgb(colormaps.srgb_to_linear(c)) - c).max() < 1e-12
    assert colormaps.srgb_to_linear(0.5) == pytest.approx(0.21404114, abs=1e-8)  # IEC 61966-2-1


@pytest.mark.blender
@pytest.mark.parametrize("name", ["inferno", "viridis"])
def test_blenders_review_render_shows_the_legends_colours(blender, name):
    """A plane whose texture holds 64 values in 64 columns (4 texels each, so the texture's own
    interpolation cannot reach a column's middle), each value in the middle of one of the 256
    bins, rendered top-down through the review material: every column shows its bin's colour, to
    one 8-bit step."""
    from thermal_twin.thermal_addon.scene import review

    blender.context.scene.thermal.colormap = name
    blender.ops.mesh.primitive_plane_add(size=2.0)
    plane = blender.context.active_object
    columns = 64
    values = (4 * np.arange(columns) + 1.5) / 256 * 30.0 - 5.0  # -5..25: the middle of bins 1, 5, 9, ...
    texture = np.repeat(np.repeat(values, 4)[None, :], 8, axis=0).astype(np.float32)
    image = review.float_image("Thermal Temperature", texture)
    review.show_review(plane, image, -5.0, 25.0, plane.data.uv_layers.active.name)
    cam = blender.data.objects.new("cam", blender.data.cameras.new("cam"))
    blender.context.scene.collection.objects.link(cam)
    cam.location = (0.0, 0.0, 2.0)
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 2.0
    rendered = review.render_preview(blender.context.scene, plane, cam, width=columns * 4, height=32)
    got = np.rint(rendered[16, 1::4] * 255)  # the middle of each column (pixels 1, 2 of its 4)
    expect = np.rint(colormaps.false_colour(values, -5.0, 25.0, name) * 255)
    assert np.abs(got - expect).max() <= 1, np.abs(got - expect).max()


@pytest.mark.blender
def test_the_review_is_no_light_and_the_preview_leaves_materials_as_they_were(blender):
    """The review material is looked at, never sampled as a light (Cycles would build a light tree
    over every triangle of the twin first: 11.5 s of a 2-million-triangle preview); a material
    of ours saved before it said so renders the preview without one too, and keeps its setting."""
    from thermal_twin.thermal_addon.scene import review

    blender.ops.mesh.primitive_plane_add(size=2.0)
    plane = blender.context.active_object
    image = review.float_image("Thermal Temperature", np.full((8, 8), 3.0, np.float32))
    review.show_review(plane, image, 0.0, 10.0, plane.data.uv_layers.active.name)
    material = blender.data.materials[review.REVIEW_MATERIAL]
    assert material.cycles.emission_sampling == "NONE"
    material.cycles.emission_sampling = "AUTO"  # as an older twin's
    seen = []
    blender.app.handlers.render_pre.append(lambda *_: seen.append(material.cycles.emission_sampling))
    try:
        cam = blender.data.objects.new("cam", blender.data.cameras.new("cam"))
        blender.context.scene.collection.objects.link(cam)
        cam.location = (0.0, 0.0, 2.0)
        review.render_preview(blender.context.scene, plane, cam, width=16, height=16)
    finally:
        blender.app.handlers.render_pre.pop()
    assert seen == ["NONE"] and material.cycles.emission_sampling == "AUTO"
