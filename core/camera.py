# SPDX-License-Identifier: GPL-3.0-or-later
"""Camera matrices (OpenGL conventions, as Blender's) and pixel rays, in numpy.

The GLSL ``camera_ray`` in lib_common.glsl evaluates the same ray set-up; tests
and the reference use these to build the rays a pass traced.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """World -> view matrix of a camera at `eye` looking at `target` (view looks down -Z)."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    if abs(np.dot(forward, up / np.linalg.norm(up))) > 0.999:
        up = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = right, true_up, -forward
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / np.tan(np.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def orthographic(height: float, aspect: float, near: float, far: float) -> np.ndarray:
    m = np.eye(4)
    m[0, 0] = 2.0 / (height * aspect)
    m[1, 1] = 2.0 / height
    m[2, 2] = -2.0 / (far - near)
    m[2, 3] = -(far + near) / (far - near)
    return m


def orbit_eye(target, distance: float, elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Eye position `distance` from `target`, `elevation_deg` above the XY plane."""
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    offset = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]) * distance
    return np.asarray(target, dtype=np.float64) + offset


@dataclass(frozen=True)
class RaySetup:
    """A view's pixel rays as affine functions of the pixel position, formed in float64.

    For a pixel centre ``p`` (pixel units, row 0 at the bottom) and ``q = p - (width, height) / 2``:
    origin = origin0 + q.x * origin_dx + q.y * origin_dy, direction = direction0 + q.x * direction_dx +
    q.y * direction_dy.  Directions have unit view depth (view-space z = -1), origins lie at view depth
    ``start_depth``.  Both are exactly affine in q for any projection whose near plane is perpendicular
    to the view axis (every Blender camera and viewport, lens shift included), so the shader evaluates
    them per pixel in float32 with no cancellation: no point is unprojected (camera_ray in
    lib_common.glsl reads these six vectors).
    """

    origin0: np.ndarray
    origin_dx: np.ndarray
    origin_dy: np.ndarray
    direction0: np.ndarray
    direction_dx: np.ndarray
    direction_dy: np.ndarray
    perspective: bool
    near_depth: (
        float  # view depth of the near plane (negative: behind the eye, as in Blender's ortho viewport)
    )
    start_depth: float

    def rows(self) -> np.ndarray:
        """(6, 3): origin0, origin_dx, origin_dy, direction0, direction_dx, direction_dy."""
        return np.stack(
            [
                self.origin0,
                self.origin_dx,
                self.origin_dy,
                self.direction0,
                self.direction_dx,
                self.direction_dy,
            ]
        )

    def at(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-space (origin, direction) at pixel positions, in float64: shapes (..., 3)."""
        qx, qy = np.asarray(px, dtype=np.float64)[..., None], np.asarray(py, dtype=np.float64)[..., None]
        return (
            self.origin0 + qx * self.origin_dx + qy * self.origin_dy,
            self.direction0 + qx * self.direction_dx + qy * self.direction_dy,
        )


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors, the same float64 products as np.cross (which costs ~60 us a call on numpy 2
    for one pair: three of them were most of a frame's ray set-up)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


@dataclass(frozen=True)
class _ProjectionRays:
    """The view-space part of a RaySetup: the projection and the target size alone set it."""

    directions: tuple[np.ndarray, np.ndarray, np.ndarray]
    base: tuple[np.ndarray, np.ndarray, np.ndarray]
    base_depth: float
    near_depth: float
    perspective: bool


_projection_rays_kept: dict = {}


def _projection_rays(p: np.ndarray, width: int, height: int) -> _ProjectionRays:
    key = (p.tobytes(), width, height)
    kept = _projection_rays_kept.get(key)
    if kept is not None:
        return kept
    r0, r1, r2, r3 = p
    # The pixel's line is where clip.x = ndc.x * clip.w and clip.y = ndc.y * clip.w: the intersection of
    # two planes, so its direction is (r0 - x r3) x (r1 - y r3) = r0 x r1 + x (r1 x r3) + y (r3 x r0),
    # affine in the NDC (x, y) because r3 x r3 = 0.
    a, bx, by = _cross(r0[:3], r1[:3]), _cross(r1[:3], r3[:3]), _cross(r3[:3], r0[:3])
    scale = -1.0 / a[2]  # unit view depth, pointing down -z (the view's forward)
    ndc_per_px = np.array([2.0 / width, 2.0 / height])
    dirs_v = (a * scale, bx * scale * ndc_per_px[0], by * scale * ndc_per_px[1])
    perspective = bool(np.abs(r3[:3]).max() > 0.0)
    # The near plane is clip.z = -clip.w: (r2 + r3) . (x, 1) = 0.
    near_plane = r2 + r3
    if perspective:
        # The eye: clip.x = clip.y = clip.w = 0.
        eye = np.linalg.solve(np.stack([r0[:3], r1[:3], r3[:3]]), -np.array([r0[3], r1[3], r3[3]]))
        near_t = -(near_plane[:3] @ eye + near_plane[3]) / (near_plane[:3] @ dirs_v[0])
        base = (eye, np.zeros(3), np.zeros(3))  # every ray leaves the eye
        base_depth = float(-eye[2])
        near_depth = base_depth + float(near_t)
    else:
        # The pixel's point on the near plane: r0 . x = ndc.x, r1 . x = ndc.y, r2 . x = -1 (clip.w = 1).
        m = np.linalg.inv(np.stack([r0[:3], r1[:3], r2[:3]]))
        centre = m @ np.array([-r0[3], -r1[3], -1.0 - r2[3]])
        base = (centre, m[:, 0] * ndc_per_px[0], m[:, 1] * ndc_per_px[1])
        base_depth = near_depth = float(-centre[2])
    kept = _ProjectionRays(dirs_v, base, base_depth, near_depth, perspective)
    if len(_projection_rays_kept) > 64:  # a few viewports and cameras; resizing makes new ones
        _projection_rays_kept.clear()
    _projection_rays_kept[key] = kept
    return kept


def ray_setup(
    view_matrix: np.ndarray, projection: np.ndarray, width: int, height: int, start_depth: float | None = None
) -> RaySetup:
    """The view's pixel rays (see RaySetup), starting on the near plane or, with `start_depth`, at that view
    depth if it is further (a draw moves them up to just in front of its surface: a nearby origin)."""
    pr = _projection_rays(np.asarray(projection, dtype=np.float64), int(width), int(height))
    view = np.asarray(view_matrix, dtype=np.float64)
    dirs_v, base = pr.directions, pr.base
    near_depth = pr.near_depth
    depth = near_depth if start_depth is None else max(near_depth, float(start_depth))
    # Along a unit-depth direction the view depth grows by 1 per unit of t.
    t = depth - pr.base_depth
    origin_v = [base[i] + t * dirs_v[i] for i in range(3)]
    inv = np.linalg.inv(view)
    lin = inv[:3, :3]
    return RaySetup(
        origin0=lin @ origin_v[0] + inv[:3, 3],
        origin_dx=lin @ origin_v[1],
        origin_dy=lin @ origin_v[2],
        direction0=lin @ dirs_v[0],
        direction_dx=lin @ dirs_v[1],
        direction_dy=lin @ dirs_v[2],
        perspective=pr.perspective,
        near_depth=near_depth,
        start_depth=depth,
    )


def pixel_rays(view_matrix: np.ndarray, projection: np.ndarray, width: int, height: int):
    """World-space (origin on the near plane, direction) of every pixel centre, (H, W, 3) each, in float64:
    the rays camera_ray (lib_common.glsl) forms, from the same affine set-up."""
    setup = ray_setup(view_matrix, projection, width, height)
    qx = np.arange(width) + 0.5 - width / 2.0
    qy = np.arange(height) + 0.5 - height / 2.0
    gx, gy = np.meshgrid(qx, qy)
    return setup.at(gx, gy)
