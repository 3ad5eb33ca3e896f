"""Georeferencing: the similarity (7-parameter Helmert: scale, rotation, translation) from the
reconstruction's arbitrary frame into a projected CRS, from ground control points and/or the
cameras' GPS, with the residual of every point and check points left out of the fit.

The fit is Umeyama's closed form (SVD of the cross-covariance: the least-squares similarity, no
iterations to diverge). Blunders are found by deleted residuals: each point against the fit of
the others (a least-squares fit bends towards a blunder and hides it in its own residuals), left
out one at a time and named in the result; where the points cannot tell which is wrong, the fit
is refused rather than guessed. Large projected coordinates stay in float64 throughout; a local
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

from ..base.conventions import rotation_angle_deg
from ..base.errors import InputError

OUTLIER_FLOOR_M = 0.05  # a point closer than this to the others' fit is never a blunder (an exact fit's sigma ~ 0)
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


def add_crs_coordinates(report: dict) -> None:
    """Every anomaly of a georeferenced report also gets its centroid in the CRS (centroid_crs:
    easting, northing, height in metres); report["coordinates"] says which frame each is in, so
    no reconstruction-frame number is read as metres."""
    geo = report.get("georeference")
    if not geo or "matrix" not in geo:
        report["coordinates"] = {"centroid": "reconstruction frame, reconstruction units"}
        return
    t = Similarity.from_matrix(geo["matrix"])
    for a in report.get("anomalies", []):
        a["centroid_crs"] = [float(v) for v in t.apply(np.asarray(a["centroid"], np.float64)[None])[0]]
    report["coordinates"] = {"centroid": "reconstruction frame, reconstruction units",
                             "centroid_crs": f"{geo.get('crs', 'the CRS')}: easting, northing, height, metres"}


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
    observations: list = field(default_factory=list)  # [(cam_from_world, camera, (x, y))], by locate_gcps
    lines: list = field(default_factory=list)  # the file's line of each pixel


GCP_ALIASES = {"e": "easting", "east": "easting", "x_crs": "easting", "n": "northing", "north": "northing",
               "y_crs": "northing", "h": "height", "z_crs": "height", "elevation": "height", "image_name": "image",
               "label": "name", "id": "name"}
DUPLICATE_CLICK_PX = 0.5  # two rows of one marker in one image this close are one click written twice


def _gcp_rows(path: Path) -> tuple[list[str], list[tuple[int, list[str]]], str]:
    """(header, [(line, fields)], delimiter) of a GCP table as people write it: Excel's UTF-8 BOM, a
    comma, semicolon or tab between fields, spaces after them, headers in any case. With ';' a
    decimal comma is read as a point (the European Excel export)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the ground control points ({exc})", path) from None
    lines = [(k, line) for k, line in enumerate(text.splitlines(), start=1) if line.strip()]
    forced = None
    if lines and lines[0][1].strip().lower().startswith("sep=") and len(lines[0][1].strip()) == 5:
        forced = lines.pop(0)[1].strip()[4]  # Excel's "sep=;" line names the separator
    if not lines:
        raise InputError("the ground control point file is empty", path)
    header_line = lines[0][1]
    delimiter = forced or max((";", "\t", ","), key=lambda d: (header_line.count(d), d == ","))
    rows = list(csv.reader([line for _, line in lines], delimiter=delimiter, skipinitialspace=True))
    header = [GCP_ALIASES.get(h.strip().lower(), h.strip().lower()) for h in rows[0]]
    body = [(k, [v.strip() for v in row]) for (k, _), row in zip(lines[1:], rows[1:])
            if any(v.strip() for v in row)]  # a row of empty cells (";;;;") is a blank line
    return header, body, delimiter


def _number(text: str, delimiter: str) -> float:
    return float(text.replace(",", ".") if delimiter != "," else text)


