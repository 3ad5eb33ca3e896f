"""The rig of a dual-sensor camera from two reconstructions of the same shots.

A drone's RGB + thermal pairs give two structure-from-motion models: one of the RGB images (the
survey's geometry) and one of the thermal images alone, each in its own frame and scale. For
every pair, thermal_from_world (thermal frame) = thermal_from_rgb o rgb_from_world (RGB frame) o
S^-1, where S is the similarity from the RGB frame to the thermal frame and thermal_from_rgb is
the rig (DESIGN.md, Rig: X_thermal = R X_rgb + t, RGB units). Both S (7 parameters) and the rig (6)
are unknown: hand-eye calibration with scale. They are solved together by least squares over the
pairs' rotations and camera centres, robustly (a pair one of the two models got wrong is named
and left out).

Hand-written Gauss-Newton: 13 parameters and a few hundred residuals, where scipy is not in the
extension's bundle and would be its largest wheel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..base.conventions import Rigid3, rotation_angle_deg
from ..base.errors import InputError
from ..geo.georeference import Similarity, umeyama

MIN_PAIRS = 3
OUTLIER_SIGMAS = 3.0
PRIOR_WEIGHT = 0.003  # of the rig's offset, against centre residuals of weight 1 per pair


@dataclass
class RigSolution:
    rig: Rigid3  # thermal_from_rgb, RGB reconstruction units
    rgb_to_thermal: Similarity  # S: the RGB model's frame into the thermal model's
    pairs: list[str]  # the pairs used
    left_out: dict[str, str] = field(default_factory=dict)  # pair: why
    rotation_rms_deg: float = 0.0  # over the used pairs: thermal orientation against rig o RGB
    centre_rms: float = 0.0  # the same for camera centres, RGB units

    @property
    def angle_deg(self) -> float:
        return rotation_angle_deg(self.rig.rotation)


def _rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis times angle) of rotation matrices (..., 3, 3), smooth through zero
    (atan2 of the skew part's norm and the trace: no arccos near 1, no branch)."""
    v = 0.5 * np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    sin = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = np.arctan2(sin, 0.5 * (np.trace(r, axis1=-2, axis2=-1)[..., None] - 1.0))
    return v * np.where(sin > 1e-12, angle / np.maximum(sin, 1e-300), 1.0)


def _rotation(w: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(w, dtype=np.float64).reshape(3, 1))[0]


def _chordal_mean(rotations) -> np.ndarray:
    u, _, vt = np.linalg.svd(np.sum(rotations, axis=0))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    return u @ d @ vt


class _Problem:
    """Parameters: [w_S, t_S, log s, w_X, t_X], rotations as left updates of the initial ones."""

    def __init__(self, rgb: list[Rigid3], thermal: list[Rigid3], s0: Similarity, x0: Rigid3, depth: float):
        self.rp = np.array([p.rotation for p in rgb])
        self.cp = np.array([p.centre for p in rgb])
        self.rt = np.array([t.rotation for t in thermal])
        self.ct = np.array([t.centre for t in thermal])
        self.s0, self.x0, self.depth = s0, x0, depth

    def unpack(self, p):
        rs = _rotation(p[0:3]) @ self.s0.rotation
        ts = self.s0.translation + p[3:6]
        s = self.s0.scale * np.exp(p[6])
        rx = _rotation(p[7:10]) @ self.x0.rotation
        return rs, ts, s, rx, self.x0.translation + p[10:13]

    def residuals(self, p) -> np.ndarray:
        """(n, 6): rotation error times the scene depth and centre error, both RGB units."""
        rs, ts, s, rx, tx = self.unpack(p)
        predicted = np.einsum("ij,njk,lk->nil", rx, self.rp, rs)  # R_X R_P R_S^T
        err = np.einsum("nij,nkj->nik", predicted, self.rt)
        rot = _rotvec(err) * self.depth
        thermal_centre = self.cp - np.einsum("nji,j->ni", self.rp, rx.T @ tx)  # in the RGB frame
        centre = (s * thermal_centre @ rs.T + ts - self.ct) / s
        return np.hstack([rot, centre])

    def prior(self, p) -> np.ndarray:
        """A weak pull of the rig's offset to zero: where the views do not determine it (all of
        them looking one way leaves the offset along the optical axis to the similarity), it stays
        at zero instead of wandering; elsewhere its bias is below a thousandth of the data's."""
        return PRIOR_WEIGHT * (self.x0.translation + p[10:13])

    def solve(self, weights: np.ndarray, iterations: int = 60) -> np.ndarray:
        p = np.zeros(13)
        lam = 1e-3
        w = np.repeat(np.sqrt(weights), 6)

        def f(q):
            return np.concatenate([self.residuals(q).ravel() * w, self.prior(q)])

        cost = np.sum(f(p) ** 2)
        for _ in range(iterations):
            r = f(p)
            jac = np.empty((r.size, 13))
            for k in range(13):
                h = np.zeros(13)
                h[k] = 1e-7
                jac[:, k] = (f(p + h) - f(p - h)) / 2e-7
            jtj, jtr = jac.T @ jac, jac.T @ r
            step = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), -jtr)
            new_cost = np.sum(f(p + step) ** 2)
            if new_cost < cost:
                p, lam = p + step, lam / 10
                done = cost - new_cost < 1e-14 * max(cost, 1e-30)
                cost = new_cost
                if done or np.linalg.norm(step) < 1e-12:
                    break
            else:
                lam *= 10
        return p


