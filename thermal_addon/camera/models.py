"""Camera models with COLMAP's names, parameter order and pixel convention.

Every function here uses COLMAP pixel coordinates: the top-left corner of the
top-left pixel is (0, 0) and its centre is (0.5, 0.5). `conventions.py` is the
only place that converts to OpenCV's convention (centre of that pixel at 0, 0).

Arrays are float64 and vectorised over N points. Points that a model cannot
project (behind the camera, outside the model's domain) come back as NaN, so a
caller can mask them without a second code path.

The inverse of the distortion (pixel -> ray) has a closed form for the pinhole,
FOV, division, EUCM, equidistant and equirectangular models; the others run a
vectorised Newton iteration whose Jacobian comes from complex-step
differentiation, so it is exact to machine precision without hand-written
derivatives for each model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..base.errors import InputError

_EPS = np.finfo(np.float64).eps


# --- distortion functions: (extra params, u, v) -> (du, dv), on normalized or fisheye coordinates
# They must stay analytic in u and v (no abs, no comparisons on imaginary parts) because the
# Newton inverse differentiates them with complex steps.


def _no_distortion(extra, u, v):
    return u * 0.0, v * 0.0


def _simple_radial(extra, u, v):
    radial = extra[0] * (u * u + v * v)
    return u * radial, v * radial


def _radial(extra, u, v):
    r2 = u * u + v * v
    radial = extra[0] * r2 + extra[1] * r2 * r2
    return u * radial, v * radial


def _opencv(extra, u, v):
    k1, k2, p1, p2 = extra
    u2, v2, uv = u * u, v * v, u * v
    r2 = u2 + v2
    radial = k1 * r2 + k2 * r2 * r2
    du = u * radial + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u2)
    dv = v * radial + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v2)
    return du, dv


def _full_opencv(extra, u, v):
    k1, k2, p1, p2, k3, k4, k5, k6 = extra
    u2, v2, uv = u * u, v * v, u * v
    r2 = u2 + v2
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6)
    du = u * radial + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u2) - u
    dv = v * radial + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v2) - v
    return du, dv


def _theta_polynomial(coefficients):
    """Radial term sum_i k_i theta^(2i+2) on fisheye (theta-scaled) coordinates."""

    def distortion(extra, u, v):
        theta2 = u * u + v * v
        radial = 0.0
        power = 1.0
        for k in extra[: len(coefficients)]:
            power = power * theta2
            radial = radial + k * power
        return u * radial, v * radial

    return distortion


def _thin_prism_fisheye(extra, u, v):
    k1, k2, p1, p2, k3, k4, sx1, sy1 = extra
    u2, v2, uv = u * u, v * v, u * v
    r2 = u2 + v2
    r4 = r2 * r2
    radial = k1 * r2 + k2 * r4 + k3 * r4 * r2 + k4 * r4 * r4
    du = u * radial + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u2) + sx1 * r2
    dv = v * radial + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v2) + sy1 * r2
    return du, dv


def _rad_tan_thin_prism_fisheye(extra, u, v):
    radial_coeffs = extra[:6]
    p0, p1, s0, s1, s2, s3 = extra[6:12]
    theta2 = u * u + v * v
    scale = 1.0
    power = 1.0
    for k in radial_coeffs:
        power = power * theta2
        scale = scale + k * power
    x, y = scale * u, scale * v
    x2, y2, xy = x * x, y * y, x * y
    r2 = x2 + y2
    r4 = r2 * r2
    xd = x + 2.0 * p1 * xy + p0 * (r2 + 2.0 * x2) + s0 * r2 + s1 * r4
    yd = y + 2.0 * p0 * xy + p1 * (r2 + 2.0 * y2) + s2 * r2 + s3 * r4
    return xd - u, yd - v


@dataclass(frozen=True)
class ModelSpec:
    name: str
    model_id: int
    params_info: tuple[str, ...]
    num_focal: int  # 1 (f) or 2 (fx, fy); 0 for equirectangular
    kind: str  # perspective | fisheye | fov | division | eucm | equirectangular
    distortion: Callable = _no_distortion

    @property
    def num_params(self) -> int:
        return len(self.params_info)

    @property
    def extra_start(self) -> int:
        return self.num_focal + 2 if self.num_focal else len(self.params_info)


def _spec(name, model_id, info, num_focal, kind, distortion=_no_distortion):
    return ModelSpec(name, model_id, tuple(s.strip() for s in info.split(",")), num_focal, kind, distortion)


MODELS: dict[str, ModelSpec] = {
    s.name: s
    for s in (
        _spec("SIMPLE_PINHOLE", 0, "f, cx, cy", 1, "perspective"),
        _spec("PINHOLE", 1, "fx, fy, cx, cy", 2, "perspective"),
        _spec("SIMPLE_RADIAL", 2, "f, cx, cy, k", 1, "perspective", _simple_radial),
        _spec("RADIAL", 3, "f, cx, cy, k1, k2", 1, "perspective", _radial),
        _spec("OPENCV", 4, "fx, fy, cx, cy, k1, k2, p1, p2", 2, "perspective", _opencv),
        _spec("OPENCV_FISHEYE", 5, "fx, fy, cx, cy, k1, k2, k3, k4", 2, "fisheye", _theta_polynomial(range(4))),
        _spec(
            "FULL_OPENCV", 6, "fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6", 2, "perspective", _full_opencv
        ),
        _spec("FOV", 7, "fx, fy, cx, cy, omega", 2, "fov"),
        _spec("SIMPLE_RADIAL_FISHEYE", 8, "f, cx, cy, k", 1, "fisheye", _theta_polynomial(range(1))),
        _spec("RADIAL_FISHEYE", 9, "f, cx, cy, k1, k2", 1, "fisheye", _theta_polynomial(range(2))),
        _spec(
            "THIN_PRISM_FISHEYE",
            10,
            "fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, sx1, sy1",
            2,
            "fisheye",
            _thin_prism_fisheye,
        ),
        _spec(
            "RAD_TAN_THIN_PRISM_FISHEYE",
            11,
            "fx, fy, cx, cy, k0, k1, k2, k3, k4, k5, p0, p1, s0, s1, s2, s3",
            2,
            "fisheye",
            _rad_tan_thin_prism_fisheye,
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

    # --- projection -------------------------------------------------------------------------

    def img_from_cam(self, points_cam) -> np.ndarray:
        """Camera-frame points (N, 3) -> COLMAP pixels (N, 2); NaN where the model cannot project."""
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        kind = self.spec.kind
        if kind == "equirectangular":
            return self._img_from_sphere(p)
        if kind == "division":
            return self._img_from_cam_division(p)
        if kind == "eucm":
            return self._img_from_cam_eucm(p)
        w = p[:, 2]
        ok = w >= _EPS
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(ok, p[:, 0] / w, np.nan)
            v = np.where(ok, p[:, 1] / w, np.nan)
        return self.img_from_normalized(np.stack([u, v], axis=1))

    def img_from_normalized(self, uv) -> np.ndarray:
        """Normalized image-plane coordinates (x/z, y/z) -> COLMAP pixels, distortion applied."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        kind = self.spec.kind
        if kind in ("division", "eucm", "equirectangular"):
            ones = np.ones((len(uv), 1))
            return self.img_from_cam(np.hstack([uv, ones]))
        u, v = uv[:, 0], uv[:, 1]
        if kind == "fov":
            xd, yd = _fov_distort(self.extra[0], u, v)
        else:
            if kind == "fisheye":
                u, v = _fisheye_from_normal(u, v)
            du, dv = self.spec.distortion(self.extra, u, v)
            xd, yd = u + du, v + dv
        return self._pixels_from_plane(xd, yd)

    def cam_from_img(self, xy) -> np.ndarray:
        """COLMAP pixels (N, 2) -> normalized coordinates (x/z, y/z) (N, 2); NaN where it fails."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        kind = self.spec.kind
        if kind == "equirectangular":
            ray = self.ray_from_img(xy)
            with np.errstate(divide="ignore", invalid="ignore"):
                front = ray[:, 2] > _EPS
                return np.where(front[:, None], ray[:, :2] / ray[:, 2:3], np.nan)
        xd, yd = self._plane_from_pixels(xy)
        if kind == "fov":
            return np.stack(_fov_undistort(self.extra[0], xd, yd), axis=1)
        if kind == "division":
            denom = 1.0 + self.extra[0] * (xd * xd + yd * yd)
            return np.stack([xd / denom, yd / denom], axis=1)
        if kind == "eucm":
            return _eucm_unproject(self.extra, xd, yd)
        u, v = _invert_distortion(self.spec.distortion, self.extra, xd, yd)
        if kind == "fisheye":
            u, v = _normal_from_fisheye(u, v)
        return np.stack([u, v], axis=1)

    def ray_from_img(self, xy) -> np.ndarray:
        """COLMAP pixels -> unit rays in the camera frame (z forward; any hemisphere for spherical models)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.spec.kind == "equirectangular":
            width, height = self.params
            theta = 2.0 * np.pi * (xy[:, 0] / width - 0.5)
            phi = np.pi * (0.5 - xy[:, 1] / height)
            return np.stack([np.cos(phi) * np.sin(theta), -np.sin(phi), np.cos(phi) * np.cos(theta)], axis=1)
        uv = self.cam_from_img(xy)
        ray = np.hstack([uv, np.ones((len(uv), 1))])
        return ray / np.linalg.norm(ray, axis=1, keepdims=True)

    # --- helpers ----------------------------------------------------------------------------

    def _pixels_from_plane(self, x, y):
        fx, fy = self.focal
        cx, cy = self.principal_point
        return np.stack([fx * x + cx, fy * y + cy], axis=1)

    def _plane_from_pixels(self, xy):
        fx, fy = self.focal
        cx, cy = self.principal_point
        return (xy[:, 0] - cx) / fx, (xy[:, 1] - cy) / fy

    def _img_from_cam_division(self, p):
        k = self.extra[0]
        u, v, w = p[:, 0], p[:, 1], p[:, 2]
        rho2 = u * u + v * v
        disc2 = w * w - 4.0 * rho2 * k
        ok = disc2 >= 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(ok, 2.0 / (w + np.sqrt(np.where(ok, disc2, 0.0))), np.nan)
        return self._pixels_from_plane(r * u, r * v)

    def _img_from_cam_eucm(self, p):
        alpha, beta = self.extra
        u, v, w = p[:, 0], p[:, 1], p[:, 2]
        rho2 = beta * (u * u + v * v) + w * w
        ok = (w >= _EPS) & (rho2 >= 0.0)
        rho = np.sqrt(np.where(ok, rho2, 0.0))
        den = alpha * rho + (1.0 - alpha) * w
        ok &= den >= _EPS
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.where(ok, u / den, np.nan)
            y = np.where(ok, v / den, np.nan)
        return self._pixels_from_plane(x, y)

    def _img_from_sphere(self, p):
        width, height = self.params
        u, v, w = p[:, 0], p[:, 1], p[:, 2]
        horizontal = np.sqrt(u * u + w * w)
        ok = horizontal + np.abs(v) >= _EPS
        theta = np.arctan2(u, w)
        phi = np.arctan2(-v, horizontal)
        x = (theta / (2.0 * np.pi) + 0.5) * width
        y = (0.5 - phi / np.pi) * height
        return np.where(ok[:, None], np.stack([x, y], axis=1), np.nan)


