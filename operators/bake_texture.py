"""Bake Thermal Texture: modal with a progress bar and Esc to cancel in the UI, blocking headless."""

import bpy

from ..thermal_addon.scene.active import active_mesh
from ._frame import reconstruction_frame
from ._run_job import end_modal, keep_images, run_with_progress


class THERMAL_OT_bake_texture(bpy.types.Operator):
    """Bake every thermal projector onto the active mesh with Cycles and fuse the views into a float texture
    (harmonising the views' offsets first when the Bake panel asks for it)"""

    bl_idname = "thermal.bake_texture"
    bl_label = "Bake Thermal Texture"
    # One undo step: the baked images are packed before Blender records it (kept_images), so Undo
    # past the bake restores the scene before it, and Redo brings the bake back whole.
    bl_options = {"REGISTER", "UNDO"}

    _timer = None
    _steps = None

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        from ..thermal_addon.scene.projectors import projectors

        if context.scene.thermal.running:
            cls.poll_message_set("A bake or survey job is running (Survey panel > Reset if it crashed)")
            return False
        if active_mesh(context) is None:
            cls.poll_message_set("Select the mesh to bake onto")
            return False
        if not projectors(context.scene):
            cls.poll_message_set("No thermal projectors: Add Thermal Projectors first")
            return False
        return True

    def _start(self, context):
        from ..thermal_addon.app.bake_run import bake_steps
        from ..thermal_addon.bake.checks import check_min_views
        from ..thermal_addon.base.errors import InputError
        from ..thermal_addon.scene.projectors import (
            check_projector_images,
            projector_capture_seconds,
            views_from_projectors,
        )
        from ..thermal_addon.scene.properties import panel_bake_settings

        s = context.scene.thermal
        settings = panel_bake_settings(s)
        target = active_mesh(context)
        if not target.data.polygons:
            raise InputError(f"mesh {target.name!r} has no faces: there is nothing to bake onto")
        self._views = views_from_projectors(context.scene)
        check_min_views(s.min_views, len(self._views), key="Bake panel: Min Views")
        check_projector_images(self._views)
        self._target_name = target.name
        self._fusion = s.fusion  # the mode chosen when the bake started: the only one accumulated
        # the projectors' own capture times (their images may be packed); None when one has none
        seconds = projector_capture_seconds(self._views, s.harmonise)
        self._steps = bake_steps(context.scene, target, self._views, settings, s.harmonise, seconds,
                                 modes=(self._fusion,))

    def _finish(self, context, outcome):
        from ..thermal_addon.scene.bake_result import apply_result

        result, warnings = outcome
        s = context.scene.thermal
        target = bpy.data.objects[self._target_name]
        # refuses an empty twin before anything in the scene changes
        summary = apply_result(context.scene, target, result, self._fusion, s.min_views, s.values_unit)
        for message in warnings:  # what `thermal bake` prints, in the Info log
            self.report({"WARNING"}, message)
        if s.review_after_bake:  # the scene as the CLI's thermal_twin.blend opens: F12 renders the review
            from ..thermal_addon.scene.twin_view import make_review_ready

            make_review_ready(context.scene, target)
        s.last_result = summary
        return summary

    def execute(self, context):
        """Blocking (background mode, scripts): run every view, then show the result."""

        def job(progress):
            self._start(context)
            while True:
                try:
                    done, total, _ = next(self._steps)
                except StopIteration as stop:
                    return self._finish(context, stop.value)
                progress(done, total)  # a script's bake in the UI shows the views done, as the modal one does

        return run_with_progress(self, context, job)

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        try:
            self._start(context)
        except Exception as exc:  # bad input before anything ran
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        wm = context.window_manager
        context.scene.thermal.running = True
        context.scene.thermal.progress = 0.0
        self._timer = wm.event_timer_add(0.05, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, len(self._views))
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        """One view per timer tick. Every way out (done, Esc, any error) ends the job: the timer,
        the progress bar and the scene's `running` flag, which would otherwise lock the panel."""
        from ..thermal_addon.base.errors import Cancelled, InputError

        if event.type not in ("ESC", "TIMER"):
            return {"PASS_THROUGH"}
        try:
            if event.type == "ESC":
                self._steps.throw(Cancelled("cancelled"))
            done, total, elapsed = next(self._steps)
        except Cancelled:
            self._end(context)
            self.report({"WARNING"}, "Bake cancelled; the scene is as it was")
            return {"CANCELLED"}
        except StopIteration as stop:
            result = stop.value
        except Exception as exc:  # the generator restored the scene before raising
            self._end(context)
            self.report({"ERROR"}, f"Bake failed: {exc}")
            return {"CANCELLED"}
        else:
            context.scene.thermal.progress = done / total
            context.window_manager.progress_update(done)
            eta = elapsed / done * (total - done)
            context.workspace.status_text_set(f"Thermal bake: view {done}/{total}, ETA {eta:.0f} s (Esc cancels)")
            return {"RUNNING_MODAL"}
        try:
            summary = self._finish(context, result)
        except InputError as exc:  # what the headless bake refuses too (an empty twin)
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        except Exception as exc:
            self.report({"ERROR"}, f"Bake failed while showing the result: {exc}")
            return {"CANCELLED"}
        finally:
            self._end(context)
        keep_images()
        self.report({"INFO"}, summary)
        return {"FINISHED"}

    def _end(self, context):
        end_modal(self, context)


classes = (THERMAL_OT_bake_texture,)
