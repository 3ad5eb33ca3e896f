"""Bake Thermal Texture: modal with a progress bar and Esc to cancel in the UI, blocking headless."""

import bpy

from ..thermal_addon.scene.active import active_mesh
from ._frame import reconstruction_frame
from ._run_job import end_modal, keep_images, run_job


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
        from ..thermal_addon.bake_checks import check_min_views
        from ..thermal_addon.errors import InputError
        from ..thermal_addon.harmonise import kept_samples
        from ..thermal_addon.scene.bake import iter_bake_views
        from ..thermal_addon.scene.projectors import check_projector_images, views_from_projectors
        from ..thermal_addon.survey import BakeSettings

        s = context.scene.thermal
        # the panel greys Device out for the projection engine, which runs on the CPU: it is not asked for
        device = s.device if s.engine == "cameralight" else "CPU"
        settings = BakeSettings(resolution=s.resolution, max_incidence_deg=s.max_incidence_deg,
                                min_views=s.min_views, device=device, engine=s.engine).validated("Bake panel:")
        target = active_mesh(context)
        if not target.data.polygons:
            raise InputError(f"mesh {target.name!r} has no faces: there is nothing to bake onto")
        self._views = views_from_projectors(context.scene)
        check_min_views(s.min_views, len(self._views), key="Bake panel: Min Views")
        check_projector_images(self._views)
        self._target_name = target.name
        self._fusion = s.fusion  # the mode chosen when the bake started: the only one accumulated
        self._harmonise = s.harmonise  # likewise
        self._seconds = _capture_seconds(self._views, self._harmonise)
        self._samples = []
        keep = None
        if self._harmonise != "none":
            def keep(view, seen, idx, value, weight, cos):
                self._samples.append(kept_samples(idx, value, weight, cos))
        self._steps = iter_bake_views(context.scene, active_mesh(context), self._views, settings, on_view=keep,
                                      modes=(self._fusion,))

    def _finish(self, context, result):
        from ..thermal_addon.scene.bake_result import apply_result

        s = context.scene.thermal
        target = bpy.data.objects[self._target_name]
        if self._harmonise != "none":  # as `thermal bake` does (app/harmonised.py), from the samples kept
            from ..thermal_addon.app.harmonised import harmonise_samples, record_harmonisation
            from ..thermal_addon.shading import sample_bases

            views = [v for v, _ in self._views]
            bases = sample_bases(views, result.positions, self._samples) if self._harmonise == "shading" else None
            result.fusion, offsets, shading = harmonise_samples(self._harmonise, self._samples, result.positions,
                                                                result.fusion.modes, self._seconds, bases)
            record_harmonisation(result.views, offsets, shading)
        else:
            offsets = None
        # refuses an empty twin before anything in the scene changes
        summary = apply_result(context.scene, target, result, self._fusion, s.min_views, s.values_unit)
        if offsets is not None:
            for (_, proj), offset in zip(self._views, offsets):
                proj.data.thermal.offset = float(offset)  # shown in the Projectors panel
        if s.review_after_bake:  # the scene as the CLI's thermal_twin.blend opens: F12 renders the review
            from ..thermal_addon.scene.twin_view import make_review_ready

            make_review_ready(context.scene, target)
        s.last_result = summary
        return summary

    def execute(self, context):
        """Blocking (background mode, scripts): run every view, then show the result."""

        def job():
            self._start(context)
            while True:
                try:
                    next(self._steps)
                except StopIteration as stop:
                    return self._finish(context, stop.value)

        return run_job(self, job)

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
        from ..thermal_addon.errors import Cancelled, InputError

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


def _capture_seconds(views, mode):
    """Each projector's capture time in seconds since the first, for the modes that model the drift
    in time; None for the other modes, and when a projector has none (its image had no EXIF
    capture time): every view the bake holds is estimated without times, which only fill in the
    views that share too little with the others (harmonise.fill_offsets)."""
    from ..thermal_addon.harmonise import TIMED_MODES, capture_seconds

    if mode not in TIMED_MODES or not all(proj.data.thermal.captured_at for _, proj in views):
        return None
    return capture_seconds([proj.data.thermal.captured_at for _, proj in views])


classes = (THERMAL_OT_bake_texture,)
