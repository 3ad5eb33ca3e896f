"""Node materials built from scratch: an empty node tree, and a texel-exact UV image lookup."""

import bpy


def node_material(name: str, reuse: bool = False):
    """A material with an empty node tree (reuse: the existing one of that name, cleared)."""
    mat = (bpy.data.materials.get(name) if reuse else None) or bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    mat.node_tree.nodes.clear()
    return mat


def uv_texture(material, image, uv_name: str):
    """Image texture node reading `image` on UV map `uv_name`, nearest texel (values, not blends)."""
    nodes = material.node_tree.nodes
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_name
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Closest"
    material.node_tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    return tex


def emit(material, colour_socket):
    """Emission of colour_socket into the material output."""
    nodes, links = material.node_tree.nodes, material.node_tree.links
    emission = nodes.new("ShaderNodeEmission")
    links.new(colour_socket, emission.inputs["Color"])
    out = nodes.new("ShaderNodeOutputMaterial")
    links.new(emission.outputs["Emission"], out.inputs["Surface"])
    # what the add-on emits (false colours, data for a bake) is looked at, never a light on anything:
    # without this Cycles builds a light tree over every emissive triangle before it renders (11.5 s
    # of the 18 s preview of a 2-million-triangle twin)
    if getattr(material, "cycles", None) is not None:
        material.cycles.emission_sampling = "NONE"
    return emission