def read_gcps(path) -> list[ControlPoint]:
    """CSV: name, easting, northing, height, then either x, y, z (the reconstruction frame) or
    image, px, py (one row per image the point is seen in: a COLMAP image or a thermal image, pixel
    coordinates in COLMAP's convention, (0, 0) the top-left corner of the top-left pixel); an
    optional role column (control or check)."""
    path = Path(path)
    header, body, delimiter = _gcp_rows(path)
    has_xyz, has_pixels = {"x", "y", "z"} <= set(header), {"image", "px", "py"} <= set(header)
    if not set(GCP_COLUMNS) <= set(header) or not (has_xyz or has_pixels):
        raise InputError(f"ground control points need the columns {', '.join(GCP_COLUMNS)}, and x, y, z or "
                         f"image, px, py; the header found is {', '.join(header) or 'empty'!s}", path)
    points: dict[str, ControlPoint] = {}
    clicks: dict[tuple[str, str], tuple[int, float, float]] = {}
    for line, values in body:
        if len(values) != len(header):
            raise InputError(f"line {line}: {len(values)} fields, the header has {len(header)}", path)
        row = dict(zip(header, values))
        try:
            name = row["name"]
            world = np.array([_number(row[k], delimiter) for k in GCP_COLUMNS[1:]])
            role = row.get("role", "").lower() or "control"
            local = np.array([_number(row[k], delimiter) for k in "xyz"]) if has_xyz and row["x"] else None
            pixel = ((row["image"], _number(row["px"], delimiter), _number(row["py"], delimiter))
                     if has_pixels and row["image"] else None)
        except (KeyError, ValueError):
            raise InputError(f"line {line}: a GCP needs numbers for easting, northing, height and x, y, z or px, "
                             "py", path) from None
        if not name or role not in ("control", "check"):
            raise InputError(f"line {line}: a GCP needs a name and role control or check", path)
        for what, v in (("easting, northing, height", world), ("x, y, z", local),
                        ("px, py", None if pixel is None else np.array(pixel[1:]))):
            if v is not None and not np.all(np.isfinite(v)):
                raise InputError(f"line {line}: GCP {name!r} has a coordinate that is not a finite number in "
                                 f"{what}", path)
        if local is None and pixel is None:
            raise InputError(f"line {line}: GCP {name!r} has neither x, y, z nor an image pixel", path)
        gcp = points.setdefault(name, ControlPoint(name, world, role))
        if np.any(gcp.world != world) or gcp.role != role:
            raise InputError(f"line {line}: GCP {name!r} is given twice with different coordinates or roles", path)
        if local is not None:
            if gcp.local is not None and np.any(gcp.local != local):
                raise InputError(f"line {line}: GCP {name!r} is given twice with different x, y, z", path)
            gcp.local = local
        if pixel is not None:
            first = clicks.get((name, pixel[0]))
            if first is not None:
                if math.hypot(pixel[1] - first[1], pixel[2] - first[2]) > DUPLICATE_CLICK_PX:
                    raise InputError(f"line {line}: GCP {name!r} is clicked twice in {pixel[0]} (line {first[0]} at "
                                     f"({first[1]}, {first[2]}), here at ({pixel[1]}, {pixel[2]})): keep one", path)
                continue  # the same click written twice: one observation, not two parallel rays
            clicks[(name, pixel[0])] = (line, pixel[1], pixel[2])
            gcp.pixels.append(pixel)
            gcp.lines.append(line)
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


MIN_RAY_ANGLE_DEG = 1.0  # rays closer than this to parallel do not fix a point's depth


def image_resolver(model, views=()):
    """name -> (cam_from_world, camera) of a COLMAP image (by its name) or, failing that, a thermal
    view (by its file name or stem, through its exact thermal model and the rig), or None."""
    thermal = {}
    for v in views:
        thermal.setdefault(v.image_path.name, v)
        thermal.setdefault(v.name, v)

    def resolve(name):
        image = model.image_by_name(name)
        if image is not None:
            return image.cam_from_world, model.cameras[image.camera_id]
        view = thermal.get(name)
        return (view.thermal_from_world, view.camera) if view is not None else None

    return resolve


