"""New Survey from Images: what `thermal init` does, as a job with a progress bar, then the projectors.

The structure from motion runs in a worker thread (it touches no Blender data); the modal timer
shows its stages and Esc stops it after the stage under way (pycolmap cannot be interrupted
inside one). Headless (background mode, scripts) it runs blocking.
"""

import threading
from pathlib import Path

import bpy
from bpy.props import BoolProperty, StringProperty

from ._frame import reconstruction_frame
from ._run_job import end_modal, run_job

# inventory, features, matching, mapping, terrain; then a nadir flight's dense surface: its start,
# its pictures, each quarter of its stereo pairs and its cells
_STAGES = 11


class THERMAL_OT_new_survey_from_images(bpy.types.Operator):
    """Make a survey from a folder of thermal images (structure from motion, terrain mesh, a commented
    survey.toml), then add its cameras, mesh and thermal projectors to the scene"""

    bl_idname = "thermal.new_survey_from_images"
    bl_label = "New Survey from Images"
    bl_options = {"REGISTER", "UNDO"}

    directory: StringProperty(name="Images", subtype="DIR_PATH", description="Folder of thermal images")
    out: StringProperty(name="Survey Folder", subtype="DIR_PATH",
                        description="Where survey.toml and the reconstruction go (default: next to the images)")
    overwrite: BoolProperty(name="Overwrite", default=False, description="Replace a survey.toml already there")

    _timer = None

    @classmethod
    def poll(cls, context):
        if not reconstruction_frame(cls, context):
            return False
        if context.scene.thermal.running:
            cls.poll_message_set("A bake or survey job is running (Survey panel > Reset if it crashed)")
            return False
        return True

    def _request(self):
        from ..thermal_addon.app.requests import InitRequest

        images = Path(bpy.path.abspath(self.directory))
        out = Path(bpy.path.abspath(self.out)) if self.out else images.parent / f"{images.name}_twin"
        return InitRequest(images, out, force=self.overwrite)

    def _finish(self, context, request, plan):
        from ..thermal_addon.app.init_run import write_init
        from ..thermal_addon.app.open_survey import open_survey
        from ..thermal_addon.base.errors import InputError

        result = write_init(request, plan)
        if result.problems:
            raise InputError(f"the survey was written, but check finds a problem: {result.problems[0]}", result.survey)
        opened = open_survey(context.scene, context.view_layer, result.survey, set_path=True)  # as Add Projectors
        for message in result.warnings + opened.warnings:  # what `thermal init` prints, in the Info log
            self.report({"WARNING"}, message)
        return f"New survey {result.survey}: {opened.summary}"

    def execute(self, context):
        """Blocking headless; in the UI (after the folder browser) the modal job with progress."""
        if not bpy.app.background and context.window is not None:
            return self._start(context)
        from ..thermal_addon.app.init_run import plan_init

        request = self._request()
        return run_job(self, lambda: self._finish(context, request, plan_init(request)))

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def _start(self, context):
        from ..thermal_addon.app.init_run import plan_init

        request = self._request()
        self._state = {"stage": 0, "text": "looking at the images", "plan": None, "error": None, "stop": False}

        def say(text):
            if self._state["stop"]:
                raise InterruptedError("stopped")
            self._state["stage"] += 1
            self._state["text"] = text

        def work():
            try:
                self._state["plan"] = plan_init(request, progress=say)
            except BaseException as exc:  # handed to the main thread, which reports it
                self._state["error"] = exc

        self._init_request = request
        self._thread = threading.Thread(target=work, daemon=True)
        self._thread.start()
        wm = context.window_manager
        context.scene.thermal.running = True
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, _STAGES)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._state["stop"] = True
            context.workspace.status_text_set("New survey: stopping after the current stage...")
            return {"RUNNING_MODAL"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if self._thread.is_alive():
            context.window_manager.progress_update(min(self._state["stage"], _STAGES))
            context.workspace.status_text_set(f"New survey: {self._state['text']} (Esc stops)")
            return {"RUNNING_MODAL"}
        self._end(context)
        error = self._state["error"]
        if isinstance(error, InterruptedError):
            self.report({"WARNING"}, "New survey stopped; nothing was added to the scene")
            return {"CANCELLED"}
        if error is not None:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        return run_job(self, lambda: self._finish(context, self._init_request, self._state["plan"]))

    def _end(self, context):
        end_modal(self, context)


classes = (THERMAL_OT_new_survey_from_images,)
