"""Shared operator plumbing: library errors become ERROR reports, never tracebacks."""

from ..thermal_addon.errors import InputError, ThermalError


def run_job(operator, job):
    """Run job(); on a library error report it as an ERROR and cancel (nothing half made)."""
    try:
        message = job()
    except (InputError, ThermalError) as exc:
        operator.report({"ERROR"}, str(exc))
        return {"CANCELLED"}
    if message:
        operator.report({"INFO"}, message)
    return {"FINISHED"}
