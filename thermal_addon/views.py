"""Thermal views of a survey: each thermal image paired with its COLMAP image and given its pose.

thermal_from_world = thermal_from_rgb o rgb_from_world (DESIGN.md, Rig). With pairing = "colmap"
the COLMAP images are the thermal images and the rig is the identity.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from .cameras import Camera
from .colmap_io import ColmapModel
from .conventions import Rigid3
from .errors import InputError
from .thermal_images import EXTENSIONS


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
    return slice(start, min(stop, n))


def _thermal_files(folder: Path) -> dict[str, Path]:
    files = {}
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() in EXTENSIONS and p.is_file():
            if p.stem in files:
                raise InputError(f"two thermal images share the stem {p.stem!r}", folder)
            files[p.stem] = p
    if not files:
        raise InputError("no thermal images (png, tif, exr, npy, jpg) in the folder", folder)
    return files


def pair_views(survey, model: ColmapModel) -> tuple[list[ThermalView], list[dict]]:
    """Views sorted by name, and the images left out with the reason (for the report)."""
    files = _thermal_files(survey.thermal_images)
    by_stem = {Path(im.name).stem: im for im in model.images.values()}
    pairs: list[tuple[str, object]] = []  # (thermal stem, colmap image)
    if survey.pairing in ("stem", "colmap"):
        for stem, image in by_stem.items():
            target = stem
            if survey.pairing == "stem" and survey.stem_replace:
                old, new = survey.stem_replace
                target = stem.replace(old, new)
            if target in files:
                pairs.append((target, image))
    else:
        pairs = _pairs_from_csv(Path(survey.pairing), files, model)
    rejected = [{"image": files[stem].name, "reason": "no COLMAP pose for this thermal image"}
                for stem in sorted(set(files) - {p[0] for p in pairs})]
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
    return views, rejected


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
