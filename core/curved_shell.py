# SPDX-License-Identifier: GPL-3.0-or-later
"""What the GPU's curved tracer draws and reads: one bounding polytope per face (no Blender).

A mesh whose faces are not all affine (core/patches.affine_faces) is drawn face
by face: each face's conservative bounding polytope (core/patches.face_planes)
is rasterised, and each fragment traces its pixel's ray only through that
face's displaced volume (gpu_shaders/curved_frag.glsl), from the polytope's
entry to its exit; the depth test then picks the nearest hit across faces and
objects, so silhouettes and shell-to-shell occlusion come out right by
construction.  The face data the fragment reads lives in one RGBA32F texture,
FACE_TEXELS texels per face (layout below, mirrored by lib_curved.glsl).

Inside a face the ray's trace in texture space (u, v, z) is a curve; it is
followed as straight chords between exactly inverted points.  The number of
chords per ray comes from the face's *chord constant*: the largest midpoint
deviation of a chord from the true trace over the face, per squared length
(measured here on chords through the face's volume), in units of the
tolerances CHORD_TOLERANCE_Z (of the shell's thickness) and
CHORD_TOLERANCE_TEXELS; a ray of length L then takes ceil(L sqrt(c)) chords,
so every chord stays within tolerance where the measured constant holds.
Affine faces have c = 0 and take one chord, which is exact there.

The build is numpy over all faces at once (the chord constants' Newton inversions in blocks of faces, laid
out per axis); CurvedShellCache builds a shell once per mesh content, height field and settings and
hands it to every object using that mesh (each places its polytopes under its own matrix), and after an
edit that keeps the faces rebuilds only those whose corners changed (updated_curved_shell).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import hashlib
import threading
from dataclasses import dataclass

import numpy as np

from . import grouping, patches, pyramids
from .heightfield import HeightField
from .patches import QUAD, PatchMesh

# Face texture layout: texels 0-3 corner position.xyz + uv.x, 4-7 corner normal.xyz + uv.y,
# 8 (kind, chord constant sqrt(c), open-edge bits, seam-edge bits), 9-14 planes (m.xyz, offset),
# 15 the face across each edge (edge_neighbours, -1: none).
# Bit k: edge k (corner k to k + 1) has no neighbouring face (open), or one whose UVs differ there (seam).
FACE_TEXELS = 16
FACES_PER_ROW = 64  # the texture is FACE_TEXELS * FACES_PER_ROW wide, far below every GPU's size limit
MAX_FACE_ROWS = 16384  # its height: OpenGL 4.5 guarantees textures of 16384 texels a side
# Chord tolerances: a depth error of 0.1% of the displacement range is well inside the preview's target
# (p99 <= 1% against Cycles); a tenth of a texel in uv is below what bilinear filtering can show.
CHORD_TOLERANCE_Z = 1e-3
CHORD_TOLERANCE_TEXELS = 0.1
MAX_CHORDS = 32  # GLSL loop bound; 32 chords keep a 12x6 sphere's worst face within tolerance
# The constant is measured on 16 sample chords, not bounded; it is quadrupled (chords x2) for what they miss.
CHORD_SAFETY = 4.0
# The sample chords, as pairs of the 16 points chord_constants() lays out (8 hull corners, then the same
# pulled halfway to the centre), and the Newton steps of their points (quadratic from the flat guess:
# 5 reach float64 round-off on the faces MAX_CHORDS admits).
SAMPLE_CHORDS = (
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 6),
    (1, 7),
    (2, 4),
    (3, 5),
    (8, 14),
    (9, 15),
    (10, 12),
    (11, 13),
)
CHORD_SAMPLE_NEWTON = 5
# Faces whose sample points are inverted together: 512 faces x 32 points (128 KiB arrays) keep a Newton
# step's temporaries near the core's cache; measured on 8k faces, CPU time 0.21 s against 0.23 s for
# blocks of 2048 and 0.32 s for 8192 (and the memory stays small on 100k-face meshes).
CHORD_BLOCK_FACES = 512
# A Newton step in (s, t) (or in d, per face size) below this is float64 round-off of parameters of order 1.
SETTLED_STEP = 1e-14
# Newton converges quadratically once its steps fall below this: the next step is then predicted from the
# last two (step^3 / previous^2) instead of taken to see it is round-off.
QUADRATIC_STEP = 1e-6


@dataclass(frozen=True)
class CurvedShell:
    patches: PatchMesh
    face_data: np.ndarray  # (rows, FACE_TEXELS * FACES_PER_ROW, 4) float32 texture, row 0 first
    position: np.ndarray  # (n, 3) float32 world positions of the polytopes' triangles
    face_id: np.ndarray  # (n,) float32 face index of each vertex (exact to 2^24)
    disp_from_world: np.ndarray  # (4, 4) float64 world -> displacement space
    d_range: tuple[float, float]  # displacement at z = 0 and z = 1
    affine: np.ndarray  # (F,) bool: faces whose single chord is exact
    chord_constant: np.ndarray  # (F,) sqrt(c) per unit length of displacement space
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]]  # world AABB
    hull: np.ndarray  # (F, 8, 3) the polytopes' corners in displacement space (moved() places them)
    corners: np.ndarray | None = None  # (n,) int32: the hull corner (face * 8 + corner) each vertex is
    # floor_triangles' answer, kept once asked (a replace() of the shell starts without it).
    _floors: np.ndarray | None = dataclasses.field(default=None, init=False, repr=False, compare=False)
    _closed: bool | None = dataclasses.field(default=None, init=False, repr=False, compare=False)
    _without_floors: tuple | None = dataclasses.field(default=None, init=False, repr=False, compare=False)

    @property
    def face_count(self) -> int:
        return self.patches.face_count

    def stats(self) -> dict:
        return {
            "faces": self.face_count,
            "affine_faces": int(self.affine.sum()),
            "curved_faces": int((~self.affine).sum()),
            "max_chord_constant": float(self.chord_constant.max()) if self.face_count else 0.0,
        }


class BuildStopped(Exception):
    """Raised inside a curved build asked to stop (``stoppable``): nothing of it is kept."""


_stop_check = threading.local()  # the stop check of the build running on this thread, if any


@contextlib.contextmanager
def stoppable(should_stop):
    """Within it, a curved build on this thread raises BuildStopped at its next step once ``should_stop()``
    is true: between blocks of faces of its chord constants (about half of a build, 512 faces a block) and
    between its phases.  The viewport's worker builds so, and a build superseded by a newer edit leaves in
    milliseconds instead of finishing for nothing."""
    previous = getattr(_stop_check, "should_stop", None)
    _stop_check.should_stop = should_stop
    try:
        yield
    finally:
        _stop_check.should_stop = previous


def _check_stop() -> None:
    should_stop = getattr(_stop_check, "should_stop", None)
    if should_stop is not None and should_stop():
        raise BuildStopped


def chord_constants(
    mesh: PatchMesh,
    planes: np.ndarray,
    d_lo: float,
    d_hi: float,
    texels: tuple[int, int],
    affine: np.ndarray,
    hull: np.ndarray | None = None,
) -> np.ndarray:
    """sqrt of each face's largest chord-midpoint deviation per squared length (tolerance units).

    ``hull``: every face's patches.hull_vertices(planes, kind) when the caller has them."""
    F = mesh.face_count
    out = np.zeros(F)
    curved = np.nonzero(~affine)[0]
    if curved.size == 0:
        return out
    if hull is None:
        hull = hull_corners(planes[curved], mesh.kind[curved])  # (C, 8, 3)
    else:
        hull = hull[curved]
    out[curved] = _worst_chords(mesh, curved, hull, d_lo, d_hi, np.asarray(texels, dtype=np.float64))
    return out


