"""The false-colour ramp shared by the review material and the projectors' review path."""

from ..outputs import INFERNO


def false_colour_ramp(tree, value_socket, name: str):
    """Map Range (named `name`, 0..1 by default) feeding a Color Ramp with the legend's colours.

    Returns (map range node, ramp node). The ramp's colours are the legend's sRGB values in linear
    space (^2.2), so a render's colours match the legend drawn by outputs.add_legend."""
    nodes, links = tree.nodes, tree.links
    remap = nodes.new("ShaderNodeMapRange")
    remap.name = remap.label = name
    links.new(value_socket, remap.inputs["Value"])
    ramp = nodes.new("ShaderNodeValToRGB")
    elements = ramp.color_ramp.elements
    while len(elements) < len(INFERNO):
        elements.new(0.5)
    for i, (element, rgb) in enumerate(zip(elements, INFERNO)):
        element.position = i / (len(INFERNO) - 1)
        element.color = (*(float(c) ** 2.2 for c in rgb), 1.0)
    links.new(remap.outputs["Result"], ramp.inputs["Fac"])
    return remap, ramp
