"""Georeferencing: the similarity (7-parameter Helmert: scale, rotation, translation) from the
reconstruction's arbitrary frame into a projected CRS, from ground control points and/or the
cameras' GPS, with the residual of every point and check points left out of the fit.

The fit is Umeyama's closed form (SVD of the cross-covariance: the least-squares similarity, no
iterations to diverge), repeated without the points whose residual is beyond OUTLIER_SIGMAS robust
sigmas (named in the result). Large projected coordinates stay in float64 throughout; a local
offset (whole kilometres) is what a float32 consumer (Blender) subtracts, stated with the result.
GCPs are given by their position in the reconstruction frame or by their pixel in one or more
images, triangulated through the exact camera models (the midpoint of the rays, least squares).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .conventions import rotation_angle_deg
from .errors import InputError

OUTLIER_SIGMAS = 3.0  # a residual beyond this many robust sigmas (1.4826 MAD) is an outlier ...
OUTLIER_FLOOR_M = 0.05  # ... and beyond this many metres (a perfect fit has MAD ~ 0)
OFFSET_STEP_M = 1000.0  # the local offset is a whole number of these
GCP_COLUMNS = ("name", "easting", "northing", "height")


@dataclass(frozen=True)
class Similarity:
    """dst = scale * rotation @ src + translation."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points) -> np.ndarray:
        p = np.asarray(points, np.float64)
        return self.scale * p @ self.rotation.T + self.translation

    def matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.scale * self.rotation
        m[:3, 3] = self.translation
        return m

    @staticmethod
    def from_matrix(m) -> Similarity:
        m = np.asarray(m, np.float64)
        if m.shape != (4, 4) or not np.all(np.isfinite(m)) or np.any(m[3] != (0, 0, 0, 1)):
            raise InputError("[georeference] transform must be a 4x4 matrix with last row 0 0 0 1")
        a = m[:3, :3]
        scale = float(np.cbrt(np.linalg.det(a)))
        if not scale > 0:
            raise InputError("[georeference] transform must keep handedness and have a positive scale")
        rotation = a / scale
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):
            raise InputError("[georeference] transform is not a similarity (rotation times one scale)")
        return Similarity(scale, rotation, m[:3, 3].copy())

    def angle_to(self, other: Similarity) -> float:
        """Rotation between two similarities, degrees."""
        return rotation_angle_deg(self.rotation.T @ other.rotation)


def scale_of(geo: dict | None) -> float:
    """Metres per reconstruction unit of a report's georeference section (1 without one: a survey
    not georeferenced is taken as metric)."""
    return Similarity.from_matrix(geo["matrix"]).scale if geo else 1.0


def umeyama(src: np.ndarray, dst: np.ndarray, weights=None) -> Similarity:
    """The least-squares similarity taking src (n, 3) onto dst (n, 3) (Umeyama 1991)."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    w = np.ones(len(src)) if weights is None else np.asarray(weights, np.float64)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    s, d = src - mu_s, dst - mu_d
    cov = (d * w[:, None]).T @ s
    u, sing, vt = np.linalg.svd(cov)
    flip = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        flip[2, 2] = -1.0
    rotation = u @ flip @ vt
    var_s = float(np.sum(w * np.sum(s * s, axis=1)))
    scale = float(np.trace(np.diag(sing) @ flip) / var_s)
    return Similarity(scale, rotation, mu_d - scale * rotation @ mu_s)


@dataclass
class ControlPoint:
    name: str
    world: np.ndarray  # (3,) easting, northing, height (float64)
    role: str = "control"  # control: in the fit | check: left out, its error reported
    local: np.ndarray | None = None  # (3,) in the reconstruction frame, given or triangulated
    pixels: list = field(default_factory=list)  # [(image name, x, y)] COLMAP pixel coordinates
    triangulation_px: float | None = None  # RMS reprojection error of the triangulated point


def read_gcps(path) -> list[ControlPoint]:
    """CSV: name, easting, northing, height, then either x, y, z (the reconstruction frame) or
    image, px, py (one row per image the point is seen in); an optional role column (control or
    check)."""
    path = Path(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the ground control points ({exc})", path) from None
    if not rows or not set(GCP_COLUMNS) <= set(rows[0]):
        raise InputError(f"ground control points need the columns {', '.join(GCP_COLUMNS)}, and x, y, z or "
                         "image, px, py", path)
    points: dict[str, ControlPoint] = {}
    for line, row in enumerate(rows, start=2):
        try:
            name = row["name"].strip()
            world = np.array([float(row[k]) for k in GCP_COLUMNS[1:]])
            role = (row.get("role") or "control").strip() or "control"
            local = np.array([float(row[k]) for k in "xyz"]) if row.get("x") not in (None, "") else None
            pixel = (row["image"].strip(), float(row["px"]), float(row["py"])) if row.get("image") else None
        except (KeyError, TypeError, ValueError, AttributeError):
            raise InputError(f"line {line}: a GCP needs numbers for easting, northing, height and x, y, z or px, "
                             "py", path) from None
        if not name or role not in ("control", "check") or not np.all(np.isfinite(world)):
            raise InputError(f"line {line}: a GCP needs a name, finite coordinates and role control or check",
                             path)
        if local is None and pixel is None:
            raise InputError(f"line {line}: GCP {name!r} has neither x, y, z nor an image pixel", path)
        gcp = points.setdefault(name, ControlPoint(name, world, role))
        if np.any(gcp.world != world) or gcp.role != role:
            raise InputError(f"line {line}: GCP {name!r} is given twice with different coordinates or roles", path)
        if local is not None:
            gcp.local = local
        if pixel is not None:
            gcp.pixels.append(pixel)
    return list(points.values())


def triangulate(rays_world: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The point nearest (least squares) to the rays (origin, unit direction), world frame."""
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for origin, direction in rays_world:
        p = np.eye(3) - np.outer(direction, direction)
        a += p
        b += p @ origin
    return np.linalg.solve(a, b)