def _worst_chords(
    mesh: PatchMesh, faces: np.ndarray, hull: np.ndarray, d_lo: float, d_hi: float, texels: np.ndarray
) -> np.ndarray:
    """(C,) sqrt(CHORD_SAFETY x the largest midpoint deviation per squared length) over each face's sample
    chords (faces (C,), their hull corners (C, 8, 3)), in blocks of one kind (triangle or quad) laid out
    (K, B): sample points down, faces across, so per-face values broadcast along rows."""
    thickness = max(d_hi - d_lo, 1e-30)
    i = np.array(SAMPLE_CHORDS)[:, 0]
    j = np.array(SAMPLE_CHORDS)[:, 1]
    out = np.zeros(faces.shape[0])
    kinds = mesh.kind[faces]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for kind in (patches.TRIANGLE, QUAD):
            rows_of_kind = np.nonzero(kinds == kind)[0]
            for start in range(0, rows_of_kind.size, CHORD_BLOCK_FACES):
                _check_stop()
                rows = rows_of_kind[start : start + CHORD_BLOCK_FACES]
                f = faces[rows]
                corners = tuple(
                    np.ascontiguousarray(a[f].transpose(1, 2, 0)) for a in (mesh.position, mesh.normal)
                )
                uv = np.ascontiguousarray(mesh.uv[f].transpose(1, 2, 0))
                size = np.linalg.norm(mesh.position[f].max(axis=1) - mesh.position[f].min(axis=1), axis=-1)
                # Sample chords through the hull (corners 0-3 on the top, 4-7 below them): the verticals,
                # the top's and the bottom's diagonals, the space diagonals, and the space diagonals pulled
                # halfway to the centre (chords that stay inside the volume).  Grazing and steep rays both
                # bend most along these.
                h = hull[rows]
                centre = _nanmean_corners(h).T[:, None, :]  # (3, 1, B)
                h = np.ascontiguousarray(h.transpose(2, 1, 0))  # (3, 8, B)
                points = np.concatenate([h, 0.5 * (h + centre)], axis=1)  # (3, 16, B)
                a, b = points[:, i], points[:, j]
                # Each of the 16 points is inverted once (chords share their ends), then the chords' midpoints.
                x = np.concatenate([points, 0.5 * (a + b)], axis=1)  # (3, 16 + P, B)
                u, v, d, ok = _invert_block(kind == QUAD, *corners, uv, size, x, CHORD_SAMPLE_NEWTON)
                # In tolerance units: uv in CHORD_TOLERANCE_TEXELS, height in CHORD_TOLERANCE_Z of the
                # shell's thickness; NaN where the inversion does not converge.
                tex = [
                    np.where(ok, u * texels[0] / CHORD_TOLERANCE_TEXELS, np.nan),
                    np.where(ok, v * texels[1] / CHORD_TOLERANCE_TEXELS, np.nan),
                    np.where(ok, (d - d_lo) / thickness / CHORD_TOLERANCE_Z, np.nan),
                ]
                off = [0.5 * (c[i] + c[j]) - c[16:] for c in tex]  # (P, B) each
                deviation = np.sqrt((off[0] * off[0] + off[1] * off[1]) + off[2] * off[2])
                chord = b - a
                length2 = (chord[0] ** 2 + chord[1] ** 2) + chord[2] ** 2
                per = np.where(length2 > 0, deviation / length2, 0.0)
                worst = np.nanmax(np.where(np.isnan(per), -np.inf, per), axis=0)
                out[rows] = np.sqrt(CHORD_SAFETY * np.nan_to_num(worst, nan=0.0, neginf=0.0))
    return out


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _polynomial(corners: np.ndarray, quad: bool) -> tuple:
    """A face's corner values (4, c, B) as a polynomial in (s, t), coefficients (c, B) each: a quad's
    bilinear c0 + s c_s + t c_t + s t c_st (its corner weights expanded), a triangle's c0 + s c_s + t c_t."""
    c0 = corners[0]
    if not quad:
        return c0, corners[1] - c0, corners[2] - c0, None
    return c0, corners[1] - c0, corners[3] - c0, ((c0 - corners[1]) + corners[2]) - corners[3]


def _value(coefficients: tuple, s: np.ndarray, t: np.ndarray) -> tuple:
    c0, c_s, c_t, c_st = coefficients
    if c_st is None:
        return tuple(c0[i] + s * c_s[i] + t * c_t[i] for i in range(c0.shape[0]))
    st = s * t
    return tuple(c0[i] + s * c_s[i] + t * c_t[i] + st * c_st[i] for i in range(c0.shape[0]))


def _derivatives(coefficients: tuple, s: np.ndarray, t: np.ndarray) -> tuple:
    _, c_s, c_t, c_st = coefficients
    if c_st is None:
        return c_s, c_t
    return tuple(c_s[i] + t * c_st[i] for i in range(3)), tuple(c_t[i] + s * c_st[i] for i in range(3))


def _invert_block(
    quad: bool,
    position: np.ndarray,
    normal: np.ndarray,
    uv: np.ndarray,
    size: np.ndarray,
    x: np.ndarray,
    iterations: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, d, converged), each (K, B), of points x (3, K, B) in B faces of one kind (corners (4, c, B)):
    patches.invert's Newton steps towards x = P(s, t) + n(s, t) d from its affine guess (the same
    formulas), every operation one array operation over the block's points."""
    P, N, UV = _polynomial(position, quad), _polynomial(normal, quad), _polynomial(uv, quad)
    c0, e_s, e_t = P[0], P[1], P[2]
    nmean = (((normal[0] + normal[1]) + normal[2]) + normal[3]) / 4.0
    nlen = np.sqrt(_dot(nmean, nmean))
    nbar = nmean / np.where(nlen > 0.0, nlen, 1.0)
    # The affine guess (patches._affine_guess): x = origin + [e_s e_t nbar] (s, t, d), inverted once per
    # face; a face whose corner-0 edges are degenerate uses its mean derivatives about its centre, and
    # where those are too, the centre with the offset along the mean normal.
    scale = np.sqrt(_dot(e_s, e_s)) * np.sqrt(_dot(e_t, e_t))
    bad = ~(np.abs(_dot(e_s, _cross(e_t, nbar))) > 1e-12 * scale) | (scale == 0)
    origin, st0, cols, bad2 = c0, 0.0, (e_s, e_t, nbar), None
    if bad.any():
        if quad:
            centre = (((position[0] + position[1]) + position[2]) + position[3]) / 4.0
            m_s = 0.5 * (((position[1] - position[0]) + position[2]) - position[3])
            m_t = 0.5 * (((position[3] - position[0]) + position[2]) - position[1])
        else:
            centre = ((position[0] + position[1]) + position[2]) / 3.0
            m_s, m_t = e_s, e_t
        scale2 = np.sqrt(_dot(m_s, m_s)) * np.sqrt(_dot(m_t, m_t))
        bad2 = bad & (~(np.abs(_dot(m_s, _cross(m_t, nbar))) > 1e-12 * scale2) | (scale2 == 0))
        cols = (np.where(bad, m_s, e_s), np.where(bad, m_t, e_t), nbar)
        origin = np.where(bad, centre, c0)
        st0 = np.where(bad, 0.5 if quad else 1.0 / 3.0, 0.0)
    a, b, c = cols
    bc, ca, ab = _cross(b, c), _cross(c, a), _cross(a, b)
    det = _dot(a, bc)
    inv = 1.0 / np.where(det != 0.0, det, 1.0)
    rhs = tuple(x[i] - origin[i] for i in range(3))
    s = st0 + _dot(tuple(v * inv for v in bc), rhs)
    t = st0 + _dot(tuple(v * inv for v in ca), rhs)
    d = _dot(tuple(v * inv for v in ab), rhs)
    if bad2 is not None and bad2.any():
        s, t, d = np.where(bad2, st0, s), np.where(bad2, st0, t), np.where(bad2, _dot(rhs, nbar), d)

    def unit_normal(s, t):
        n = _value(N, s, t)
        length = np.sqrt(_dot(n, n))
        length = np.where(length > 1e-300, length, 1e-300)
        return tuple(c / length for c in n), length

    previous_step = None
    for _ in range(iterations):
        n, length = unit_normal(s, t)
        p = _value(P, s, t)
        p_s, p_t = _derivatives(P, s, t)
        # d n / d s of the normalised normal: the tangential part of d N / d s over |N|.
        n_s, n_t = (
            tuple((dN[i] - n[i] * proj) / length for i in range(3))
            for dN in _derivatives(N, s, t)
            for proj in (_dot(n, dN),)
        )
        r = tuple(x[i] - (p[i] + n[i] * d) for i in range(3))
        j_s = tuple(p_s[i] + n_s[i] * d for i in range(3))
        j_t = tuple(p_t[i] + n_t[i] * d for i in range(3))
        # Cramer's rule on [j_s j_t n] (ds, dt, dd) = r (patches._solve3).
        tn = _cross(j_t, n)
        det = _dot(j_s, tn)
        ok = np.abs(det) > 1e-300
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        ds = _dot(r, tn) * inv
        dt = _dot(j_s, _cross(r, n)) * inv
        dd = _dot(j_s, _cross(j_t, r)) * inv
        s, t, d = s + ds, t + dt, d + dd
        # Once no step moves a point by more than round-off, later steps only stir round-off; nor will the
        # next step where the last two show quadratic convergence and predict it below round-off (NaN
        # steps, from points with no hull corner, count as settled).
        step = np.fmax(np.fmax(np.abs(ds), np.abs(dt)), np.abs(dd) / size)
        settled = ~(step > SETTLED_STEP)
        if previous_step is not None:
            predicted = step * np.square(step / previous_step)
            settled |= (step < QUADRATIC_STEP) & (step < previous_step) & ~(predicted > SETTLED_STEP)
        if settled.all():
            break
        previous_step = step
    n, _ = unit_normal(s, t)
    p = _value(P, s, t)
    residual = tuple(x[i] - (p[i] + n[i] * d) for i in range(3))
    converged = np.sqrt(_dot(residual, residual)) <= 1e-9 * np.maximum(size, 1e-30)
    u, v = _value(UV, s, t)
    return u, v, d, converged


