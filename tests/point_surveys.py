"""The tiny survey as a point twin (its COLMAP points, or a cloud file): for the tests and the
install check, which runs in a Blender process of its own."""

TEMPLATE = """[reconstruction]
colmap = "{colmap}"
{points}[thermal]
images = "{images}"
pairing = "colmap"
format = "exr"
values = "celsius"
[bake]
target = "points"
max_incidence_deg = 89
"""


def tiny_point_survey(tiny, points=None) -> str:
    """survey.toml text over the tiny survey folder `tiny` (a Path); points: a cloud file, else the
    COLMAP model's own points."""
    return TEMPLATE.format(colmap=tiny / "colmap" / "sparse" / "0", images=tiny / "thermal",
                           points=f'points = "{points}"\n' if points else "")