def locate_gcps(gcps: list[ControlPoint], resolve, path=None) -> None:
    """Triangulate the GCPs given by pixels through each image's exact camera model; resolve:
    image_resolver(...) (a ColmapModel is taken as its COLMAP images alone)."""
    if not callable(resolve):
        resolve = image_resolver(resolve)
    for g in gcps:
        g.observations = []
        for k, (image_name, px, py) in enumerate(g.pixels):
            at = f"line {g.lines[k]}: " if k < len(g.lines) else ""
            found = resolve(image_name)
            if found is None:
                raise InputError(f"{at}GCP {g.name!r}: no image {image_name!r} in the COLMAP model or the thermal "
                                 "images", path)
            pose, camera = found
            if not (0 <= px <= camera.width and 0 <= py <= camera.height):
                raise InputError(f"{at}GCP {g.name!r}: pixel ({px}, {py}) is outside {image_name} "
                                 f"({camera.width} x {camera.height})", path)
            g.observations.append((pose, camera, np.array([px, py], np.float64), image_name))
        if g.local is not None or not g.pixels:
            continue
        rays = []
        for pose, camera, xy, image_name in g.observations:
            ray = camera.ray_from_img([xy])[0]
            if not np.all(np.isfinite(ray)):
                raise InputError(f"GCP {g.name!r}: pixel ({xy[0]}, {xy[1]}) is outside {image_name}'s camera model",
                                 path)
            world_from_cam = pose.inverse()
            direction = world_from_cam.rotation @ ray
            rays.append((world_from_cam.translation, direction / np.linalg.norm(direction)))
        if len(rays) < 2:
            raise InputError(f"GCP {g.name!r} is seen in one image: triangulating it needs two or more", path)
        directions = np.array([d for _, d in rays])
        widest = math.degrees(math.acos(min(1.0, float(np.min(np.abs(directions @ directions.T))))))
        if widest < MIN_RAY_ANGLE_DEG:
            raise InputError(f"GCP {g.name!r}: its rays from {len(rays)} images are within {widest:.2f} deg of "
                             "parallel, so its depth is undetermined (click it in images taken further apart)", path)
        g.local = triangulate(rays)
        errs = [np.linalg.norm(camera.img_from_cam(pose.apply(g.local[None]))[0] - xy)
                for pose, camera, xy, _ in g.observations]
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
    loo_residuals: dict = field(default_factory=dict)  # name -> (3,) against the fit of the other control points
    precision: dict | None = None  # 1-sigma rotation (deg) and scale (ppm) the points' layout allows

    def summary(self) -> dict:
        def rows(d, loo=None):
            out = {k: {"east_m": float(v[0]), "north_m": float(v[1]), "up_m": float(v[2]),
                       "error_m": float(np.linalg.norm(v))} for k, v in d.items()}
            for k, v in (loo or {}).items():
                if k in out:
                    out[k]["loo_error_m"] = float(np.linalg.norm(v))
            return out

        def rms(d):
            return float(np.sqrt(np.mean([np.sum(np.square(v)) for v in d.values()]))) if d else None

        t = self.transform
        return {"scale": t.scale, "rotation": t.rotation.tolist(), "translation": t.translation.tolist(),
                "matrix": t.matrix().tolist(), "rms_m": rms(self.residuals), "check_rms_m": rms(self.check_errors),
                "residuals": rows(self.residuals, self.loo_residuals), "check_errors": rows(self.check_errors),
                "outliers": self.outliers, "local_offset": self.offset.tolist(), "sources": self.sources,
                "warnings": self.warnings, **({"gps_along_track": self.along_track} if self.along_track else {}),
                **({"precision": self.precision} if self.precision else {})}