def open_edges(mesh: PatchMesh) -> np.ndarray:
    """(F,) bits of each face's edges that no other face shares (by position, to 1e-9 of the mesh size).

    An n-gon's patches split its edges at their midpoints, so an edge also counts as shared when one of
    its halves is another face's half edge or whole edge (a quad beside an n-gon)."""
    return _edge_bits(mesh, with_uv=False) ^ _all_edge_bits(mesh)


def seam_edges(mesh: PatchMesh) -> np.ndarray:
    """(F,) bits of each face's edges shared with a neighbour by position but not by UV: a UV seam, where
    the two faces' sheets can stand at different heights (a step Cycles stitches across)."""
    by_position = _edge_bits(mesh, with_uv=False)
    by_uv = _edge_bits(mesh, with_uv=True)
    return by_position & ~by_uv


def edge_neighbours(mesh: PatchMesh) -> np.ndarray:
    """(F, 4) for each face edge k (corner k to k + 1) the face that shares the whole edge by position (to
    1e-9 of the mesh size), -1 where none does or several do (and on a triangle's unused fourth edge).
    The curved march reads it at UV seams to tell a seam's step from a ray under both sheets."""
    out = np.full((mesh.face_count, 4), -1, dtype=np.int64)
    if mesh.face_count:
        key, face, k = _neighbour_keys(mesh, np.arange(mesh.face_count), _neighbour_step(mesh))
        _pair_neighbours(key, face, k, out)
    return out


def edge_neighbours_updated(
    previous: np.ndarray, old: PatchMesh, mesh: PatchMesh, changed: np.ndarray
) -> np.ndarray:
    """edge_neighbours(mesh) from ``previous`` (old's) where only the faces ``changed`` moved: a face's
    neighbours can change only where one of its edges' keys is one a changed face had or has, or where its
    neighbour was a changed face, so only those faces are matched again (against every edge with one of
    their keys); the rest keep theirs.  When the mesh's size (the matching step) changed, all are."""
    step = _neighbour_step(mesh)
    if step != _neighbour_step(old) or previous.shape != (mesh.face_count, 4):
        return edge_neighbours(mesh)
    key, face, k = _neighbour_keys(mesh, np.arange(mesh.face_count), step)
    beside = previous[changed].reshape(-1)
    affected, _, relevant = _edges_to_match_again(
        grouping.row_mix(key)[None, :],
        face,
        changed,
        grouping.row_mix(_neighbour_keys(old, changed, step)[0]),
        beside[beside >= 0],
    )
    out = previous.copy()
    out[affected] = -1
    paired = np.full_like(out, -1)
    _pair_neighbours(key[relevant], face[relevant], k[relevant], paired)
    out[affected] = paired[affected]
    return out


def _neighbour_step(mesh: PatchMesh) -> float:
    return 1e-9 * max(float(np.abs(mesh.position).max()), 1e-30) if mesh.face_count else 1.0


def _neighbour_keys(mesh: PatchMesh, faces: np.ndarray, step: float) -> tuple:
    """(key (E, 6), face (E,), k (E,)) of the given faces' real edges: each edge's two ends quantised to
    ``step``, the lesser first, so an edge has the same key from both faces."""
    n = np.where(mesh.kind[faces] == QUAD, 4, 3)
    row, k = np.nonzero(np.arange(4)[None, :] < n[:, None])  # every real edge, face-major
    face = np.asarray(faces, dtype=np.int64)[row]
    qa = np.rint(mesh.position[face, k] / step).astype(np.int64)
    qb = np.rint(mesh.position[face, (k + 1) % n[row]] / step).astype(np.int64)
    less = np.zeros(face.size, dtype=bool)
    equal = np.ones(face.size, dtype=bool)
    for c in range(3):  # row-wise lexicographic qa < qb: each edge keyed the same from both sides
        less |= equal & (qa[:, c] < qb[:, c])
        equal &= qa[:, c] == qb[:, c]
    key = np.concatenate([np.where(less[:, None], qa, qb), np.where(less[:, None], qb, qa)], axis=1)
    return key, face, k


def _pair_neighbours(key: np.ndarray, face: np.ndarray, k: np.ndarray, out: np.ndarray) -> None:
    """Write into ``out`` (F, 4) the face across each edge whose key exactly two of these edges have."""
    if face.size == 0:
        return
    order = np.lexsort(key.T[::-1])
    key, face, k = key[order], face[order], k[order]
    new_group = np.ones(face.size, dtype=bool)
    new_group[1:] = (key[1:] != key[:-1]).any(axis=1)
    start = np.flatnonzero(new_group)
    size = np.diff(np.append(start, face.size))
    pair = start[size == 2]  # edges exactly two faces share
    out[face[pair], k[pair]] = face[pair + 1]
    out[face[pair + 1], k[pair + 1]] = face[pair]


def _all_edge_bits(mesh: PatchMesh) -> np.ndarray:
    return np.where(mesh.kind == QUAD, 0b1111, 0b0111).astype(np.int64)


