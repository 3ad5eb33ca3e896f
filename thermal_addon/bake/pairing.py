"""Thermal views of a survey: each thermal image paired with its COLMAP image and given its pose.

thermal_from_world = thermal_from_rgb o rgb_from_world (DESIGN.md, Rig). With pairing = "colmap"
the COLMAP images are the thermal images and the rig is the identity.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from ..base.conventions import Rigid3
from ..base.errors import InputError
from ..camera.models import Camera
from ..io.colmap import ColmapModel
from ..io.thermal_images import EXTENSIONS

NO_POSE = "thermal image without a COLMAP pose"  # a problem for check (the survey names the images)
MISSING_THERMAL = "COLMAP image without its thermal image"  # a warning unless missing_images = "error"


@dataclass(frozen=True)
class ThermalView:
    index: int
    name: str  # the thermal image's stem
    image_path: Path
    camera: Camera
    thermal_from_world: Rigid3
    colmap_image: str
    colmap_image_id: int


def parse_shard(spec: str | None, n: int) -> slice:
    """The views of `--views A:B` (A..B-1) out of n; the whole range when spec is empty."""
    if not spec:
        return slice(0, n)
    try:
        a, b = spec.split(":")
        start, stop = int(a or 0), int(b or n)
    except ValueError:
        raise InputError(f"--views takes A:B (a range of view indices), got {spec!r}") from None
    if not 0 <= start < stop:
        raise InputError(f"--views {spec}: need 0 <= A < B")
    if start >= n:
        raise InputError(f"--views {spec}: the survey has {n} views (0:{n})")
    return slice(start, min(stop, n))


def _thermal_files(folder: Path) -> tuple[dict[str, Path], dict[str, str]]:
    """{stem: image file} of the folder, and {stem: why not} for entries with an image's name that
    are no image file (a folder, a broken link, a link loop)."""
    files, unusable = {}, {}
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() not in EXTENSIONS:
            continue
        if p.is_file():
            if p.stem in files:
                raise InputError(f"two thermal images share the stem {p.stem!r}", folder)
            files[p.stem] = p
        else:
            unusable[p.stem] = (f"{p.name} is a folder, not an image" if p.is_dir()
                                else f"{p.name} is a broken link" if p.is_symlink() else f"{p.name} is not a file")
    if not files:
        raise InputError("no thermal images (png, tif, exr, npy, jpg) in the folder", folder)
    return files, unusable


def pair_views(survey, model: ColmapModel) -> tuple[list[ThermalView], list[dict]]:
    """Views sorted by name, and what was left out with the reason (for check and the report):
    thermal images without a COLMAP pose, and COLMAP images without their thermal image (named;
    an error instead with [thermal] missing_images = "error")."""
    files, unusable = _thermal_files(survey.thermal_images)
    by_stem = {Path(im.name).stem: im for im in model.images.values()}
    pairs: list[tuple[str, object]] = []  # (thermal stem, colmap image)
    missing = []
    if survey.pairing in ("stem", "colmap"):
        for stem, image in by_stem.items():
            target = stem
            if survey.pairing == "stem" and survey.stem_replace:
                old, new = survey.stem_replace
                target = stem.replace(old, new)
            if target in files:
                pairs.append((target, image))
            else:
                why = unusable.get(target, f"no thermal image {target}.* in the folder")
                missing.append({"image": image.name, "reason": f"COLMAP image without its thermal image: {why}",
                                "kind": MISSING_THERMAL})
    else:
        pairs = _pairs_from_csv(Path(survey.pairing), files, model)
    # with pairing = "stem" the RGB images may lie beside the thermal ones (a DJI folder holds both):
    # a file that is itself a COLMAP image is not a thermal image without a pose
    beside = set(by_stem) if survey.pairing == "stem" and survey.stem_replace else set()
    rejected = [{"image": files[stem].name, "reason": "no COLMAP pose for this thermal image", "kind": NO_POSE}
                for stem in sorted(set(files) - {p[0] for p in pairs} - beside)]
    missing.sort(key=lambda r: r["image"])
    if missing and getattr(survey, "missing_images", "warn") == "error":
        names = ", ".join(r["image"] for r in missing[:5]) + (", ..." if len(missing) > 5 else "")
        raise InputError(f"{len(missing)} COLMAP images have no thermal image in {survey.thermal_images} ({names}); "
                         "[thermal] missing_images = 'error'", survey.path)
    if not pairs:
        raise InputError(f"no thermal image in {survey.thermal_images} pairs with a COLMAP image "
                         f"(pairing = {survey.pairing!r})", survey.path)
    views = []
    for i, (stem, image) in enumerate(sorted(pairs, key=lambda p: p[0])):
        if survey.pairing == "colmap":
            camera, pose = model.cameras[image.camera_id], image.cam_from_world
        else:
            camera, pose = survey.thermal_camera, survey.thermal_from_rgb @ image.cam_from_world
        views.append(ThermalView(i, stem, files[stem], camera, pose, image.name, image.image_id))
    return views, rejected + missing


def _pairs_from_csv(path: Path, files, model):
    if not path.is_file():
        raise InputError("pairs file not found", path)
    pairs = []
    with open(path, newline="") as fh:
        for line_no, row in enumerate(csv.DictReader(fh), start=2):
            try:
                colmap_name, thermal_name = row["colmap_image"], row["thermal_image"]
            except KeyError:
                raise InputError("pairs.csv needs the columns colmap_image,thermal_image", path) from None
            image = model.image_by_name(colmap_name)
            stem = Path(thermal_name).stem
            if image is None:
                raise InputError(f"line {line_no}: COLMAP image {colmap_name!r} is not in the model", path)
            if stem not in files:
                raise InputError(f"line {line_no}: thermal image {thermal_name!r} not found", path)
            pairs.append((stem, image))
    return pairs