def _rotation_vector(v: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-15:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def refine_on_pixels(transform: Similarity, gcps: list[ControlPoint], iterations: int = 10) -> Similarity:
    """The similarity that best reprojects the control points' surveyed coordinates onto the pixels
    they were clicked at (Gauss-Newton on the 7 parameters, from the triangulated fit). A
    triangulated point is precise across the rays and poor along them; fitting the pixels weighs
    each direction as the images measured it, where the 3D fit weighs all alike."""
    obs = [(g.world, pose, camera, xy) for g in gcps for pose, camera, xy, _ in g.observations]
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

    # the observations grouped by camera model, each group projected in one call
    groups = {}
    for world, pose, camera, xy in obs:
        groups.setdefault(id(camera), (camera, []))[1].append((world, pose, xy))
    stacked = [(camera, np.array([w for w, _, _ in rows]) - centre, np.array([p.rotation for _, p, _ in rows]),
                np.array([p.translation for _, p, _ in rows]), np.array([xy for _, _, xy in rows]))
               for camera, rows in groups.values()]

    def residuals(params):
        q, sigma, b = parts(params)
        out = []
        for camera, world, rotations, translations, xy in stacked:
            local = sigma * world @ q.T + b
            cam = np.einsum("kij,kj->ki", rotations, local) + translations
            out.append((camera.img_from_cam(cam) - xy).ravel())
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


BLUNDER_SIGMAS = 6.0  # a point whose deleted residual is beyond this many sigmas of the others' fit is a blunder
EXACT_DELETION_MAX = 60  # up to this many points every deleted residual is a fit of its own; beyond, the
#                          ordinary residual stands for it (one point moves a large fit little)
MIN_FOR_BLUNDERS = 4  # with 3 points every subset fit is exact: a blunder cannot be found
AMBIGUOUS_RATIO = 1.5  # two fits whose sigmas are this close explain the points equally well


def _sigma(residuals: np.ndarray) -> float:
    """Per-axis standard error of a similarity fit of m points from its residual vectors (m, 3):
    3m observations less the 7 parameters."""
    m = len(residuals)
    return float(np.sqrt(np.sum(np.square(residuals)) / max(3 * m - 7, 1)))


def _deleted(src, dst, keep, floor):
    """For each kept point: (its residual against the fit of the other kept points, that fit's
    sigma). A blunder bends a least-squares fit towards itself (its own residual shrinks, the
    others grow); the fit without it does not, which is why each point is judged by the others."""
    idx = np.flatnonzero(keep)
    out = {}
    if len(idx) > EXACT_DELETION_MAX:
        t = umeyama(src[idx], dst[idx])
        r = t.apply(src[idx]) - dst[idx]
        sigma = _sigma(r)
        return {int(i): (float(np.linalg.norm(ri)), sigma) for i, ri in zip(idx, r)}
    for i in idx:
        others = idx[idx != i]
        t = umeyama(src[others], dst[others])
        out[int(i)] = (float(np.linalg.norm(t.apply(src[i][None])[0] - dst[i])),
                       _sigma(t.apply(src[others]) - dst[others]))
    return out


def _deleted_on_pixels(src, dst, keep, names, refine, pixels):
    """_deleted in the images, where clicks were measured: each kept point's RMS pixel error
    against the fit (refined on the pixels) of the others, and that fit's sigma per pixel
    coordinate. A triangulated point is poor along its rays (a small thermal camera's marker
    13 m away is 10 to 20 cm off in depth from half a pixel of clicking), so metres would call a
    clean point a blunder where pixels do not."""
    idx = np.flatnonzero(keep)
    out = {}
    for i in idx:
        others = idx[idx != i]
        kept = {names[k] for k in others}
        t = refine(umeyama(src[others], dst[others]), kept)
        errors = pixels(t, kept | {names[i]})
        own = errors[names[i]]
        rest = np.concatenate([errors[n] for n in kept])
        sigma = float(np.sqrt(np.sum(np.square(rest)) / max(rest.size - 7, 1)))
        out[int(i)] = (float(np.sqrt(np.mean(np.sum(np.square(own), axis=1)))), sigma)
    return out


def _blunder(deleted: dict, floor: float) -> int | None:
    """The kept point most beyond the others' fit, when it is a blunder."""
    scores = {i: d / max(sigma, 1e-300) for i, (d, sigma) in deleted.items()
              if d > max(BLUNDER_SIGMAS * sigma, floor)}
    return max(scores, key=scores.get) if scores else None


def _ambiguous(deleted: dict, worst: int, floor: float) -> int | None:
    """Another kept point whose removal leaves a fit as tight as removing `worst` does: the points
    cannot tell which of the two is wrong (with few points, a blunder's error can lie in the
    directions a similarity absorbs). A fit that still holds the blunder is loose; two tight ones
    mean two explanations."""
    tight = AMBIGUOUS_RATIO * max(deleted[worst][1], floor / BLUNDER_SIGMAS)
    return next((j for j, (_, sigma) in deleted.items() if j != worst and sigma <= tight), None)


def precision(src, dst, t: Similarity, sigma: float) -> tuple[float, float]:
    """(1-sigma rotation error in degrees, 1-sigma scale error in ppm) of a similarity fitted to
    these points with sigma (metres, per axis) of noise: the least-squares covariance of the 7
    parameters about the points' centre. It is how well the points' layout fixes the fit: a
    layout near a line leaves the rotation about it to the noise."""
    centred = (src - src.mean(axis=0)) @ t.rotation.T * t.scale  # in the CRS, metres
    jac = np.zeros((3 * len(src), 7))
    for k, x in enumerate(centred):
        jac[3 * k:3 * k + 3, :3] = -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])
        jac[3 * k:3 * k + 3, 3] = x
        jac[3 * k:3 * k + 3, 4:] = np.eye(3)
    try:
        cov = sigma ** 2 * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return math.inf, math.inf
    rotation = math.degrees(math.sqrt(max(float(np.max(np.linalg.eigvalsh(cov[:3, :3]))), 0.0)))
    return rotation, math.sqrt(max(float(cov[3, 3]), 0.0)) * 1e6


