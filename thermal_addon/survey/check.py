"""`thermal check`: every problem of a survey at once, not just the first (no Blender needed)."""

from __future__ import annotations

from ..base.errors import InputError


def check_survey(path) -> tuple[object | None, list[str], list[str]]:
    """(survey or None, problems, warnings). Each names its file; warnings do not stop a bake
    (a COLMAP image whose thermal image is missing: the view is left out, and said so)."""
    from .schema import load_survey

    try:
        survey = load_survey(path)
    except InputError as exc:
        return None, [str(exc)], []  # later checks need the parsed survey
    problems: list[str] = []
    warnings: list[str] = []
    model = views = None
    try:
        from ..io.colmap import read_model

        # a survey of explicit [[sequence]] poses has no COLMAP model, and no thermal images to pair
        model = read_model(survey.colmap) if survey.colmap is not None else None
    except InputError as exc:
        problems.append(str(exc))
    if model is not None and survey.thermal_images is not None:
        try:
            from ..bake.pairing import NO_POSE, pair_views

            views, rejected = pair_views(survey, model)
            problems += [f"{survey.thermal_images / r['image']}: {r['reason']}" for r in rejected
                         if r["kind"] == NO_POSE]
            warnings += [f"{survey.colmap}: {r['image']}: {r['reason']} (left out)" for r in rejected
                         if r["kind"] != NO_POSE]
        except InputError as exc:
            problems.append(str(exc))
    if views:
        problems += _capture_time_problems(survey, views, warnings)
    for view in views or []:
        try:
            from ..io.thermal_images import read_thermal

            values = read_thermal(view.image_path, survey.format, survey.nodata,
                                  rjpeg_celsius=False)  # the size check needs no conversion
            if values.shape != (view.camera.height, view.camera.width):
                problems.append(f"{view.image_path}: image is {values.shape[1]}x{values.shape[0]}, the thermal "
                                f"camera {view.camera.width}x{view.camera.height}")
        except InputError as exc:
            problems.append(str(exc))
    if survey.mesh is not None:
        problems += _mesh_problems(survey.mesh)
    if survey.probes is not None:
        try:
            from ..radiometry.probe_fit import read_probes

            if len(read_probes(survey.probes)) < 2:
                problems.append(f"{survey.probes}: a radiometric fit needs at least 2 probes")
        except InputError as exc:
            problems.append(str(exc))
    if survey.sequences:
        from ..sequences.frames import sequence_problems

        problems += sequence_problems(survey, model)
    return survey, problems, warnings


def _mesh_problems(path) -> list[str]:
    suffix = path.suffix.lower()
    if suffix not in (".obj", ".ply", ".stl", ".glb", ".gltf"):
        return [f"{path}: unsupported mesh format {suffix!r}"]
    try:
        import trimesh

        mesh = trimesh.load(path, force="mesh", process=False)
        if len(mesh.faces) == 0:
            return [f"{path}: no faces"]
    except Exception as exc:  # trimesh raises many kinds on broken files
        return [f"{path}: not a readable mesh ({type(exc).__name__}: {exc})"]
    return []


def _capture_time_problems(survey, views, warnings: list) -> list:
    """harmonise = "smooth"/"shading": a capture-times CSV that cannot give every view's time is a
    problem. Images without times are a warning (added to `warnings`), not a problem: a bake
    estimates every view it holds without them, and thermal validate, which predicts held-out
    views from their capture time, refuses them before its bake."""
    from ..radiometry.offsets import TIMED_MODES, check_times_csv, untimed_images, untimed_message

    if survey.harmonise not in TIMED_MODES:
        return []
    try:
        check_times_csv(views, survey.harmonise, survey.capture_times)
    except InputError as exc:
        return [str(exc)]
    missing = [] if survey.capture_times is not None else untimed_images(views)
    if missing:
        warnings.append(f"{untimed_message(views, survey.harmonise, missing)}: a bake estimates every view it holds "
                        "without them (a view that shares too little with the others keeps offset 0), and thermal "
                        "validate refuses the survey (it predicts a held-out view from its capture time)")
    return []
