"""`thermal init` and New Survey from Images, composed once: a survey from a folder of images.

Two steps, because the Blender operator runs the first in a worker thread (the structure from
motion touches no Blender data) and the second on the main thread: plan_init checks the request
and plans the survey (SfM, terrain, settings); write_init writes survey.toml atomically and checks
it as `thermal check` does. The doors then bake (CLI, --bake) or add the projectors (the operator).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..base.errors import InputError
from ..io.outputs import atomic_path, check_output_folder
from .requests import InitRequest


@dataclass
class InitResult:
    survey: Path
    problems: list
    warnings: list
    notes: list
    reconstruction: dict

    @property
    def bake_command(self) -> str:
        return f"thermal bake {self.survey} --out {self.survey.parent / 'twin'}"

    def summary(self) -> dict:
        return {"survey": str(self.survey), "ok": not self.problems, "problems": self.problems,
                "warnings": self.warnings, "notes": self.notes, "bake_command": self.bake_command,
                "reconstruction": self.reconstruction}


def plan_init(request: InitRequest, progress=None):
    """The survey's plan (survey.init.plan_survey), after the request's checks: a survey already in
    request.out (unless force), an output folder that cannot take files, a --colmap or --mesh that
    is not there. progress(text) after each stage."""
    from ..survey.init import plan_survey

    out = Path(request.out)
    survey_path = out / "survey.toml"
    if survey_path.exists() and not request.force:
        raise InputError("a survey is already here (edit it, or write a new one with --force, or the Overwrite box)",
                         survey_path)
    check_output_folder(out)
    for given, label in ((request.colmap, "--colmap"), (request.mesh, "--mesh")):
        if given and not Path(given).exists():
            raise InputError(f"{label}: not found", Path(given))
    if request.mesh and request.surface != "auto":
        raise InputError(f"--surface {request.surface} makes the mesh, --mesh gives one: not both")
    return plan_survey(request.images, out, request.colmap, request.mesh, request.matcher, progress=progress,
                       surface=request.surface)


def write_init(request: InitRequest, plan) -> InitResult:
    """survey.toml written (atomically) from the plan, then checked: its problems and warnings."""
    from ..survey.check import check_survey
    from ..survey.init import survey_text

    out = Path(request.out)
    survey_path = out / "survey.toml"
    with atomic_path(survey_path) as tmp:
        tmp.write_text(survey_text(plan, out))
    _, problems, warnings = check_survey(survey_path)
    return InitResult(survey_path, list(problems), list(warnings), list(plan.notes), plan.reconstruction)