ROTATION_REFUSE_DEG = 1.0  # a layout that fixes the rotation no better than this (1 sigma) is refused ...
ROTATION_WARN_DEG = 0.5  # ... and one no better than this is said so (a GPS-only strip flight: ~0.3)
PIXEL_FLOOR_PX = 3.0  # on the pixels, a point closer than this to the others' fit is never a blunder
CHECK_WARN_RATIO = 5.0  # a check point this many times the control RMS off (and beyond the floor) is said so


def fit(pairs: list[tuple[str, np.ndarray, np.ndarray, str]], sources, path=None, refine=None,
        pixels=None) -> GeoFit:
    """pairs: (name, local (3,), world (3,), role). Robust by deleted residuals: each control point
    is judged against the fit of the others, and the one most beyond BLUNDER_SIGMAS of that fit's
    own sigma (and a floor) is left out, then the next, until none is. When another point's
    removal explains the rest as well, the points cannot tell the blunder: an InputError says so
    instead of choosing. refine(transform, names of the kept control points) -> transform refines
    a fit when given; pixels(transform, names) -> {name: (k, 2) pixel errors} of clicked control
    points. When every control point was clicked, points are judged on their pixels
    (PIXEL_FLOOR_PX), else in metres (OUTLIER_FLOOR_M). A layout that fixes the rotation no better
    than ROTATION_REFUSE_DEG is refused; each control point's leave-one-out residual is reported."""
    control = [p for p in pairs if p[3] == "control"]
    if len(control) < 3:
        raise InputError(f"a georeference needs at least 3 control points or cameras, got {len(control)}", path)
    src = np.array([p[1] for p in control])
    dst = np.array([p[2] for p in control])
    names = [p[0] for p in control]
    spread = np.ptp(src, axis=0).max()
    for what, pts in (("reconstruction positions", src), ("surveyed coordinates", dst)):
        if np.ptp(pts, axis=0).max() <= 1e-9 * max(np.abs(pts).max(), 1.0):
            raise InputError(f"the control points' {what} all coincide: a fit needs points spread out", path)
    if np.linalg.matrix_rank(src - src.mean(axis=0), tol=1e-9 * max(spread, 1e-12)) < 2:
        distinct = np.unique(np.round(src / max(spread, 1e-12), 9), axis=0)
        if len(distinct) < 3:
            same = [names[k] for k in range(len(src)) if np.linalg.norm(src[k] - src[0]) <= 1e-9 * spread]
            raise InputError(f"control points {', '.join(map(repr, same))} are at one place in the model: a fit "
                             "needs three distinct points not on one line; remove the duplicate or correct it", path)
        raise InputError("the control points are collinear: the rotation about their line is undetermined", path)
    on_pixels = refine is not None and pixels is not None and len(control) <= EXACT_DELETION_MAX
    if on_pixels:
        try:
            on_pixels = set(pixels(umeyama(src, dst), set(names))) == set(names)
        except KeyError:
            on_pixels = False
    floor, unit = (PIXEL_FLOOR_PX, "px") if on_pixels else (OUTLIER_FLOOR_M, "m")
    keep = np.ones(len(control), bool)
    outliers, warnings = [], []
    if len(control) < MIN_FOR_BLUNDERS:
        warnings.append(f"{len(control)} control points: a blunder among them cannot be found (it takes "
                        f"{MIN_FOR_BLUNDERS} or more); check their residuals")
    while keep.sum() >= MIN_FOR_BLUNDERS:
        deleted = (_deleted_on_pixels(src, dst, keep, names, refine, pixels) if on_pixels
                   else _deleted(src, dst, keep, floor))
        worst = _blunder(deleted, floor)
        if worst is None:
            break
        if keep.sum() - 1 < 3:
            break
        other = _ambiguous(deleted, worst, floor) if keep.sum() <= EXACT_DELETION_MAX else None
        if other is not None:
            raise InputError(
                f"the control points cannot tell a blunder: leaving out {names[worst]!r} or "
                f"{names[other]!r} explains the others equally well ({int(keep.sum())} points in the fit); "
                "add control points or check these two", path)
        keep[worst] = False
        outliers.append({"name": names[worst], f"error_{unit}": deleted[worst][0]})
    t = umeyama(src[keep], dst[keep])
    kept_names = [n for n, k in zip(names, keep) if k]
    sigma_m = max(_sigma(t.apply(src[keep]) - dst[keep]), OUTLIER_FLOOR_M / BLUNDER_SIGMAS)
    rotation_sigma, scale_sigma = precision(src[keep], dst[keep], t, sigma_m)
    if rotation_sigma > ROTATION_WARN_DEG:
        warnings.append(f"the control points fix the rotation only to +-{rotation_sigma:.2f} degrees (1 sigma): "
                        "points further apart or off their common line would fix it better")
    if refine is not None:
        t = refine(t, set(kept_names))
    residuals = {p[0]: t.apply(p[1][None])[0] - p[2] for p, k in zip(control, keep) if k}
    for o in outliers:  # its error against the fit it is not part of
        p = next(p for p in control if p[0] == o["name"])
        o["error_m"] = float(np.linalg.norm(t.apply(p[1][None])[0] - p[2]))
        if on_pixels:
            o["error_px"] = float(np.sqrt(np.mean(np.sum(np.square(pixels(t, {o["name"]})[o["name"]]), axis=1))))
    if len(outliers) > len(control) / 3:
        warnings.append(f"{len(outliers)} of {len(control)} control points were left out as blunders: check the "
                        "file (a shifted column, a wrong CRS for some points?)")
    loo = {}
    if keep.sum() > 3 and keep.sum() <= EXACT_DELETION_MAX:
        for i in np.flatnonzero(keep):
            others = keep & (np.arange(len(keep)) != i)
            ti = umeyama(src[others], dst[others])
            if refine is not None:
                ti = refine(ti, {n for n, k in zip(names, others) if k})
            loo[names[i]] = ti.apply(src[i][None])[0] - dst[i]
    checks = {p[0]: t.apply(p[1][None])[0] - p[2] for p in pairs if p[3] == "check"}
    rms = float(np.sqrt(np.mean([np.sum(np.square(v)) for v in residuals.values()])))
    for name, e in checks.items():
        err = float(np.linalg.norm(e))
        if err > max(CHECK_WARN_RATIO * rms, 2 * OUTLIER_FLOOR_M):
            warnings.append(f"check point {name!r} is {err:.3f} m off the fit, {err / max(rms, 1e-12):.0f} times the "
                            f"control points' RMS ({rms:.3f} m): a blunder in it, or the fit is wrong there")
    result = GeoFit(t, residuals, checks, outliers, local_offset(np.array([p[2] for p in pairs])), list(sources),
                    warnings, loo_residuals=loo)
    result.precision = {"rotation_deg": rotation_sigma, "scale_ppm": scale_sigma, "noise_m": sigma_m,
                        "judged_on": unit}
    return result


