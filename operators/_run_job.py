"""Shared operator plumbing: library errors become ERROR reports, never tracebacks; modal jobs end alike."""

from ..thermal_addon.base.errors import InputError, ThermalError


def run_job(operator, job):
    """Run job(); on a library error report it as an ERROR and cancel (nothing half made). Images
    the job wrote are packed before Blender records the undo step, so Undo/Redo keep their pixels."""
    try:
        message = job()
    except (InputError, ThermalError) as exc:
        operator.report({"ERROR"}, str(exc))
        return {"CANCELLED"}
    keep_images()
    if message:
        operator.report({"INFO"}, message)
    return {"FINISHED"}


def require_finite(what: str, *values):
    """An InputError unless every value is a finite number: Blender's property bounds let NaN through."""
    import math

    if not all(math.isfinite(v) for v in values):
        shown = values[0] if len(values) == 1 else tuple(values)
        raise InputError(f"{what} must be a finite number, got {shown}")


def keep_images():
    from ..thermal_addon.scene.kept_images import pack_changed

    pack_changed()


def progress_bar(context):
    """Whose progress_begin/update/end a blocking job drives: the window manager's (the cursor's
    counter in the UI). Looked up here, once, so a headless test, where those calls are silent,
    can stand in a recorder of the calls."""
    return context.window_manager


def run_with_progress(operator, context, job):
    """run_job for a blocking job(progress) that reports progress(done, total): the window's
    progress bar runs meanwhile (in percent) and is ended however the job ends."""
    wm = progress_bar(context)

    def framed():
        wm.progress_begin(0, 100)
        try:
            return job(lambda done, total, *_: wm.progress_update(int(100 * done / max(total, 1))))
        finally:
            wm.progress_end()

    return run_job(operator, framed)


def end_modal(operator, context):
    """Every modal job's ending: the panel free again first (whatever fails below), then the timer,
    the progress bar and the status text."""
    context.scene.thermal.running = False
    wm = context.window_manager
    if operator._timer is not None:
        wm.event_timer_remove(operator._timer)
        operator._timer = None
    wm.progress_end()
    if context.workspace is not None:
        context.workspace.status_text_set(None)