def rig_from_pairs(rgb_from_world: dict[str, Rigid3], thermal_from_world: dict[str, Rigid3],
                   depth: float) -> RigSolution:
    """rgb_from_world and thermal_from_world by pair name, each in its own model; depth: a typical
    distance from the RGB cameras to what they see, RGB units (weighs a rotation error as the
    displacement it makes there)."""
    names = sorted(set(rgb_from_world) & set(thermal_from_world))
    if len(names) < MIN_PAIRS:
        raise InputError(f"the rig needs at least {MIN_PAIRS} pairs registered in both the RGB and the thermal "
                         f"reconstruction, found {len(names)}")
    rgb = [rgb_from_world[n] for n in names]
    thermal = [thermal_from_world[n] for n in names]
    s0 = umeyama(np.array([p.centre for p in rgb]), np.array([t.centre for t in thermal]))
    rx0 = _chordal_mean([t.rotation @ s0.rotation @ p.rotation.T for p, t in zip(rgb, thermal)])
    problem = _Problem(rgb, thermal, s0, Rigid3(rx0, np.zeros(3)), depth)
    keep = np.ones(len(names), dtype=bool)
    left_out: dict[str, str] = {}
    p = np.zeros(13)
    for _ in range(5):  # reweighted: Huber weights on each pair's residual, then the outliers left out
        weights = keep.astype(np.float64)
        for _ in range(4):
            p = problem.solve(weights)
            norm = np.linalg.norm(problem.residuals(p), axis=1)
            sigma = max(1.4826 * np.median(norm[keep]), 1e-5 * depth)  # exact poses: no reweighting
            weights = np.where(keep, np.minimum(1.0, 1.5 * sigma / np.maximum(norm, 1e-30)), 0.0)
        bad = keep & (norm > OUTLIER_SIGMAS * sigma) & (norm > 1e-4 * depth)
        if not bad.any() or keep.sum() - bad.sum() < MIN_PAIRS:
            break
        for i in np.flatnonzero(bad):
            left_out[names[i]] = (f"its thermal pose disagrees with rig o RGB pose by {norm[i]:.3g} units "
                                  f"({norm[i] / sigma:.1f} sigma)")
        keep &= ~bad
    p = problem.solve(keep.astype(np.float64))
    rs, ts, s, rx, tx = problem.unpack(p)
    res = problem.residuals(p)[keep]
    rot_deg = np.degrees(np.linalg.norm(res[:, :3], axis=1) / depth)
    return RigSolution(Rigid3(rx, tx), Similarity(s, rs, ts), [n for n, k in zip(names, keep) if k], left_out,
                       float(np.sqrt(np.mean(rot_deg**2))), float(np.sqrt(np.mean(np.sum(res[:, 3:] ** 2, axis=1)))))


@dataclass
class RigRefinement:
    rig: Rigid3
    camera: object  # cameras.Camera
    rms_px_before: float
    rms_px: float
    observations: int
    points: int


def _triangulate(rays_world: np.ndarray, centres: np.ndarray, point: np.ndarray, n_points: int) -> np.ndarray:
    """Midpoint least squares of each point's rays (unit directions and origins per observation)."""
    m = np.eye(3)[None] - rays_world[:, :, None] * rays_world[:, None, :]
    a = np.zeros((n_points, 3, 3))
    b = np.zeros((n_points, 3))
    np.add.at(a, point, m)
    np.add.at(b, point, np.einsum("nij,nj->ni", m, centres))
    lone = np.bincount(point, minlength=n_points) < 2  # left out: no position to solve (and not used)
    a[lone] = np.eye(3)
    return np.linalg.solve(a, b[..., None])[..., 0]


