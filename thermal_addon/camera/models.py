"""Camera models with COLMAP's names, parameter order and pixel convention.

Every function here uses COLMAP pixel coordinates: the top-left corner of the
top-left pixel is (0, 0) and its centre is (0.5, 0.5). `conventions.py` is the
only place that converts to OpenCV's convention (centre of that pixel at 0, 0).

Arrays are float64 and vectorised over N points. Points that a model cannot
project (behind the camera, outside the model's domain) come back as NaN, so a
caller can mask them without a second code path.

Projection and unprojection are pycolmap's own (img_from_cam, cam_from_img,
cam_ray_from_img): COLMAP has every model here, so the project writes none of them
again. A pixel no ray reaches (beyond the radius where a distortion folds back) is
NaN, as pycolmap returns it. The compiled per-texel kernels
(bake/projection, base/kernels) and the Blender shader nodes are the other two
implementations of the models, each tested against pycolmap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..base.errors import InputError

_EPS = np.finfo(np.float64).eps


@dataclass(frozen=True)
class ModelSpec:
    name: str
    model_id: int
    params_info: tuple[str, ...]
    num_focal: int  # 1 (f) or 2 (fx, fy); 0 for equirectangular
    kind: str  # perspective | fisheye | fov | division | eucm | equirectangular

    @property
    def num_params(self) -> int:
        return len(self.params_info)

    @property
    def extra_start(self) -> int:
        return self.num_focal + 2 if self.num_focal else len(self.params_info)


def _spec(name, model_id, info, num_focal, kind):
    return ModelSpec(name, model_id, tuple(s.strip() for s in info.split(",")), num_focal, kind)


MODELS: dict[str, ModelSpec] = {
    s.name: s
    for s in (
        _spec("SIMPLE_PINHOLE", 0, "f, cx, cy", 1, "perspective"),
        _spec("PINHOLE", 1, "fx, fy, cx, cy", 2, "perspective"),
        _spec("SIMPLE_RADIAL", 2, "f, cx, cy, k", 1, "perspective"),
        _spec("RADIAL", 3, "f, cx, cy, k1, k2", 1, "perspective"),
        _spec("OPENCV", 4, "fx, fy, cx, cy, k1, k2, p1, p2", 2, "perspective"),
        _spec("OPENCV_FISHEYE", 5, "fx, fy, cx, cy, k1, k2, k3, k4", 2, "fisheye"),
        _spec(
            "FULL_OPENCV", 6, "fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6", 2, "perspective"
        ),
        _spec("FOV", 7, "fx, fy, cx, cy, omega", 2, "fov"),
        _spec("SIMPLE_RADIAL_FISHEYE", 8, "f, cx, cy, k", 1, "fisheye"),
        _spec("RADIAL_FISHEYE", 9, "f, cx, cy, k1, k2", 1, "fisheye"),
        _spec(
            "THIN_PRISM_FISHEYE",
            10,
            "fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, sx1, sy1",
            2,
            "fisheye",
        ),
        _spec(
            "RAD_TAN_THIN_PRISM_FISHEYE",
            11,
            "fx, fy, cx, cy, k0, k1, k2, k3, k4, k5, p0, p1, s0, s1, s2, s3",
            2,
            "fisheye",
        ),
        _spec("SIMPLE_DIVISION", 12, "f, cx, cy, k", 1, "division"),
        _spec("DIVISION", 13, "fx, fy, cx, cy, k", 2, "division"),
        _spec("SIMPLE_FISHEYE", 14, "f, cx, cy", 1, "fisheye"),
        _spec("FISHEYE", 15, "fx, fy, cx, cy", 2, "fisheye"),
        _spec("EUCM", 16, "fx, fy, cx, cy, alpha, beta", 2, "eucm"),
        _spec("EQUIRECTANGULAR", 17, "w, h", 0, "equirectangular"),
    )
}
MODEL_NAMES_BY_ID = {s.model_id: s.name for s in MODELS.values()}


def model_spec(name: str) -> ModelSpec:
    try:
        return MODELS[name.upper()]
    except KeyError:
        raise InputError(f"unknown camera model {name!r}; known: {', '.join(MODELS)}") from None


@dataclass(frozen=True)
class Camera:
    """Intrinsics of one camera: COLMAP model name, image size in pixels, parameters."""

    model: str
    width: int
    height: int
    params: tuple[float, ...] = field(default=())

    def __post_init__(self):
        spec = model_spec(self.model)
        object.__setattr__(self, "model", spec.name)
        params = tuple(float(p) for p in self.params)
        if len(params) != spec.num_params:
            raise InputError(
                f"camera model {spec.name} takes {spec.num_params} parameters "
                f"({', '.join(spec.params_info)}), got {len(params)}"
            )
        if self.width <= 0 or self.height <= 0:
            raise InputError(f"camera size must be positive, got {self.width}x{self.height}")
        if not all(np.isfinite(params)):
            raise InputError(f"camera parameters must be finite numbers, got {params}")
        if spec.num_focal and min(params[:spec.num_focal]) <= 0:
            names = ", ".join(spec.params_info[:spec.num_focal])
            raise InputError(f"camera focal length ({names}) must be positive, got {params[:spec.num_focal]}")
        object.__setattr__(self, "params", params)

    @property
    def spec(self) -> ModelSpec:
        return MODELS[self.model]

    @property
    def focal(self) -> tuple[float, float]:
        s = self.spec
        if s.num_focal == 0:
            raise InputError(f"{self.model} has no focal length")
        return (self.params[0], self.params[0]) if s.num_focal == 1 else (self.params[0], self.params[1])

    @property
    def principal_point(self) -> tuple[float, float]:
        s = self.spec
        if s.num_focal == 0:
            return (self.width / 2.0, self.height / 2.0)
        return (self.params[s.num_focal], self.params[s.num_focal + 1])

    @property
    def extra(self) -> tuple[float, ...]:
        return self.params[self.spec.extra_start :]

    @property
    def has_distortion(self) -> bool:
        s = self.spec
        return s.kind not in ("perspective", "division") or any(self.extra) or (
            s.kind == "division" and self.extra[0] != 0.0
        )

    # --- projection: pycolmap's ------------------------------------------------------------

    def img_from_cam(self, points_cam) -> np.ndarray:
        """Camera-frame points (N, 3) -> COLMAP pixels (N, 2); NaN where the model cannot project."""
        p = np.ascontiguousarray(np.asarray(points_cam, dtype=np.float64).reshape(-1, 3))
        return np.asarray(_colmap_camera(self).img_from_cam(p), np.float64).reshape(-1, 2)

    def img_from_normalized(self, uv) -> np.ndarray:
        """Normalized image-plane coordinates (x/z, y/z) -> COLMAP pixels, distortion applied."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        return self.img_from_cam(np.hstack([uv, np.ones((len(uv), 1))]))

    def cam_from_img(self, xy) -> np.ndarray:
        """COLMAP pixels (N, 2) -> normalized coordinates (x/z, y/z) (N, 2); NaN where it fails:
        a pixel no ray reaches, or (equirectangular) a ray that does not point forward."""
        xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        if self.spec.kind == "equirectangular":
            ray = self.ray_from_img(xy)
            with np.errstate(divide="ignore", invalid="ignore"):
                front = ray[:, 2] > _EPS
                return np.where(front[:, None], ray[:, :2] / ray[:, 2:3], np.nan)
        return np.asarray(_colmap_camera(self).cam_from_img(xy), np.float64).reshape(-1, 2)

    def ray_from_img(self, xy) -> np.ndarray:
        """COLMAP pixels -> unit rays in the camera frame (z forward; any hemisphere for spherical models)."""
        xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        if self.spec.kind == "equirectangular":
            ray = np.asarray(_colmap_camera(self).cam_ray_from_img(xy), np.float64).reshape(-1, 3)
            return ray / np.linalg.norm(ray, axis=1, keepdims=True)
        uv = self.cam_from_img(xy)
        ray = np.hstack([uv, np.ones((len(uv), 1))])
        return ray / np.linalg.norm(ray, axis=1, keepdims=True)


@lru_cache(maxsize=256)
def _colmap_camera(camera: Camera):
    """The pycolmap camera of these intrinsics (made once per camera: a survey has a handful)."""
    import pycolmap

    return pycolmap.Camera(model=camera.model, width=camera.width, height=camera.height,
                           params=list(camera.params))