def require_determined(result: GeoFit, path=None) -> None:
    """Refuse a fit whose points' layout fixes the rotation no better than ROTATION_REFUSE_DEG
    (1 sigma): nearly on a line, or in a patch small against their noise. Judged on the final fit
    (an iterated one, such as the GPS along-track fit, is loose in its first rounds)."""
    p = result.precision
    if p and p["rotation_deg"] > ROTATION_REFUSE_DEG:
        raise InputError(f"the control points fix the rotation only to +-{p['rotation_deg']:.1f} degrees (1 sigma, "
                         f"at {p['noise_m'] * 100:.1f} cm of noise): they lie nearly on a line or in a small patch; "
                         "add points off that line, further apart", path)


def pixel_errors(transform: Similarity, gcps: list[ControlPoint]) -> dict:
    """{name: (k, 2) reprojection errors in pixels} of each GCP's surveyed position, taken into the
    reconstruction by the inverse of `transform`, in the images it was clicked in."""
    inverse_r = transform.rotation.T
    out = {}
    for g in gcps:
        local = inverse_r @ (g.world - transform.translation) / transform.scale
        out[g.name] = np.array([camera.img_from_cam(pose.apply(local[None]))[0] - xy
                                for pose, camera, xy, _ in g.observations]).reshape(-1, 2)
    return out