def locate_gcps(gcps: list[ControlPoint], model, path=None) -> None:
    """Triangulate the GCPs given by pixels, through each image's COLMAP camera (exact model)."""
    for g in gcps:
        if g.local is not None or not g.pixels:
            continue
        rays, seen = [], []
        for image_name, px, py in g.pixels:
            image = model.image_by_name(image_name)
            if image is None:
                raise InputError(f"GCP {g.name!r}: no image {image_name!r} in the COLMAP model", path)
            camera = model.cameras[image.camera_id]
            if not (0 <= px <= camera.width and 0 <= py <= camera.height):
                raise InputError(f"GCP {g.name!r}: pixel ({px}, {py}) is outside {image_name} "
                                 f"({camera.width} x {camera.height})", path)
            ray = camera.ray_from_img([[px, py]])[0]
            if not np.all(np.isfinite(ray)):
                raise InputError(f"GCP {g.name!r}: pixel ({px}, {py}) is outside {image_name}'s camera model", path)
            world_from_cam = image.cam_from_world.inverse()
            rays.append((world_from_cam.translation, world_from_cam.rotation @ ray))
            seen.append((image, camera, px, py))
        if len(rays) < 2:
            raise InputError(f"GCP {g.name!r} is seen in one image: triangulating it needs two or more", path)
        g.local = triangulate(rays)
        errs = [np.linalg.norm(camera.img_from_cam(image.cam_from_world.apply(g.local[None]))[0] - (px, py))
                for image, camera, px, py in seen]
        g.triangulation_px = float(np.sqrt(np.mean(np.square(errs))))


@dataclass
class GeoFit:
    transform: Similarity
    residuals: dict  # name -> (3,) fitted minus given, metres (control points in the fit)
    check_errors: dict  # name -> (3,) for the check points
    outliers: list  # names left out of the fit as outliers, with their residual
    offset: np.ndarray  # the local offset (whole km) of the projected coordinates
    sources: list  # what went into the fit: "gcps", "gps"
    warnings: list = field(default_factory=list)  # e.g. images without GPS, named
    along_track: dict | None = None  # the GPS along-track offset, when estimated

    def summary(self) -> dict:
        def rows(d):
            return {k: {"east_m": float(v[0]), "north_m": float(v[1]), "up_m": float(v[2]),
                        "error_m": float(np.linalg.norm(v))} for k, v in d.items()}

        def rms(d):
            return float(np.sqrt(np.mean([np.sum(np.square(v)) for v in d.values()]))) if d else None

        t = self.transform
        return {"scale": t.scale, "rotation": t.rotation.tolist(), "translation": t.translation.tolist(),
                "matrix": t.matrix().tolist(), "rms_m": rms(self.residuals), "check_rms_m": rms(self.check_errors),
                "residuals": rows(self.residuals), "check_errors": rows(self.check_errors),
                "outliers": self.outliers, "local_offset": self.offset.tolist(), "sources": self.sources,
                "warnings": self.warnings, **({"gps_along_track": self.along_track} if self.along_track else {})}