def _edge_bits(mesh: PatchMesh, *, with_uv: bool) -> np.ndarray:
    """(F,) bits of the edges another face shares (whole, or by a half), matched by position (and UV)."""
    F = mesh.face_count
    if F == 0:
        return np.zeros(0, dtype=np.int64)
    a, b, mid, owner, bit = _edge_points(mesh, with_uv)
    shared = _shared_edges(a, b, mid, owner)
    out = np.zeros(F, dtype=np.int64)
    np.bitwise_or.at(out, owner[shared], bit[shared])
    return out


def _edge_step(mesh: PatchMesh, with_uv: bool) -> np.ndarray:
    """The quantisation step edges are matched at: 1e-9 of the mesh's size in position (and UVs to float32
    round-off of a shared corner)."""
    scale = max(float(np.abs(mesh.position).max()), 1e-30) if mesh.face_count else 1.0
    return np.asarray([1e-9 * scale] * 3 + ([1e-7, 1e-7] if with_uv else []))


def _edge_points(mesh: PatchMesh, with_uv: bool, step: np.ndarray | None = None):
    """Every edge's ends and midpoint quantised to the matching step ((E, C) int rows each), with the
    face owning it and its bit (edge k: corner k to k + 1), edges listed edge slot by edge slot."""
    F = mesh.face_count
    n = np.where(mesh.kind == QUAD, 4, 3)
    points = mesh.position if not with_uv else np.concatenate([mesh.position, mesh.uv], axis=-1)
    step = _edge_step(mesh, with_uv) if step is None else step
    rows = np.arange(F)
    ends_a, ends_b, owners, bits = [], [], [], []
    for k in range(4):
        valid = k < n
        ends_a.append(points[rows, k][valid])
        ends_b.append(points[rows, (k + 1) % n][valid])
        owners.append(rows[valid])
        bits.append(np.full(int(valid.sum()), 1 << k))
    a, b = np.concatenate(ends_a), np.concatenate(ends_b)

    def quantised(x):
        return np.rint(x / step).astype(np.int64)

    return quantised(a), quantised(b), quantised(0.5 * (a + b)), np.concatenate(owners), np.concatenate(bits)


def _shared_edges(a: np.ndarray, b: np.ndarray, mid: np.ndarray, owner: np.ndarray) -> np.ndarray:
    """(E,) whether each edge is shared: its whole key (the unordered pair of its quantised ends) or one
    of its halves' (end and midpoint) has two owners or more among these edges (a quad beside an n-gon's
    half edges)."""
    if a.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    return _shared_by_point_ids(grouping.row_groups(np.concatenate([a, b, mid])), owner)


def _edge_bits_both(mesh: PatchMesh) -> tuple[np.ndarray, np.ndarray]:
    """(_edge_bits(mesh, with_uv=False), _edge_bits(mesh, with_uv=True)) from one grouping of the edges'
    points: a point by position is a group of points by position and UV (the same quantised position
    columns), so the position ids come from grouping the distinct position-and-UV points only."""
    F = mesh.face_count
    if F == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    a, b, mid, owner, bit = _edge_points(mesh, True)
    points = np.concatenate([a, b, mid])
    ids_uv = grouping.row_groups(points)
    one_of_each = np.empty(int(ids_uv.max()) + 1, dtype=np.int64)
    one_of_each[ids_uv] = np.arange(ids_uv.shape[0])
    ids_position = grouping.row_groups(points[one_of_each, :3])[ids_uv]
    out = []
    for ids in (ids_position, ids_uv):
        shared = _shared_by_point_ids(ids, owner)
        bits = np.zeros(F, dtype=np.int64)
        np.bitwise_or.at(bits, owner[shared], bit[shared])
        out.append(bits)
    return out[0], out[1]