def resolve_crs(spec: str, lonlat=None, path=None):
    """A pyproj CRS from "EPSG:n" / WKT / "auto-utm" (the UTM zone of lonlat: a (lon, lat) in degrees)."""
    try:
        from pyproj import CRS
    except ImportError:
        from ..base.packages import missing_package

        raise InputError(missing_package("Coordinate reference systems", "pyproj", "pyproj", bundled=True),
                         path) from None
    if spec == "auto-utm":
        if lonlat is None:
            raise InputError("[georeference] crs = 'auto-utm' needs the images' GPS (gps = 'exif') to pick a zone",
                             path)
        return CRS.from_epsg(utm_zone(*lonlat))
    try:
        return CRS.from_user_input(spec)
    except Exception as exc:  # pyproj's CRSError and friends
        raise InputError(f"[georeference] crs {spec!r} is not a CRS pyproj knows ({exc})", path) from None


AREA_MARGIN_DEG = 0.5  # positions this far past a CRS's area of use are still taken as inside it
SCALE_WARNING = 0.01  # a CRS whose lengths at the survey differ from metres by more than this is said so


def _horizontal(crs):
    """The horizontal part of a compound CRS (the CRS itself otherwise)."""
    return crs.sub_crs_list[0] if crs.is_compound and crs.sub_crs_list else crs