def _fisheye_from_normal(u, v):
    r = np.sqrt(u * u + v * v)
    big = r > _EPS
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(big, np.arctan(r) / np.where(big, r, 1.0), 1.0)
    return u * scale, v * scale


def _normal_from_fisheye(uu, vv):
    theta = np.sqrt(uu * uu + vv * vv)
    t_cos = theta * np.cos(theta)
    big = t_cos > _EPS
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(big, np.sin(theta) / np.where(big, t_cos, 1.0), 1.0)
    return uu * scale, vv * scale


def _fov_distort(omega, u, v):
    r2 = u * u + v * v
    if omega * omega < 1e-4:
        factor = omega * omega * r2 / 3.0 - omega * omega / 12.0 + 1.0
    else:
        tan_half = np.tan(omega / 2.0)
        r = np.sqrt(r2)
        small = r2 < 1e-4
        with np.errstate(divide="ignore", invalid="ignore"):
            exact = np.arctan(r * 2.0 * tan_half) / (r * omega)
        series = (-2.0 * tan_half * (4.0 * r2 * tan_half * tan_half - 3.0)) / (3.0 * omega)
        factor = np.where(small, series, exact)
    return u * factor, v * factor


def _fov_undistort(omega, x, y):
    r2 = x * x + y * y
    if omega * omega < 1e-4:
        factor = omega * omega * r2 / 3.0 - omega * omega / 12.0 + 1.0
    else:
        tan_half = np.tan(omega / 2.0)
        r = np.sqrt(r2)
        small = r2 < 1e-4
        with np.errstate(divide="ignore", invalid="ignore"):
            exact = np.tan(r * omega) / (r * 2.0 * tan_half)
        series = (omega * (omega * omega * r2 + 3.0)) / (6.0 * tan_half)
        factor = np.where(small, series, exact)
    return x * factor, y * factor


