"""What each use case is asked to do: one frozen request type per use case, built by every door.

The CLI builds them from its flags (cli.py), the operators from their properties, the cluster's
workers from a JSON file the client writes (BakeRequest.to_json / from_json), and `fuse` builds the
bake request of its shards from their manifests. The compositions in app/ take these and never an
argparse.Namespace, so each knows exactly what it may be asked.

Overrides hold the [bake] settings a door sets over the survey's: None keeps the survey's own.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path


@dataclass(frozen=True)
class Overrides:
    """[bake] settings over the survey's (the CLI's --resolution, --fusion, ...; the Bake panel's)."""

    resolution: int | str | None = None  # a number of texels, or "auto"
    fusion: str | None = None
    max_incidence_deg: float | None = None
    device: str | None = None
    engine: str | None = None

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The [bake] keys a door can set (the CLI's flags; a shard's cache manifest records them)."""
        return tuple(f.name for f in fields(cls))

    def given(self) -> dict:
        """The settings set here (the survey keeps the others)."""
        return {k: v for k, v in asdict(self).items() if v is not None}

    def applied(self, survey):
        """The survey with these settings over its [bake] (checked as the survey's own are)."""
        return survey.with_bake(**self.given())


@dataclass(frozen=True)
class BakeRequest:
    """`thermal bake`: the survey's views into a twin in `out`."""

    survey: Path
    out: Path
    overrides: Overrides = field(default_factory=Overrides)
    views: str | None = None  # "A:B": a shard of the views (bake --views)
    use_cache: bool = True  # read and write out/cache (False: --no-cache)
    force: bool = False  # bake even when out holds this very run
    cache_only: bool = False  # a shard: fill out/cache only, write no outputs

    @property
    def whole_run(self) -> bool:
        return self.views is None and not self.cache_only

    def to_json(self) -> str:
        """For a cluster worker, which runs the request in a process of its own."""
        data = asdict(self)
        data["survey"], data["out"] = str(self.survey), str(self.out)
        return json.dumps(data)

    @classmethod
    def from_json(cls, text: str) -> BakeRequest:
        data = json.loads(text)
        names = {f.name for f in fields(cls)}
        data = {k: v for k, v in data.items() if k in names}
        return cls(**{**data, "survey": Path(data["survey"]), "out": Path(data["out"]),
                      "overrides": Overrides(**data.get("overrides", {}))})


@dataclass(frozen=True)
class ClusterRequest:
    """`thermal bake --cluster`: the bake's views in shards over a Dask scheduler, fused here."""

    bake: BakeRequest
    address: str
    shard_size: int = 8
    worker_python: str | None = None  # the workers' Python with bpy (default: this one)


@dataclass(frozen=True)
class FuseRequest:
    """`thermal fuse`: shard folders' caches fused into one twin in `out`."""

    shards: tuple[Path, ...]
    out: Path
    survey: Path | None = None  # default: the survey the shards name
    fusion: str | None = None  # default: the shards' own mode, or the survey's when they differ
    force: bool = False  # fused again even where out holds this very twin (bake --cluster --force)


@dataclass(frozen=True)
class ValidateRequest:
    """`thermal validate`: views held out, predicted from the twin of the others."""

    survey: Path
    out: Path
    overrides: Overrides = field(default_factory=Overrides)
    holdout: int | None = None  # how many views, spread over the flight (default 8)
    views: str | None = None  # or these: names or 0-based indices, comma-separated
    use_cache: bool = True


@dataclass(frozen=True)
class InitRequest:
    """`thermal init` and New Survey from Images: a survey from a folder of images."""

    images: Path
    out: Path
    colmap: Path | None = None  # a COLMAP model instead of the structure from motion
    mesh: Path | None = None  # a mesh instead of the terrain from the sparse points
    matcher: str | None = None  # None: exhaustive up to 60 images, sequential beyond
    bake: bool = False  # go on and bake into out/twin
    force: bool = False  # write over an existing out/survey.toml
    surface: str = "auto"  # without a mesh: dense (a DSM from the frames), sparse (the terrain), auto


@dataclass(frozen=True)
class SequenceRequest:
    """`thermal sequence`: each [[sequence]] mapped onto the twin and processed."""

    survey: Path
    out: Path
    process: tuple[str, ...] | None = None  # default: [thermography] process
    resolution: int | str | None = None
    use_cache: bool = True


@dataclass(frozen=True)
class OrthoRequest:
    """`thermal ortho`: a true orthophoto of a georeferenced twin."""

    twin: Path
    out: Path
    gsd: float | None = None  # default: the views' ground sampling distance
    bounds: str | None = None  # "W,S,E,N" in the CRS (default: the twin and the views' footprints)
    use_cache: bool = True  # the views' decoded frames from the frame cache
    force: bool = False  # replace files already where the set is written (never the twin's or its inputs)


@dataclass(frozen=True)
class ProfileRequest:
    """`thermal profile` and Point Profile: every view's reading at one point of a twin."""

    twin: Path
    at: str  # "X,Y,Z"
    crs: bool = False  # `at` is in the twin's CRS
    radius: float | None = None  # point twins: the fused values within it too
    survey: Path | None = None  # default: the survey the twin was baked from


@dataclass(frozen=True)
class ReportRequest:
    """`thermal report`: statistics, anomalies and the report files of a twin, again."""

    twin: Path
    survey: Path | None = None  # apply its [components] first
    out: Path | None = None  # default: the twin's folder


@dataclass(frozen=True)
class ExportRequest:
    """`thermal export`: one deliverable of a twin."""

    twin: Path
    format: str
    out: Path
    force: bool = False  # replace a file already at out (never the twin's own, or its survey's inputs)


@dataclass(frozen=True)
class GeoreferenceRequest:
    """`thermal georeference`: the survey's [georeference] fit, without baking."""

    survey: Path


def optional_path(value) -> Path | None:
    return None if value in (None, "") else Path(value)


