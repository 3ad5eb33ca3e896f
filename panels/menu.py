"""The "Thermal Twin" menu in the 3D View header: every operator of the extension in a menu, so
that F3 (which searches menus since Blender 2.90) finds the ones that are otherwise only panel
buttons. Sub-menus follow the sidebar's panels."""

import bpy

# (sub-menu label, operators in the order the work goes); every registered thermal.* operator is
# in exactly one (tests/test_blender_session.py checks it)
SECTIONS = (
    ("Survey", ("thermal.new_survey_from_images", "thermal.add_projectors", "thermal.import_colmap",
                "thermal.import_mesh", "thermal.import_point_twin", "thermal.set_active_camera",
                "thermal.place_in_crs", "thermal.back_to_reconstruction", "thermal.write_ortho")),
    ("Projectors", ("thermal.solo_projector", "thermal.apply_rig_to_all", "thermal.write_camera_rig")),
    ("Calibration", ("thermal.add_probe", "thermal.remove_probe", "thermal.fit_radiometry",
                     "thermal.apply_radiometry", "thermal.write_radiometry", "thermal.add_correspondence_point",
                     "thermal.pick_correspondence_pixel", "thermal.solve_thermal_pose",
                     "thermal.refine_thermal_camera", "thermal.solve_thermal_rig")),
    ("Bake", ("thermal.bake_texture", "thermal.bake_point_twin", "thermal.reset_job_state")),
    ("Components", ("thermal.tag_by_material", "thermal.tag_by_object", "thermal.tag_by_obj_groups",
                    "thermal.tag_from_ifc", "thermal.assign_faces", "thermal.add_component",
                    "thermal.remove_component", "thermal.inspect_components", "thermal.frame_anomaly",
                    "thermal.point_profile", "thermal.write_report")),
    ("Review", ("thermal.make_review_ready",)),
    ("Sequences", ("thermal.map_sequences", "thermal.add_sequence_twin", "thermal.sequence_snapshot")),
)


def _section_menu(label, idnames):
    def draw(self, context):
        for idname in idnames:
            self.layout.operator(idname)

    name = f"VIEW3D_MT_thermal_{label.lower()}"
    return type(name, (bpy.types.Menu,), {"bl_idname": name, "bl_label": label, "draw": draw,
                                           "__doc__": f"Thermal Twin: {label}"})


SECTION_MENUS = tuple(_section_menu(label, idnames) for label, idnames in SECTIONS)


class VIEW3D_MT_thermal_twin(bpy.types.Menu):
    """Thermal Twin: every operator, by stage"""

    bl_idname = "VIEW3D_MT_thermal_twin"
    bl_label = "Thermal Twin"

    def draw(self, context):
        for menu in SECTION_MENUS:
            self.layout.menu(menu.bl_idname)


def draw_header(self, context):
    self.layout.menu(VIEW3D_MT_thermal_twin.bl_idname)


classes = SECTION_MENUS + (VIEW3D_MT_thermal_twin,)