def _eucm_unproject(extra, x, y):
    alpha, beta = extra
    r2 = x * x + y * y
    gamma = 1.0 - alpha
    radicand = 1.0 - (alpha - gamma) * beta * r2
    ok = radicand >= 0.0
    helper_den = alpha * np.sqrt(np.where(ok, radicand, 0.0)) + gamma
    ok &= helper_den >= _EPS
    with np.errstate(divide="ignore", invalid="ignore"):
        helper = (1.0 - alpha * alpha * beta * r2) / helper_den
    ok &= helper >= _EPS
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ok[:, None], np.stack([x / helper, y / helper], axis=1), np.nan)


_NEWTON_ITERATIONS = 100
_COMPLEX_STEP = 1e-30


def _invert_distortion(distortion, extra, xd, yd):
    """Solve (u, v) + distortion(u, v) = (xd, yd) by Newton's method, vectorised.

    The Jacobian comes from complex steps (exact to rounding); steps are clipped to a trust
    radius of max(0.1 |x|, 0.1) like COLMAP's, which keeps strongly distorted corners from
    jumping to the wrong branch. Points that do not converge come back as NaN.
    """
    extra = tuple(extra)
    target = np.stack([xd, yd], axis=1)
    x = target.copy()
    active = np.all(np.isfinite(target), axis=1)
    converged = np.zeros(len(x), dtype=bool)
    for _ in range(_NEWTON_ITERATIONS):
        idx = np.flatnonzero(active & ~converged)
        if idx.size == 0:
            break
        u, v = x[idx, 0], x[idx, 1]
        du_u, dv_u = distortion(extra, u + 1j * _COMPLEX_STEP, v + 0j)
        du_v, dv_v = distortion(extra, u + 0j, v + 1j * _COMPLEX_STEP)
        residual_u = u + du_u.real - target[idx, 0]
        residual_v = v + dv_u.real - target[idx, 1]
        j00 = 1.0 + du_u.imag / _COMPLEX_STEP
        j10 = dv_u.imag / _COMPLEX_STEP
        j01 = du_v.imag / _COMPLEX_STEP
        j11 = 1.0 + dv_v.imag / _COMPLEX_STEP
        det = j00 * j11 - j01 * j10
        with np.errstate(divide="ignore", invalid="ignore"):
            step_u = (j11 * residual_u - j01 * residual_v) / det
            step_v = (-j10 * residual_u + j00 * residual_v) / det
        radius2 = np.maximum((u * u + v * v) * 0.01, 0.01)
        norm2 = step_u * step_u + step_v * step_v
        scale = np.where(norm2 > radius2, np.sqrt(radius2 / np.where(norm2 > 0, norm2, 1.0)), 1.0)
        step_u, step_v = step_u * scale, step_v * scale
        x[idx, 0] = u - step_u
        x[idx, 1] = v - step_v
        bad = ~np.isfinite(step_u) | ~np.isfinite(step_v)
        active[idx[bad]] = False
        converged[idx[(step_u * step_u + step_v * step_v) < 1e-26]] = True
    x[~(active & converged)] = np.nan
    return x[:, 0], x[:, 1]
