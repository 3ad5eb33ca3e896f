"""The sparse COLMAP points as one object whose colours render as points (geometry nodes)."""

import bpy
import numpy as np

NODE_GROUP = "Thermal Point Cloud"
MATERIAL = "Thermal Point Colour"
COLOR_ATTRIBUTE = "point_color"


def _use_nodes(idblock):
    # Blender 5.0 deprecates use_nodes (always on); 4.2-4.5 need it set.
    if bpy.app.version < (5, 0, 0) and not idblock.use_nodes:
        idblock.use_nodes = True


def point_material(txn):
    mat = bpy.data.materials.get(MATERIAL)
    if mat is not None:
        return mat
    mat = txn.track(bpy.data.materials.new(MATERIAL))
    _use_nodes(mat)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_type = "GEOMETRY"
    attr.attribute_name = COLOR_ATTRIBUTE
    emission = nodes.new("ShaderNodeEmission")
    out = nodes.new("ShaderNodeOutputMaterial")
    links.new(attr.outputs["Color"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], out.inputs["Surface"])
    return mat


def points_node_group(name: str, material, txn):
    """A geometry-nodes group drawing a mesh's vertices as points of a Radius input, in `material`
    (set on the group's "Set Material" node, also when the group is already there)."""
    group = bpy.data.node_groups.get(name)
    if group is None:
        group = txn.track(bpy.data.node_groups.new(name, "GeometryNodeTree"))
        group.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
        radius = group.interface.new_socket("Radius", in_out="INPUT", socket_type="NodeSocketFloat")
        radius.default_value = 0.01
        radius.min_value = 0.0
        group.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
        nodes, links = group.nodes, group.links
        gin = nodes.new("NodeGroupInput")
        gout = nodes.new("NodeGroupOutput")
        to_points = nodes.new("GeometryNodeMeshToPoints")
        set_material = nodes.new("GeometryNodeSetMaterial")
        set_material.name = "Set Material"
        links.new(gin.outputs["Geometry"], to_points.inputs["Mesh"])
        links.new(gin.outputs["Radius"], to_points.inputs["Radius"])
        links.new(to_points.outputs["Points"], set_material.inputs["Geometry"])
        links.new(set_material.outputs["Geometry"], gout.inputs["Geometry"])
    group.nodes["Set Material"].inputs["Material"].default_value = material
    return group


def point_node_group(txn):
    return points_node_group(NODE_GROUP, point_material(txn), txn)


def srgb_to_linear(rgb8: np.ndarray) -> np.ndarray:
    c = rgb8.astype(np.float32) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def create_point_cloud(name, xyz, rgb8, collection, txn, radius=0.01, error=None):
    mesh = txn.track(bpy.data.meshes.new(name))
    mesh.vertices.add(len(xyz))
    mesh.vertices.foreach_set("co", np.asarray(xyz, dtype=np.float32).ravel())
    colour = mesh.color_attributes.new(COLOR_ATTRIBUTE, "FLOAT_COLOR", "POINT")
    rgba = np.ones((len(xyz), 4), dtype=np.float32)
    rgba[:, :3] = srgb_to_linear(np.asarray(rgb8))
    colour.data.foreach_set("color", rgba.ravel())
    if error is not None:
        attr = mesh.attributes.new("reprojection_error", "FLOAT", "POINT")
        attr.data.foreach_set("value", np.asarray(error, dtype=np.float32))
    mesh.update()
    obj = txn.track(bpy.data.objects.new(name, mesh))
    collection.objects.link(obj)
    obj.hide_render = True  # the sparse points guide the eye in the viewport; in a render they hide the twin
    mod = obj.modifiers.new("Points", "NODES")
    mod.node_group = point_node_group(txn)
    radius_id = mod.node_group.interface.items_tree["Radius"].identifier
    mod[radius_id] = float(radius)
    return obj