def utm_zone(lon: float, lat: float) -> int:
    """The EPSG code of the WGS 84 UTM zone holding lon, lat (degrees)."""
    return (32600 if lat >= 0 else 32700) + int((lon + 180) // 6) % 60 + 1


def require_projected(crs, lonlat=None, path=None) -> None:
    """A twin lives in a projected CRS in metres: eastings, northings and a height. Geographic
    (degrees), geocentric and vertical-only CRSs are refused (a similarity into degrees mixes
    degrees and metres), and so are projected CRSs in feet (every area and length of the report
    is in metres)."""
    where = f" (here its UTM zone is EPSG:{utm_zone(*lonlat)})" if lonlat is not None else ""
    if not crs.is_projected:
        raise InputError(f"[georeference] crs {crs.to_string()} ({crs.name}) is a {crs.type_name}, not a projected "
                         f"CRS: a twin is placed in eastings, northings and heights in metres, e.g. a UTM zone{where}",
                         path)
    units = {a.unit_name for a in _horizontal(crs).axis_info}
    if units != {"metre"}:
        raise InputError(f"[georeference] crs {crs.to_string()} ({crs.name}) measures in {', '.join(sorted(units))}: "
                         f"Thermal Twin places twins in metres; use a metric CRS{where}", path)


def crs_warnings(crs, lonlat: np.ndarray, what: str) -> list[str]:
    """Warnings for positions (k, 2) of lon, lat degrees outside the CRS's area of use (naming the
    UTM zone they are in), and for a CRS whose scale at their centre is far from 1 (Web Mercator)."""
    lonlat = np.asarray(lonlat, np.float64).reshape(-1, 2)
    lonlat = lonlat[np.all(np.isfinite(lonlat), axis=1)]
    if not len(lonlat):
        return []
    horizontal = _horizontal(crs)
    area = horizontal.area_of_use
    lon, lat = (float(v) for v in np.median(lonlat, axis=0))
    if area is not None:
        west, south, east, north = area.bounds
        lons = lonlat[:, 0] if west <= east else np.where(lonlat[:, 0] < west, lonlat[:, 0] + 360, lonlat[:, 0])
        east = east if west <= east else east + 360
        outside = ((lons < west - AREA_MARGIN_DEG) | (lons > east + AREA_MARGIN_DEG)
                   | (lonlat[:, 1] < south - AREA_MARGIN_DEG) | (lonlat[:, 1] > north + AREA_MARGIN_DEG))
    k = _length_scale(horizontal, lon, lat)
    if area is not None and outside.any():
        return [f"{int(outside.sum())} of {len(lonlat)} {what} lie outside the area of use of "
                f"{crs.to_string()} ({horizontal.name}: longitude {west:g} to {area.bounds[2]:g}, latitude "
                f"{south:g} to {north:g}); they are at longitude {lon:.3f}, latitude {lat:.3f}, in UTM zone "
                f"EPSG:{utm_zone(lon, lat)}: a CRS outside its area distorts lengths"
                + (f" (by {k:.4f} there)" if k is not None else "")]
    if k is not None and abs(k - 1) > SCALE_WARNING:
        return [f"{crs.to_string()} ({horizontal.name}) scales lengths by {k:.4f} at the survey (longitude "
                f"{lon:.3f}, latitude {lat:.3f}): its 'metres' are not metres on the ground there, and the "
                f"report's areas and lengths are in its units; a UTM zone (EPSG:{utm_zone(lon, lat)}) is not"]
    return []


def _length_scale(crs, lon: float, lat: float) -> float | None:
    """The projection's mean point scale at lon, lat (sqrt of the areal scale), None where pyproj
    cannot say."""
    try:
        from pyproj import Proj

        k = math.sqrt(Proj(crs).get_factors(lon, lat).areal_scale)
    except Exception:  # pyproj cannot compute factors for every projection
        return None
    return k if math.isfinite(k) else None


def lonlat_of(crs, world: np.ndarray) -> np.ndarray:
    """(k, 2) longitude, latitude of (k, 3) CRS coordinates (NaN where the CRS cannot invert them)."""
    from pyproj import Transformer

    to_geo = Transformer.from_crs(_horizontal(crs), "EPSG:4326", always_xy=True)
    world = np.asarray(world, np.float64).reshape(-1, 3)
    lon, lat = to_geo.transform(world[:, 0].tolist(), world[:, 1].tolist(), errcheck=False)
    return np.column_stack([np.asarray(lon, np.float64), np.asarray(lat, np.float64)])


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