def _rotation_vector(v: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-15:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def refine_on_pixels(transform: Similarity, gcps: list[ControlPoint], model, iterations: int = 10) -> Similarity:
    """The similarity that best reprojects the control points' surveyed coordinates onto the pixels
    they were clicked at (Gauss-Newton on the 7 parameters, from the triangulated fit). A
    triangulated point is precise across the rays and poor along them; fitting the pixels weighs
    each direction as the images measured it, where the 3D fit weighs all alike."""
    obs = []
    for g in gcps:
        for image_name, px, py in g.pixels:
            image = model.image_by_name(image_name)
            obs.append((g.world, image.cam_from_world, model.cameras[image.camera_id], np.array([px, py])))
    if len(obs) < 4:
        return transform
    # the inverse map, local = sigma Q (W - c) + b, about the points' centre c (the projected
    # coordinates are large); parameters: a rotation vector on Q, log sigma, and b
    centre = np.mean([o[0] for o in obs], axis=0)
    q0 = transform.rotation.T
    s0 = 1.0 / transform.scale
    b0 = s0 * q0 @ (centre - transform.translation)

    def parts(params):
        return _rotation_vector(params[:3]) @ q0, s0 * math.exp(params[3]), b0 + params[4:]

    def residuals(params):
        q, sigma, b = parts(params)
        out = []
        for world, pose, camera, xy in obs:
            local = sigma * q @ (world - centre) + b
            out.append(camera.img_from_cam(pose.apply(local[None]))[0] - xy)
        return np.concatenate(out)

    params = np.zeros(7)
    for _ in range(iterations):
        r = residuals(params)
        jac = np.empty((len(r), 7))
        for k in range(7):
            step = np.zeros(7)
            step[k] = 1e-7
            jac[:, k] = (residuals(params + step) - r) / 1e-7
        delta = np.linalg.lstsq(jac, -r, rcond=None)[0]
        params += delta
        if np.max(np.abs(delta)) < 1e-12:
            break
    if not np.all(np.isfinite(params)):
        return transform
    q, sigma, b = parts(params)
    rotation, scale = q.T, 1.0 / sigma  # W = c + Q^T (local - b) / sigma
    return Similarity(scale, rotation, centre - scale * rotation @ b)


def local_offset(world: np.ndarray) -> np.ndarray:
    """Whole kilometres below the points' mean: what float32 consumers subtract."""
    return np.floor(np.asarray(world, np.float64).mean(axis=0) / OFFSET_STEP_M) * OFFSET_STEP_M


def fit(pairs: list[tuple[str, np.ndarray, np.ndarray, str]], sources, path=None, refine=None) -> GeoFit:
    """pairs: (name, local (3,), world (3,), role). Robust: refit without outliers until none is left;
    then refine(transform, names of the kept control points) -> transform, when given."""
    control = [p for p in pairs if p[3] == "control"]
    if len(control) < 3:
        raise InputError(f"a georeference needs at least 3 control points or cameras, got {len(control)}", path)
    src = np.array([p[1] for p in control])
    if np.linalg.matrix_rank(src - src.mean(axis=0), tol=1e-9 * max(np.ptp(src), 1e-12)) < 2:
        raise InputError("the control points are collinear: the rotation about their line is undetermined", path)
    keep = np.ones(len(control), bool)
    outliers = []
    while True:
        t = umeyama(src[keep], np.array([p[2] for p, k in zip(control, keep) if k]))
        r = np.linalg.norm(t.apply(src) - np.array([p[2] for p in control]), axis=1)
        sigma = 1.4826 * np.median(r[keep])
        bad = keep & (r > max(OUTLIER_SIGMAS * sigma, OUTLIER_FLOOR_M))
        if not bad.any() or keep.sum() - bad.sum() < 3:
            break
        worst = int(np.argmax(np.where(bad, r, -1)))  # one at a time: an outlier bends the first fit
        keep[worst] = False
        outliers.append({"name": control[worst][0], "error_m": float(r[worst])})
    if refine is not None:
        t = refine(t, {p[0] for p, k in zip(control, keep) if k})
    residuals = {p[0]: t.apply(p[1][None])[0] - p[2] for p, k in zip(control, keep) if k}
    for o in outliers:  # its error against the fit it is not part of
        p = next(p for p in control if p[0] == o["name"])
        o["error_m"] = float(np.linalg.norm(t.apply(p[1][None])[0] - p[2]))
    checks = {p[0]: t.apply(p[1][None])[0] - p[2] for p in pairs if p[3] == "check"}
    return GeoFit(t, residuals, checks, outliers, local_offset(np.array([p[2] for p in pairs])), list(sources))


def resolve_crs(spec: str, lonlat=None, path=None):
    """A pyproj CRS from "EPSG:n" / WKT / "auto-utm" (the UTM zone of lonlat: a (lon, lat) in degrees)."""
    try:
        from pyproj import CRS
    except ImportError:
        from .packages import missing_package

        raise InputError(missing_package("Coordinate reference systems", "pyproj", "pyproj", bundled=True),
                         path) from None
    if spec == "auto-utm":
        if lonlat is None:
            raise InputError("[georeference] crs = 'auto-utm' needs the images' GPS (gps = 'exif') to pick a zone",
                             path)
        lon, lat = lonlat
        zone = int((lon + 180) // 6) % 60 + 1
        return CRS.from_epsg((32600 if lat >= 0 else 32700) + zone)
    try:
        return CRS.from_user_input(spec)
    except Exception as exc:  # pyproj's CRSError and friends
        raise InputError(f"[georeference] crs {spec!r} is not a CRS pyproj knows ({exc})", path) from None


ALONG_TRACK_MIN_CAMERAS = 8  # fewer GPS cameras leave one more parameter poorly determined
ALONG_TRACK_ITERATIONS = 100
TURN_DEG = 45.0  # a camera between two legs: its direction of travel is unknown


def flight_directions(positions: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Horizontal unit direction of travel at each of a flight's camera positions (capture order),
    from the neighbours on either side, one side at the ends. At a turn (the two sides more than
    TURN_DEG apart) each of the two cameras about it takes its own leg's direction; where that is
    ambiguous the direction is zero (unknown). No times: the EXIF capture times of many
    drones are whole seconds, too coarse for a speed, and a steady speed needs none."""
    p = np.asarray(positions, np.float64)
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    seg = np.diff(p, axis=0)
    seg = seg - np.outer(seg @ up, up)
    seg = seg / np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-12)
    behind = np.vstack([seg[:1], seg])
    ahead = np.vstack([seg, seg[-1:]])
    d = behind + ahead
    straight = np.einsum("ij,ij->i", behind, ahead) > math.cos(math.radians(TURN_DEG))
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    out = np.where(straight[:, None] & (norm > 1e-9), d / np.maximum(norm, 1e-12), 0.0)
    # the two cameras either side of a turn: the segment between them is the transit to the next
    # leg, each one's other side is its own leg (a lone camera at a corner stays unknown)
    n = len(p)
    for i in np.flatnonzero(~straight):
        before_ok = i > 0 and straight[i - 1]
        after_ok = i < n - 1 and straight[i + 1]
        if before_ok != after_ok:
            out[i] = behind[i] if before_ok else ahead[i]
    return out


def fit_along_track(fit_pairs, pairs: list, flight: list) -> GeoFit:
    """The fit with one more parameter: a distance d such that each GPS position lies d metres
    ahead (along its flight direction) of where the camera was: what a latency between the shutter
    and the GPS fix does at a steady speed, and what an antenna's lever arm along the body does on
    straight legs (both flip sign with the leg, which no similarity can absorb).

    fit_pairs(pairs) -> GeoFit; flight: the GPS cameras' names in capture order. The directions
    come from the reconstruction's camera centres turned by the current fit (far less noisy than
    the GPS track, whose noise would shrink d). Alternates the similarity and the linear
    least-squares d until d settles."""
    local = {n: c for n, c, _, _ in pairs}
    d, directions, first = 0.0, {}, None
    for _ in range(ALONG_TRACK_ITERATIONS):
        result = fit_pairs([(n, c, w - d * directions[n] if n in directions else w, role) for n, c, w, role in pairs])
        first = first or result
        turned = np.array([local[n] for n in flight]) @ result.transform.rotation.T
        directions = dict(zip(flight, flight_directions(turned)))
        used = [n for n in flight if n in result.residuals and np.any(directions[n])]
        # the residuals of this fit are against the positions shifted by the d it was made with
        step = -float(np.sum([directions[n] @ result.residuals[n] for n in used])) / max(len(used), 1)
        d += step
        if abs(step) < 1e-4:
            break
    result.along_track = {"offset_m": d, "rms_without_m": first.summary()["rms_m"], "cameras": len(used)}
    return result
