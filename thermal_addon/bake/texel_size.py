"""`[bake] resolution = "auto"`: a texel about one image pixel on the surface.

The pixel footprint of a view is the side of the square a pixel covers on the mesh: the pixel's
solid angle times the squared distance, over the cosine of the incidence, square-rooted; taken
at the median of a grid of pixels the mesh is seen in, then the median over the views. The
texture's side is the mesh's UV-to-surface scale (the longer side of a texel, area-weighted
median over the faces) over that footprint, rounded up to a multiple of 16 and capped by memory.
On the real DJI survey at 1024^2 a texel was 1.5 image pixels and at 2048^2 0.74; the held-out
error fell from 0.79 to 0.74 C between them (README, "Real survey"); an unseen flight whose
terrain filled 7 % of its texture had texels of 8 pixels (issue #34).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..base.errors import InputError
from ..base.weighted import weighted_median

GRID_STEP_PX = 16  # footprints sampled every 16th pixel: about a thousand rays a view, enough for a median
GB_PER_MEGATEXEL = 0.2  # the bake's peak memory per megatexel (README, "Speed": 0.97 GB + 0.20 GB/Mtexel)
MEMORY_SHARE = 0.25  # of the machine's memory, for the texture's part of a bake
ASSUMED_UNWRAP_FILL = 0.6  # a mesh without UVs: the share of the texture Blender's unwrap is taken to fill


@dataclass(frozen=True)
class AutoResolution:
    resolution: int
    pixel_footprint: float  # median over the views, reconstruction units
    texel: float  # the texel's longer side on the surface at `resolution`, same units
    texel_short: float  # its shorter side (UVs stretched to the square make texels rectangles)
    wanted: int  # the resolution a texel of one footprint needs, before the memory cap
    note: str

    def summary(self) -> dict:
        return {"resolution": self.resolution, "pixel_footprint": self.pixel_footprint, "texel": self.texel,
                "texel_short": self.texel_short, "texel_over_footprint": self.texel / self.pixel_footprint,
                "wanted": self.wanted, "note": self.note}


def pixel_footprint(camera, cam_from_world, rays, step: int = GRID_STEP_PX) -> float | None:
    """Median footprint (reconstruction units) of the view's pixels on the mesh (rays: a
    SceneRays of it), or None when the view sees none of it."""
    cols, rows = np.meshgrid(np.arange(0, camera.width - 1, step) + 0.5, np.arange(0, camera.height - 1, step) + 0.5)
    centre = np.column_stack([cols.ravel(), rows.ravel()])
    corner = [camera.ray_from_img(centre + d) for d in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))]
    r00, r10, r01 = (r / np.linalg.norm(r, axis=1, keepdims=True) for r in corner)
    solid = np.linalg.norm(np.cross(r10 - r00, r01 - r00), axis=1)  # steradians of a pixel (small)
    world_from_cam = cam_from_world.inverse()
    dirs = r00 @ world_from_cam.rotation.T
    ok = np.flatnonzero(np.all(np.isfinite(dirs), axis=1) & np.isfinite(solid))
    if not ok.size:
        return None
    origin = world_from_cam.translation
    ray, tri, bary = rays.first_hits(np.repeat(origin[None], ok.size, 0), dirs[ok])
    if not len(ray):
        return None
    points = np.einsum("ij,ijk->ik", bary, rays.mesh.triangles[tri])
    dist = np.linalg.norm(points - origin, axis=1)
    cos = np.abs(np.einsum("ij,ij->i", rays.mesh.face_normals[tri], dirs[ok][ray]))
    keep = cos > 0.05  # a grazing hit's footprint runs off to infinity; the bake drops those samples anyway
    if not keep.any():
        return None
    return float(np.median(np.sqrt(solid[ok][ray][keep] * dist[keep] ** 2 / cos[keep])))


def uv_scale(triangles: np.ndarray, uv: np.ndarray | None) -> tuple[float, float, str]:
    """(longer, shorter) side on the surface of a texel of a 1x1 texture (reconstruction units),
    area-weighted medians over the faces, and a note (triangles (M, 3, 3); uv (M, 3, 2) or None:
    no UVs yet, Blender unwraps them, and a fill of ASSUMED_UNWRAP_FILL is taken)."""
    e1, e2 = triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    if uv is None:
        side = float(np.sqrt(area.sum() / ASSUMED_UNWRAP_FILL))
        return side, side, f"the mesh has no UVs: Blender's unwrap is taken to fill {ASSUMED_UNWRAP_FILL:.0%}"
    d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    det = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    good = (np.abs(det) > 1e-15) & (area > 0)
    if not good.any():
        raise InputError("resolution = 'auto': the mesh's UVs are degenerate (every face has zero UV area)")
    # surface from UV: J = [e1 e2] [d1 d2]^-1, per face; its singular values are the texel's sides
    inv = np.stack([np.stack([d2[:, 1], -d2[:, 0]], 1), np.stack([-d1[:, 1], d1[:, 0]], 1)], 1) / det[:, None, None]
    jac = np.stack([e1, e2], axis=2)[good] @ inv[good]  # (M, 3, 2): columns along u and v
    sv = np.linalg.svd(jac, compute_uv=False)
    weights = area[good]
    return weighted_median(sv[:, 0], weights), weighted_median(sv[:, 1], weights), ""


def memory_cap(total_bytes: int | None = None) -> int:
    """The largest texture side whose bake fits MEMORY_SHARE of the machine's memory."""
    if total_bytes is None:
        try:
            total_bytes = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (ValueError, OSError, AttributeError):  # not POSIX: a 16 GB machine
            total_bytes = 16 << 30
    megatexels = max(MEMORY_SHARE * total_bytes / 2**30 / GB_PER_MEGATEXEL, 1.0)
    return int(min(16384, max(256, np.sqrt(megatexels * 1e6) // 16 * 16)))


def auto_resolution(views, triangles: np.ndarray, uv: np.ndarray | None, rays, cap: int | None = None
                    ) -> AutoResolution:
    """views: the survey's ThermalViews; triangles/uv per face; rays: a SceneRays of the mesh."""
    feet = [f for v in views if (f := pixel_footprint(v.camera, v.thermal_from_world, rays)) is not None]
    if not feet:
        raise InputError("resolution = 'auto': no view sees the mesh, so there is no pixel footprint to size the "
                         "texels by (give [bake] resolution a number)")
    foot = float(np.median(feet))
    longer, shorter, note = uv_scale(triangles, uv)
    wanted = int(max(16, -(-np.ceil(longer / foot) // 16) * 16))
    cap = memory_cap() if cap is None else cap
    resolution = min(wanted, cap)
    notes = [f"texel {longer / resolution:.3g} x {shorter / resolution:.3g} against a pixel footprint of "
             f"{foot:.3g} (median over {len(feet)} views)"]
    if resolution < wanted:
        notes.append(f"capped at {cap}^2 by memory ({wanted}^2 would make a texel one pixel)")
    if note:
        notes.append(note)
    return AutoResolution(resolution, foot, longer / resolution, shorter / resolution, wanted, "; ".join(notes))