def refine_rig(rig: Rigid3, camera, rgb_from_world: list[Rigid3], image: np.ndarray, point: np.ndarray,
               xy: np.ndarray, depth: float, iterations: int = 20) -> RigRefinement:
    """The rig and the thermal intrinsics refined on the thermal images' own feature tracks, with
    every thermal pose tied to its RGB pose (thermal_from_world = rig o rgb_from_world, the RGB
    poses fixed): a rig bundle adjustment in which each track's point is re-triangulated from the
    current rig and intrinsics (variable projection), so 6 + the camera's parameters are solved.

    The two reconstructions' hand-eye solve leaves the thermal model's own pose errors in the rig;
    here the thermal images only have to agree with each other through the RGB geometry, which
    fixes the offset along the optical axis and the scale. image, point, xy: per observation the
    index into rgb_from_world, a track index (0..n-1) and the COLMAP pixel."""
    from ..camera.models import Camera

    image, point, xy = np.asarray(image), np.asarray(point), np.asarray(xy, dtype=np.float64)
    n_points = int(point.max()) + 1
    rp = np.array([p.rotation for p in rgb_from_world])
    tp = np.array([p.translation for p in rgb_from_world])
    p0 = np.asarray(camera.params, dtype=np.float64)
    steps = np.concatenate([np.full(3, 1e-6), np.full(3, 1e-6 * depth), np.maximum(np.abs(p0), 1.0) * 1e-6])

    def unpack(q):
        return (_rotation(q[0:3]) @ rig.rotation, rig.translation + q[3:6],
                Camera(camera.model, camera.width, camera.height, tuple(p0 + q[6:])))

    def residuals(q, keep):
        r, t, cam = unpack(q)
        rot = np.einsum("ij,njk->nik", r, rp)  # thermal_from_world rotations
        trans = np.einsum("ij,nj->ni", r, tp) + t
        centres = -np.einsum("nji,nj->ni", rot, trans)
        n = cam.cam_from_img(xy[keep])
        d = np.column_stack([n, np.ones(len(n))])
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        img = image[keep]
        d_world = np.einsum("nji,nj->ni", rot[img], d)
        pts = _triangulate(d_world, centres[img], point[keep], n_points)
        cam_pts = np.einsum("nij,nj->ni", rot[img], pts[point[keep]]) + trans[img]
        return (cam.img_from_cam(cam_pts) - xy[keep]).ravel()

    keep = np.ones(len(xy), dtype=bool)
    counts = np.bincount(point, minlength=n_points)
    keep &= counts[point] >= 2
    q = np.zeros(6 + len(p0))
    before = residuals(q, keep)
    rms_before = float(np.sqrt(np.mean(before**2)))
    lam = 1e-3
    for it in range(iterations):
        r = residuals(q, keep)
        if it in (2, 5):  # drop observations the refined model does not explain (4 px), then re-count
            err = np.linalg.norm(r.reshape(-1, 2), axis=1)
            keep[np.flatnonzero(keep)[err > 4.0]] = False
            counts = np.bincount(point[keep], minlength=n_points)
            keep &= counts[point] >= 2
            r = residuals(q, keep)
        cost = float(r @ r)
        jac = np.empty((r.size, q.size))
        for k in range(q.size):
            h = np.zeros(q.size)
            h[k] = steps[k]
            jac[:, k] = (residuals(q + h, keep) - residuals(q - h, keep)) / (2 * steps[k])
        jtj, jtr = jac.T @ jac, jac.T @ r
        for _ in range(8):
            step = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj)), -jtr)
            new = residuals(q + step, keep)
            if new @ new < cost:
                q, lam = q + step, max(lam / 10, 1e-9)
                break
            lam *= 10
        else:
            break
        if cost - float(new @ new) < 1e-10 * cost:
            break
    r = residuals(q, keep)
    rot, t, cam = unpack(q)
    return RigRefinement(Rigid3(rot, t), cam, rms_before, float(np.sqrt(np.mean(r**2))), int(keep.sum()),
                         int(len(np.unique(point[keep]))))