def _shared_by_point_ids(ids: np.ndarray, owner: np.ndarray) -> np.ndarray:
    """_shared_edges from the ids of the edges' ends and midpoints (3E,: ends a, ends b, midpoints)."""
    E = owner.shape[0]
    id_a, id_b, id_mid = ids[:E], ids[E : 2 * E], ids[2 * E :]
    count = np.int64(ids.max() + 1)

    def pair(p, q):
        return np.minimum(p, q) * count + np.maximum(p, q)

    # Keys grouped, then each key's distinct owners counted.
    group = grouping.value_groups(np.concatenate([pair(id_a, id_b), pair(id_a, id_mid), pair(id_mid, id_b)]))
    faces = np.int64(owner.max() + 1)
    keyed_owner = np.sort(group * faces + np.tile(owner, 3))
    distinct = np.ones(keyed_owner.shape[0], dtype=bool)
    distinct[1:] = keyed_owner[1:] != keyed_owner[:-1]
    owners_of_key = np.bincount(keyed_owner[distinct] // faces, minlength=int(group.max()) + 1)
    return (owners_of_key[group] >= 2).reshape(3, -1).any(axis=0)


def _key_mixes(a: np.ndarray, b: np.ndarray, mid: np.ndarray) -> np.ndarray:
    """(3, E) uint64 mixes of each edge's whole key and its two halves' (order-free in the two ends): equal
    keys, equal mixes."""
    pa, pb, pm = grouping.row_mix(a), grouping.row_mix(b), grouping.row_mix(mid)

    def pair(p, q):
        return grouping.row_mix(np.stack([np.minimum(p, q), np.maximum(p, q)], axis=1).view(np.int64))

    return np.stack([pair(pa, pb), pair(pa, pm), pair(pm, pb)])


def _members(values: np.ndarray, of: np.ndarray) -> np.ndarray:
    """np.isin(values, of) by a binary search in the sorted ``of`` (a few keys against the whole mesh's:
    no sort of ``values``)."""
    keys = np.unique(of)
    if keys.size == 0:
        return np.zeros(values.shape, dtype=bool)
    at = np.minimum(np.searchsorted(keys, values), keys.size - 1)
    return keys[at] == values


def _edges_to_match_again(
    mixes: np.ndarray, owner: np.ndarray, changed: np.ndarray, old_mixes: np.ndarray, beside=()
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What an update must match again where only the faces ``changed`` moved, from each edge's key mixes
    (mixes (M, E), owner (E,); old_mixes: the changed faces' edges' mixes before the move): the affected
    faces (the changed ones, ``beside``, and every face with an edge key a changed face had or has), their
    edges, and every edge with a key of theirs (each such key's group whole), as (affected faces,
    affected edges, relevant edges)."""
    moved = np.concatenate(
        [mixes[:, _members(owner, changed)].reshape(-1), np.asarray(old_mixes).reshape(-1)]
    )
    beside = np.asarray(beside, dtype=np.int64)
    affected = np.union1d(np.union1d(changed, beside), owner[_members(mixes, moved).any(axis=0)])
    affected_edges = _members(owner, affected)
    relevant = _members(mixes, mixes[:, affected_edges].reshape(-1)).any(axis=0) | affected_edges
    return affected, affected_edges, relevant


def _edge_bits_updated(
    old: PatchMesh, mesh: PatchMesh, changed: np.ndarray, old_bits: np.ndarray, *, with_uv: bool
) -> np.ndarray:
    """_edge_bits(mesh) from the old mesh's bits where only the faces ``changed`` moved: a face's bits can
    change only where one of its keys is a key a changed face had or has, so those faces' edges are
    matched again against every edge sharing one of their keys (found by key mix, then matched exactly);
    the rest keep theirs.  When the mesh's size (the matching step) changed, every edge is matched."""
    step = _edge_step(mesh, with_uv)
    if not np.array_equal(step, _edge_step(old, with_uv)):
        return _edge_bits(mesh, with_uv=with_uv)
    a, b, mid, owner, bit = _edge_points(mesh, with_uv, step)
    before = _edge_points(patches.subset(old, changed), with_uv, step)
    affected, affected_edges, relevant = _edges_to_match_again(
        _key_mixes(a, b, mid), owner, changed, _key_mixes(*before[:3])
    )
    shared = np.zeros(owner.shape[0], dtype=bool)
    shared[relevant] = _shared_edges(a[relevant], b[relevant], mid[relevant], owner[relevant])
    out = old_bits.astype(np.int64).copy()
    out[affected] = 0
    hit = affected_edges & shared
    np.bitwise_or.at(out, owner[hit], bit[hit])
    return out


# Each polytope's 12 triangles as corner indices into its 8 hull vertices, two per side.  A triangle's
# corner 3 repeats corner 2: its quad side 2-3 and the second cap halves degenerate (and are dropped).
_POLYTOPE_TRIANGLES = np.array(
    [
        [0, 1, 2],
        [0, 2, 3],
        [4, 6, 5],
        [4, 7, 6],
        [0, 4, 5],
        [0, 5, 1],
        [1, 5, 6],
        [1, 6, 2],
        [2, 6, 7],
        [2, 7, 3],
        [3, 7, 4],
        [3, 4, 0],
    ]
)


def face_tops(mesh: PatchMesh, field: HeightField) -> np.ndarray:
    """(F,) the highest texture-space height the field reaches over each face's uv footprint (the bounding
    rectangle of its corners' uvs, which holds a bilinear quad's uv image too), conservatively with
    bilinear filtering (core/pyramids.query_minmax)."""
    if mesh.face_count == 0:
        return np.zeros(0)
    pyr = _pyramid_of(field)
    uv_lo, uv_hi = mesh.uv.min(axis=1), mesh.uv.max(axis=1)
    _, hi = pyramids.query_minmax(pyr, uv_lo[:, 0], uv_lo[:, 1], uv_hi[:, 0], uv_hi[:, 1])
    return np.clip(np.asarray(hi, dtype=np.float64), 0.0, 1.0)


_PYRAMIDS: collections.OrderedDict = collections.OrderedDict()  # id(field) -> (field, its pyramid)
_PYRAMIDS_KEPT = 4  # the fields drawn lately (one per material, usually)
_PYRAMIDS_LOCK = threading.Lock()


def _pyramid_of(field: HeightField) -> pyramids.MinMaxPyramid:
    """The field's min/max pyramid, built once per field object (its entry holds the field, so the id
    stays its own): an incremental update or a second mesh on the same map does not build it again."""
    with _PYRAMIDS_LOCK:
        kept = _PYRAMIDS.get(id(field))
        if kept is not None and kept[0] is field:
            _PYRAMIDS.move_to_end(id(field))
            return kept[1]
    pyr = pyramids.build_minmax_pyramid(field)
    with _PYRAMIDS_LOCK:
        _PYRAMIDS[id(field)] = (field, pyr)
        while len(_PYRAMIDS) > _PYRAMIDS_KEPT:
            _PYRAMIDS.popitem(last=False)
    return pyr


def build_curved_shell(
    mesh: PatchMesh,
    d_lo: float,
    d_hi: float,
    texels: tuple[int, int],
    field: HeightField | None = None,
    *,
    affine: np.ndarray | None = None,
) -> CurvedShell:
    """The polytopes, their face data and chord constants of one mesh's faces.

    With ``field`` each face's polytope ends at the highest displacement its own uv footprint reaches
    (what RMIP and tessellation-free displacement do with rectangle bounds): rays enter it later and
    fewer fragments overlap.  Its floor stays at the shell's floor, so a ray under a neighbour's surface
    still enters it through their shared edge (a UV seam's step).  ``affine``: patches.affine_faces(mesh)
    when the caller has it."""
    F = mesh.face_count
    _check_stop()
    d_lo, d_hi = _shell_range(mesh, d_lo, d_hi)
    rows = _face_rows(F)
    planes, affine, hull, chord = _face_parts(mesh, d_lo, d_hi, texels, field, affine)
    data = np.zeros((rows * FACES_PER_ROW, FACE_TEXELS, 4), dtype=np.float64)
    _write_faces(data, slice(0, F), mesh, chord, planes)
    _write_edge_bits(data, mesh)
    _check_stop()
    data[:F, 15] = edge_neighbours(mesh)
    face_data = data.reshape(rows, FACES_PER_ROW * FACE_TEXELS, 4).astype(np.float32)
    position, face_id, bounds, corners = _placed(hull, mesh.kind, mesh.to_world)
    return CurvedShell(
        patches=mesh,
        face_data=face_data,
        position=position,
        face_id=face_id,
        disp_from_world=np.linalg.inv(mesh.to_world),
        d_range=(float(d_lo), float(d_hi)),
        affine=affine,
        chord_constant=chord,
        bounds=bounds,
        hull=hull,
        corners=corners,
    )


def _shell_range(mesh: PatchMesh, d_lo: float, d_hi: float) -> tuple[float, float]:
    if d_hi <= d_lo:  # a flat field: a hair of thickness, relative to the mesh's size
        d_hi = d_lo + 1e-6 * max(1.0, float(np.abs(mesh.position).max()) if mesh.face_count else 1.0)
    return d_lo, d_hi


def _face_rows(F: int) -> int:
    rows = max(-(-F // FACES_PER_ROW), 1)
    if rows > MAX_FACE_ROWS:
        raise ValueError(
            f"{F:,} faces: the curved preview draws at most {MAX_FACE_ROWS * FACES_PER_ROW:,} faces "
            "per object (decimate it, or split it into objects)"
        )
    return rows


def hull_corners(planes: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """patches.hull_vertices(planes, kind) by Cramer's rule on each corner's three planes, all faces at once
    (the same corners to float64 round-off; NaN where the planes' determinant is at most 1e-12, as there)."""
    F = planes.shape[0]
    quad = kind == QUAD
    n = np.where(quad, 4, 3)
    rows = np.arange(F)
    m, offset = planes[..., :3], planes[..., 3]
    verts = np.empty((F, 8, 3))
    for k in range(4):
        sides = [2 + (k - 1) % n, 2 + k % n]  # the edge ending at corner k, the one starting there
        (m2, o2), (m3, o3) = ((m[rows, side], offset[rows, side]) for side in sides)
        m23 = np.cross(m2, m3)
        for level in (0, 1):  # plane 0 is the top, plane 1 the bottom
            m1, o1 = m[:, level], offset[:, level]
            det = np.sum(m1 * m23, axis=-1)
            ok = np.abs(det) > 1e-12
            x = o1[:, None] * m23 + o2[:, None] * np.cross(m3, m1) + o3[:, None] * np.cross(m1, m2)
            verts[:, k + 4 * level] = np.where(ok[:, None], x / np.where(ok, det, 1.0)[:, None], np.nan)
    verts[~quad, 3] = verts[~quad, 2]  # triangles: corner 3 repeats corner 2
    verts[~quad, 7] = verts[~quad, 6]
    return verts


def _face_parts(
    mesh: PatchMesh,
    d_lo: float,
    d_hi: float,
    texels: tuple[int, int],
    field: HeightField | None,
    affine: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(planes, affine, hull, chord constants) of every face of ``mesh``: each face's own, from its own
    corners (so a subset of faces gets the same rows as the whole mesh)."""
    top = d_hi if field is None else (d_lo + (d_hi - d_lo) * face_tops(mesh, field))[:, None]
    planes = patches.face_planes(mesh, d_lo, top)
    affine = patches.affine_faces(mesh) if affine is None else affine
    hull = hull_corners(planes, mesh.kind)  # displacement space
    _check_stop()
    chord = chord_constants(mesh, planes, d_lo, d_hi, texels, affine, hull)
    _check_stop()
    return planes, affine, hull, chord


def _write_faces(data: np.ndarray, rows, mesh: PatchMesh, chord: np.ndarray, planes: np.ndarray) -> None:
    """The per-face texels of ``mesh``'s faces into rows ``rows`` of data (faces, FACE_TEXELS, 4)."""
    data[rows, 0:4, :3] = mesh.position
    data[rows, 0:4, 3] = mesh.uv[..., 0]
    data[rows, 4:8, :3] = mesh.normal
    data[rows, 4:8, 3] = mesh.uv[..., 1]
    data[rows, 8, 0] = mesh.kind
    data[rows, 8, 1] = chord
    data[rows, 9:15] = planes


def _write_edge_bits(data: np.ndarray, mesh: PatchMesh) -> None:
    F = mesh.face_count
    by_position, by_uv = _edge_bits_both(mesh)
    data[:F, 8, 2] = by_position ^ _all_edge_bits(mesh)  # open_edges
    data[:F, 8, 3] = by_position & ~by_uv  # seam_edges


def updated_curved_shell(
    previous: CurvedShell,
    mesh: PatchMesh,
    d_lo: float,
    d_hi: float,
    texels: tuple[int, int],
    field: HeightField | None = None,
) -> CurvedShell | None:
    """``previous`` brought up to ``mesh`` by rebuilding only the faces whose corners changed (a vertex
    move, a shape key, a modifier that keeps the topology), or None where it cannot be: other faces,
    another face order, another shell range.  ``previous`` must have been built with the same field,
    texels and lock; every face's rows are then what a full build gives (its chord constant to float64
    round-off: core/curved_shell's Newton blocks stop on the block's own steps), the edge bits, which
    match edges across the whole mesh, are recomputed for all faces."""
    old = previous.patches
    F = mesh.face_count
    if (
        F != old.face_count
        or not np.array_equal(mesh.kind, old.kind)
        or not np.array_equal(mesh.source_face, old.source_face)
        or _shell_range(mesh, d_lo, d_hi) != previous.d_range
    ):
        return None
    d_lo, d_hi = previous.d_range
    changed = np.nonzero(
        (mesh.position != old.position).any(axis=(1, 2))
        | (mesh.normal != old.normal).any(axis=(1, 2))
        | (mesh.uv != old.uv).any(axis=(1, 2))
    )[0]
    M = mesh.to_world
    same_matrix = np.array_equal(M, old.to_world)
    if changed.size == 0:  # nothing in displacement space changed: at most a move
        return dataclasses.replace(previous, patches=mesh) if same_matrix else moved(previous, M)
    sub = patches.subset(mesh, changed)
    planes, affine_sub, hull_sub, chord_sub = _face_parts(sub, d_lo, d_hi, texels, field)
    data = previous.face_data.reshape(-1, FACE_TEXELS, 4).astype(np.float64)
    _write_faces(data, changed, sub, chord_sub, planes)
    # The edge bits, from the old ones (open = by position ^ all, seam = by position & ~by uv):
    everything = _all_edge_bits(mesh)
    old_open, old_seam = (data[:F, 8, c].astype(np.int64) for c in (2, 3))
    if np.array_equal(_edge_step(mesh, True), _edge_step(old, True)):
        by_position = _edge_bits_updated(old, mesh, changed, old_open ^ everything, with_uv=False)
        by_uv = _edge_bits_updated(old, mesh, changed, (old_open ^ everything) & ~old_seam, with_uv=True)
    else:  # the mesh grew or shrank: the matching step (1e-9 of its size) changed, so did every key
        by_position, by_uv = _edge_bits_both(mesh)
    data[:F, 8, 2] = by_position ^ everything
    data[:F, 8, 3] = by_position & ~by_uv
    # Matched by position, which moved: again where a changed face's edges were or are.
    data[:F, 15] = edge_neighbours_updated(data[:F, 15].astype(np.int64), old, mesh, changed)
    affine, chord, hull = previous.affine.copy(), previous.chord_constant.copy(), previous.hull.copy()
    affine[changed], chord[changed], hull[changed] = affine_sub, chord_sub, hull_sub
    position, face_id, bounds, corners = (
        _placed_again(previous, changed, hull, M) if same_matrix else _placed(hull, mesh.kind, M)
    )
    return dataclasses.replace(
        previous,
        patches=mesh,
        face_data=data.reshape(previous.face_data.shape).astype(np.float32),
        position=position,
        face_id=face_id,
        corners=corners,
        disp_from_world=np.linalg.inv(M),
        affine=affine,
        chord_constant=chord,
        bounds=bounds,
        hull=hull,
    )


def _placed_again(previous: CurvedShell, changed: np.ndarray, hull: np.ndarray, M: np.ndarray):
    """_placed(hull, kind, M) from the previous placement under the same M where only ``changed`` faces
    moved: their triangles are placed and written over theirs when each keeps as many (else all again)."""
    kind = previous.patches.kind
    F = kind.shape[0]
    position_sub, face_id_sub, _, corners_sub = _placed(hull[changed], kind[changed], M)
    counts = np.bincount(previous.face_id.astype(np.int64), minlength=F)
    counts_sub = np.bincount(face_id_sub.astype(np.int64), minlength=changed.size)
    if previous.corners is None or not np.array_equal(counts[changed], counts_sub):
        return _placed(hull, kind, M)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    # Each changed face's vertex slots, in order: its start plus 0 .. count - 1.
    offsets = np.arange(counts_sub.sum()) - np.repeat(np.cumsum(counts_sub) - counts_sub, counts_sub)
    slots = np.repeat(starts[changed], counts_sub) + offsets
    position = previous.position.copy()
    position[slots] = position_sub
    corners = previous.corners.copy()  # the subset's corners are numbered among its own faces
    corners[slots] = changed[corners_sub // 8] * 8 + corners_sub % 8
    return position, previous.face_id, _world_bounds(hull, M), corners


def moved(shell: CurvedShell, matrix_world: np.ndarray) -> CurvedShell:
    """The same shell under another object matrix (displacement in object space: everything in
    displacement space stays, only the drawn polytopes and the world -> displacement map change)."""
    M = np.asarray(matrix_world, dtype=np.float64).reshape(4, 4)
    M0 = shell.patches.to_world
    floors, corners = None, shell.corners
    if corners is not None and np.linalg.det(M0[:3, :3]) * np.linalg.det(M[:3, :3]) > 0:
        # Same handedness: every triangle keeps its winding and its place in the arrays, so only the hull's
        # corners are placed again and each vertex reads its own (the positions _placed gives, bit for bit,
        # at an eighth of its cost: no winding, no culling of empty triangles again).
        hull_world = shell.hull @ M[:3, :3].T + M[:3, 3]
        position = hull_world.reshape(-1, 3).astype(np.float32).take(corners, axis=0)
        face_id, floors = shell.face_id, shell._floors
        bounds = _world_bounds(shell.hull, M, hull_world)
    else:
        position, face_id, bounds, corners = _placed(shell.hull, shell.patches.kind, M)
    out = dataclasses.replace(
        shell,
        patches=dataclasses.replace(shell.patches, to_world=M),
        position=position,
        face_id=face_id,
        bounds=bounds,
        disp_from_world=np.linalg.inv(M),
        corners=corners,
    )
    if floors is not None:  # the same triangles: the same floors
        object.__setattr__(out, "_floors", floors)
    return out


_WOUND_TRIANGLES = np.concatenate(
    [_POLYTOPE_TRIANGLES, _POLYTOPE_TRIANGLES[:, [0, 2, 1]]]
)  # as drawn, swapped


def _nanmean_corners(hull: np.ndarray) -> np.ndarray:
    """np.nanmean(hull, axis=1) (a corner is NaN where its planes do not meet), without its copies when
    no corner is NaN: the same sum over 8 corners divided by 8."""
    if np.isnan(hull).any():
        return np.nanmean(hull, axis=1)
    return hull.sum(axis=1) / hull.shape[1]


def _placed(hull: np.ndarray, kind: np.ndarray, M: np.ndarray):
    """(triangle positions, face ids, world bounds, hull corner of each vertex) of the polytopes under M,
    wound outward."""
    F = hull.shape[0]
    hull_world = hull @ M[:3, :3].T + M[:3, 3]
    corner = _POLYTOPE_TRIANGLES
    v0, v1, v2 = (hull_world[:, corner[:, k]] for k in range(3))  # (F, 12, 3) each
    # Wind every triangle counter-clockwise seen from outside its polytope (gl_FrontFacing): a triangle
    # whose normal points at its polytope's centre swaps its corners 1 and 2.
    centre = _nanmean_corners(hull_world)[:, None, :] if F else np.zeros((0, 1, 3))
    normal = np.cross(v1 - v0, v2 - v0)
    to_middle = (v0 + v1 + v2) / 3.0 - centre  # tris.mean(axis=2): the same sum, the same division
    inward = (normal[..., 0] * to_middle[..., 0] + normal[..., 1] * to_middle[..., 1]) + normal[
        ..., 2
    ] * to_middle[..., 2] < 0
    keep = np.linalg.norm(normal, axis=-1) > 0
    finite_corner = np.isfinite(hull_world).all(axis=-1)  # (F, 8)
    if not finite_corner.all():
        keep &= finite_corner[:, corner].all(axis=-1)
    faces, triangles = np.nonzero(keep)
    # Each kept triangle's corners as flat indices into the (F * 8) hull corners, swapped where inward.
    swapped = triangles + len(corner) * inward[faces, triangles]
    flat = (faces * 8)[:, None] + _WOUND_TRIANGLES[swapped]
    corners = flat.reshape(-1).astype(np.int32)
    position = hull_world.reshape(-1, 3).astype(np.float32).take(corners, axis=0)
    face_id = np.repeat(faces, 3).astype(np.float32)
    return position, face_id, _world_bounds(hull, M, hull_world, finite_corner), corners


def _world_bounds(
    hull: np.ndarray, M: np.ndarray, hull_world: np.ndarray | None = None, finite: np.ndarray | None = None
):
    if hull_world is None:
        hull_world = hull @ M[:3, :3].T + M[:3, 3]
    if finite is None:
        finite = np.isfinite(hull_world).all(axis=-1)
    points = hull_world.reshape(-1, 3) if finite.all() else hull_world[finite]
    if not points.size:
        return ((0.0,) * 3, (0.0,) * 3)
    return (
        tuple(float(points[:, c].min()) for c in range(3)),
        tuple(float(points[:, c].max()) for c in range(3)),
    )


def curved_shell_for(
    mesh,
    matrix_world: np.ndarray,
    displacement_range: tuple[float, float],
    texels: tuple[int, int],
    *,
    field: HeightField | None = None,
    lock_to_object_scale: bool = True,
    model: str = "AUTO",
) -> CurvedShell | None:
    """The CurvedShell of a ``core.shell.MeshArrays`` where Blender's surface needs it, else None.

    ``model``: AUTO (curved where some face is not affine: smooth shading on a
    curved mesh, a bent or non-parallelogram quad), CURVED (always), FACETED
    (never: every pixel marches over its triangle's plane, the classic model).
    """
    if model == "FACETED":
        return None
    _check_stop()
    mesh_patches = patches.patch_mesh(mesh, matrix_world, lock_to_object_scale=lock_to_object_scale)
    _check_stop()
    # Faces with no area or no UV area are not displaced, as on the flat shell (which counts them).
    mesh_patches = patches.subset(mesh_patches, patches.nondegenerate_faces(mesh_patches))
    affine = patches.affine_faces(mesh_patches)
    if model == "AUTO" and (not mesh_patches.face_count or affine.all()):  # needs_curved_model
        return None
    return build_curved_shell(
        mesh_patches,
        float(displacement_range[0]),
        float(displacement_range[1]),
        texels,
        field=field,
        affine=affine,
    )


def needs_curved_model(mesh: PatchMesh) -> bool:
    """Whether any face's displaced surface differs from the per-triangle affine model."""
    return bool(mesh.face_count) and not bool(patches.affine_faces(mesh).all())


# ---- One build per mesh: the shells shared by the objects using it ---------------------------------


def mesh_key(mesh) -> str:
    """A hash of a ``core.shell.MeshArrays``' content: equal meshes (linked duplicates, instances), equal key."""
    h = hashlib.blake2b(digest_size=16)
    for name in (
        "positions",
        "loop_vertex",
        "loop_uv",
        "loop_normal",
        "tri_loops",
        "face_loop_start",
        "face_loop_total",
        "vertex_normal",
    ):
        a = getattr(mesh, name)
        h.update(name.encode())
        if a is not None:
            a = np.ascontiguousarray(a)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(a.tobytes())
    return h.hexdigest()


@dataclass
class _Built:
    shell: CurvedShell | None  # None: the AUTO model needs no curved shell for this mesh


class CurvedShellCache:
    """Curved shells by what they are built from, shared by every object that uses the same mesh.

    Key: the mesh arrays' content (mesh_key), the height field (its key, or its content hashed), the
    displacement range, the texel counts, the model and the lock; with the displacement locked to the
    object's scale (object space) the shell does not depend on the object's matrix, and each object gets
    the one build placed under its own (``moved``); in world space the matrix is part of the key.
    ``previous``: the mesh this object's shell was last built from; when the new mesh has the same
    faces, only those whose corners changed are rebuilt (updated_curved_shell).

    Thread-safe (one lock around the table; builds run outside it, so two threads asking for the same
    new key may both build, and the later one is kept)."""

    def __init__(self, kept: int = 8) -> None:
        self.kept = kept
        self._table: collections.OrderedDict[tuple, _Built] = collections.OrderedDict()
        self._mesh_keys: collections.OrderedDict[int, tuple[object, str]] = collections.OrderedDict()
        self._lock = threading.Lock()
        self.builds = 0  # full builds
        self.updates = 0  # incremental updates (updated_curved_shell)
        self.hits = 0  # shells handed out without building

    def stats(self) -> dict:
        return {"shells": len(self._table), "builds": self.builds, "updates": self.updates, "hits": self.hits}

    def clear(self) -> None:
        with self._lock:
            self._table.clear()
            self._mesh_keys.clear()

    def key_of(self, mesh) -> str:
        """mesh_key(mesh), hashed once per MeshArrays object."""
        with self._lock:
            known = self._mesh_keys.get(id(mesh))
            if known is not None and known[0] is mesh:
                return known[1]
        key = mesh_key(mesh)
        with self._lock:
            self._mesh_keys[id(mesh)] = (mesh, key)
            while len(self._mesh_keys) > self.kept:
                self._mesh_keys.popitem(last=False)
        return key

    def shell_for(self, *args, **kwargs) -> CurvedShell | None:
        """keyed_shell_for(...)'s shell alone: curved_shell_for(...) of the mesh, built once per key."""
        return self.keyed_shell_for(*args, **kwargs)[0]

    def keyed_shell_for(
        self,
        mesh,
        matrix_world: np.ndarray,
        displacement_range: tuple[float, float],
        texels: tuple[int, int],
        *,
        field: HeightField | None = None,
        field_key: str | None = None,
        lock_to_object_scale: bool = True,
        model: str = "AUTO",
        previous=None,
    ) -> tuple[CurvedShell | None, str]:
        """(shell_for(...), a short key of everything that shell was made from, its matrix included):
        what the GPU caches its arrays under, without hashing them."""
        if model == "FACETED":
            return None, ""
        _check_stop()  # before the hashing: a superseded build leaves at once
        M = np.asarray(matrix_world, dtype=np.float64).reshape(4, 4)
        if field is not None and field_key is None:
            field_key = hashlib.blake2b(
                np.ascontiguousarray(field.normalized).tobytes(), digest_size=16
            ).hexdigest()
            field_key += f"{field.wrap}{field.normalized.shape}"
        params = (
            field_key,
            tuple(map(float, displacement_range)),
            tuple(texels),
            bool(lock_to_object_scale),
            model,
            None if lock_to_object_scale else M.tobytes(),
        )
        key = (self.key_of(mesh), *params)
        placed_key = hashlib.blake2b(repr((key, M.tobytes())).encode(), digest_size=12).hexdigest()
        with self._lock:
            built = self._table.get(key)
            if built is not None:
                self._table.move_to_end(key)
                self.hits += 1
        if built is not None:
            shell = built.shell
            if shell is not None and lock_to_object_scale and not np.array_equal(shell.patches.to_world, M):
                shell = moved(shell, M)
            return shell, placed_key
        shell = None
        if previous is not None and previous is not mesh:
            previous_key = (self.key_of(previous), *params)
            with self._lock:
                before = self._table.get(previous_key)
            if before is not None and before.shell is not None:
                shell = self._updated(
                    before.shell, mesh, M, displacement_range, texels, field, lock_to_object_scale, model
                )
                if shell is not None:  # the mesh was edited: its old shell goes (the others follow the edit)
                    with self._lock:
                        self._table.pop(previous_key, None)
        if shell is None:
            shell = curved_shell_for(
                mesh,
                M,
                displacement_range,
                texels,
                field=field,
                lock_to_object_scale=lock_to_object_scale,
                model=model,
            )
            with self._lock:
                self.builds += 1
        elif shell is _NOT_CURVED:
            shell = None
        with self._lock:
            self._table[key] = _Built(shell)
            while len(self._table) > self.kept:
                self._table.popitem(last=False)
        return shell, placed_key

    def _updated(self, before, mesh, M, displacement_range, texels, field, lock, model):
        """The incremental update, or None (then a full build): _NOT_CURVED where AUTO finds every face
        affine now."""
        pm = patches.patch_mesh(mesh, M, lock_to_object_scale=lock)
        pm = patches.subset(pm, patches.nondegenerate_faces(pm))
        shell = updated_curved_shell(
            before, pm, float(displacement_range[0]), float(displacement_range[1]), texels, field
        )
        if shell is None:
            return None
        with self._lock:
            self.updates += 1
        if model == "AUTO" and shell.affine.all():
            return _NOT_CURVED
        return shell


_NOT_CURVED = object()  # an update found the AUTO model needs no curved shell any more


def is_closed(shell: CurvedShell) -> bool:
    """Whether every face edge has a neighbour (no open edge bits in the face data); computed once per shell
    (every draw asks)."""
    if shell._closed is None:
        F = shell.face_count
        closed = bool(F) and not shell.face_data.reshape(-1, FACE_TEXELS, 4)[:F, 8, 2].any()
        object.__setattr__(shell, "_closed", closed)
    return shell._closed


def drawn_triangles(shell: CurvedShell, floors: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(vertex positions, face ids) of the polytope triangles drawn: all of them, or without ``floors`` those
    of floor_triangles left out (a closed mesh seen from outside); the second kept once made (~0.1 s at 32k
    faces: the viewport's worker makes it after a build, so the draw that uploads it does not)."""
    if floors:
        return shell.position, shell.face_id
    if shell._without_floors is None:
        keep = np.repeat(~floor_triangles(shell), 3)
        object.__setattr__(shell, "_without_floors", (shell.position[keep], shell.face_id[keep]))
    return shell._without_floors


def floor_triangles(shell: CurvedShell) -> np.ndarray:
    """(triangles,) bool: which of the drawn polytope triangles (``shell.position``) lie on their polytope's
    floor (hull corners 4-7, not also its top corners 0-3 as on a polytope of no height).  Only a ray from
    under every sheet enters a polytope there: on a closed mesh seen from outside its shell that ray has met
    the surface already (render/passes.py leaves them out there).  Read from the drawn arrays, so it holds
    for any builder that keeps their format.  Computed once per shell (a worker thread can ask first)."""
    if shell._floors is None:
        object.__setattr__(shell, "_floors", _floor_triangles(shell))
    return shell._floors


def _floor_triangles(shell: CurvedShell) -> np.ndarray:
    tri = shell.position.reshape(-1, 3, 3)  # float32, exact copies of the placed hull corners
    if tri.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    face = np.rint(shell.face_id.reshape(-1, 3)[:, 0]).astype(np.int64)
    M = shell.patches.to_world
    world = (shell.hull @ M[:3, :3].T + M[:3, 3]).astype(np.float32)  # (F, 8, 3)
    lo, hi = (np.asarray(b, dtype=np.float64) for b in shell.bounds)
    tol = 1e-5 * max(float(np.linalg.norm(hi - lo)), 1e-30)  # float32 positions: ~1e-7 of the extent
    tol2 = np.float32(tol * tol)

    if shell.corners is not None and shell.corners.shape[0] == tri.shape[0] * 3:
        # Each vertex is an exact copy of its hull corner (shell.corners), so "within tol of some corner" is
        # "its own corner is within tol of one": per face, the 16 top-bottom corner pairs (a corner is
        # within tol of itself when finite; |a - b| is |b - a| to the bit) instead of 8 corners per vertex,
        # the same float32 products and so the same answers.
        finite = np.isfinite(world).all(axis=-1)  # (F, 8)
        # Per hull corner: near some bottom corner (a bottom one: itself), near some top corner.
        near_bottom, near_top = np.zeros_like(finite), np.zeros_like(finite)
        near_bottom[:, 4:8], near_top[:, 0:4] = finite[:, 4:8], finite[:, 0:4]
        for top in range(4):
            for bottom in range(4, 8):
                d = world[:, top] - world[:, bottom]
                close = np.einsum("fk,fk->f", d, d) <= tol2  # NaN corners compare False
                near_bottom[:, top] |= close
                near_top[:, bottom] |= close
        corner = shell.corners.reshape(-1, 3)
        return near_bottom.reshape(-1)[corner].all(axis=1) & ~near_top.reshape(-1)[corner].all(axis=1)

    def on(corners: np.ndarray) -> np.ndarray:
        near = np.zeros(tri.shape[:2], dtype=bool)  # (T, 3): each vertex within tol of some corner
        for c in range(corners.shape[1]):
            d = tri - corners[face, c][:, None, :]
            near |= np.einsum("tvk,tvk->tv", d, d) <= tol2  # NaN corners compare False
        return near.all(axis=1)

    return on(world[:, 4:8]) & ~on(world[:, 0:4])


__all__ = [
    "BuildStopped",
    "CurvedShell",
    "CurvedShellCache",
    "FACE_TEXELS",
    "FACES_PER_ROW",
    "MAX_CHORDS",
    "QUAD",
    "build_curved_shell",
    "chord_constants",
    "curved_shell_for",
    "edge_neighbours",
    "edge_neighbours_updated",
    "floor_triangles",
    "is_closed",
    "mesh_key",
    "moved",
    "needs_curved_model",
    "stoppable",
    "updated_curved_shell",
]
