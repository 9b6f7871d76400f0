# SPDX-License-Identifier: GPL-3.0-or-later
"""The displaced surface as Blender renders it, face by face (no Blender needed).

One definition, shared by the GPU tracer (``gpu_shaders/lib_curved.glsl``
mirrors these formulas), the numpy reference and the subdivided ground truth:

    S(s, t) = P(s, t) + n(s, t) * d(s, t),   d = (h(uv(s, t)) - midlevel) * scale

over each face's own parameter domain, as Cycles dices its patches:

* a **triangle** interpolates positions, normals and UVs barycentrically,
  weights ``(1 - s - t, s, t)`` on ``s, t >= 0, s + t <= 1``;
* a **quad** bilinearly, weights ``((1-s)(1-t), s(1-t), st, (1-s)t)`` on the
  unit square, corners in loop order (a quad is one bilinear patch, never two
  triangles);
* an **n-gon** (n > 4) is split as Blender's subdivision splits it: n quads
  around its centroid, each from a corner, the two edge midpoints beside it
  and the centroid, values at midpoints and centroid being averages.

``n`` is the interpolated corner normal *normalised* before displacing (Cycles
displaces each diced vertex along its unit normal); on a flat-shaded face all
corner normals are the face normal, so ``n`` is constant.  Custom split
normals are corner normals too, so they are followed as they are.

Everything is in *displacement space*: object space when the displacement is
locked to the object's scale (Blender's Object space), world space otherwise;
``to_world`` maps it to world space (affine, so ray parameters are kept).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

TRIANGLE, QUAD = 3, 4
# A face is affine (today's fast path is exact on it) when its corner normals
# agree and its positions are an affine function of its UVs to this fraction
# of the face's size: float32 round-off of the shell's own maps is ~1e-7.
AFFINE_TOLERANCE = 1e-6
# Domain tests allow this much in (s, t) so that neighbouring faces overlap by
# a hair instead of leaving a crack between them (float round-off at shared edges).
DOMAIN_EPSILON = 1e-6
NEWTON_ITERATIONS = 8  # float64 converges in 3-5 from the affine guess; the rest is margin


@dataclass(frozen=True)
class PatchMesh:
    """Faces as patches: every face has 4 corner slots (a triangle leaves slot 3 equal to slot 2)."""

    kind: np.ndarray  # (F,) int: TRIANGLE or QUAD
    position: np.ndarray  # (F, 4, 3) float64, displacement space
    normal: np.ndarray  # (F, 4, 3) float64 unit corner normals, displacement space
    uv: np.ndarray  # (F, 4, 2) float64
    source_face: np.ndarray  # (F,) the Blender polygon each patch comes from
    to_world: np.ndarray  # (4, 4) displacement space -> world

    @property
    def face_count(self) -> int:
        return int(self.kind.shape[0])


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0.0, n, 1.0)


def patches_from_polygons(
    positions: np.ndarray,
    loop_vertex: np.ndarray,
    loop_uv: np.ndarray,
    loop_normal: np.ndarray,
    face_loop_start: np.ndarray,
    face_loop_total: np.ndarray,
    matrix_world: np.ndarray,
    *,
    lock_to_object_scale: bool = True,
    faces: np.ndarray | None = None,
) -> PatchMesh:
    """Patches of a mesh's polygons (loops, as Blender stores them), in displacement space.

    ``faces`` selects polygons (a material's); degenerate faces (no area or no
    UV area) are dropped by the caller's shell, not here: the definition holds
    for any input and a degenerate patch simply has no volume.
    """
    M = np.asarray(matrix_world, dtype=np.float64).reshape(4, 4)
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    lv = np.asarray(loop_vertex, dtype=np.int64)
    luv = np.asarray(loop_uv, dtype=np.float64).reshape(-1, 2)
    ln = _unit(np.asarray(loop_normal, dtype=np.float64).reshape(-1, 3))
    start = np.asarray(face_loop_start, dtype=np.int64)
    total = np.asarray(face_loop_total, dtype=np.int64)
    if faces is not None:
        start, total = start[faces], total[faces]
        ids = np.asarray(faces, dtype=np.int64)
    else:
        ids = np.arange(start.shape[0])
    if lock_to_object_scale:
        to_world = M
    else:
        # World-space displacement: positions and unit normals go to world space first.
        pos = pos @ M[:3, :3].T + M[:3, 3]
        ln = _unit(ln @ np.linalg.inv(M[:3, :3]))
        to_world = np.eye(4)

    kinds, P, N, UV, src = [], [], [], [], []
    for n_corners in np.unique(total):
        sel = np.nonzero(total == n_corners)[0]
        if n_corners < 3 or sel.size == 0:
            continue
        loops = start[sel, None] + np.arange(n_corners)[None, :]  # (k, n)
        p, nn, uv = pos[lv[loops]], ln[loops], luv[loops]
        if n_corners == 3:
            kinds.append(np.full(sel.size, TRIANGLE))
            P.append(np.concatenate([p, p[:, 2:3]], axis=1))
            N.append(np.concatenate([nn, nn[:, 2:3]], axis=1))
            UV.append(np.concatenate([uv, uv[:, 2:3]], axis=1))
            src.append(ids[sel])
        elif n_corners == 4:
            kinds.append(np.full(sel.size, QUAD))
            P.append(p)
            N.append(nn)
            UV.append(uv)
            src.append(ids[sel])
        else:
            # n quads around the centroid: (corner i, midpoint i->i+1, centroid, midpoint i-1->i).
            nxt = (np.arange(n_corners) + 1) % n_corners
            prv = (np.arange(n_corners) - 1) % n_corners
            for values, out in ((p, P), (nn, N), (uv, UV)):
                centre = values.mean(axis=1, keepdims=True)
                mid_next = 0.5 * (values + values[:, nxt])
                mid_prev = 0.5 * (values + values[:, prv])
                quad = np.stack([values, mid_next, np.broadcast_to(centre, values.shape), mid_prev], axis=2)
                quad = quad.reshape(-1, 4, values.shape[-1])  # (k * n, 4, c), corner-major per face
                # Not renormalised: Cycles (5.2, subd/interpolation.cpp) gives the n-gon's edge midpoints and
                # centre the plain averages of the corners' vertex normals and normalises only the value it
                # interpolates at each diced vertex (which evaluate() does).  Renormalising them here put the
                # flat n-gon cap of tests/test_cycles_curved.py 1.9 % of the displacement range off (p95);
                # unnormalised 0.05 %.  |N_k| <= 1 keeps face_planes' bound: N in the hull of the corners.
                out.append(quad)
            kinds.append(np.full(sel.size * n_corners, QUAD))
            src.append(np.repeat(ids[sel], n_corners))
    if not kinds:
        empty = np.zeros((0, 4, 3))
        return PatchMesh(
            np.zeros(0, dtype=np.int64),
            empty,
            empty,
            np.zeros((0, 4, 2)),
            np.zeros(0, dtype=np.int64),
            to_world,
        )
    order = np.argsort(np.concatenate(src), kind="stable")  # keep Blender's face order
    return PatchMesh(
        kind=np.concatenate(kinds)[order].astype(np.int64),
        position=np.concatenate(P)[order],
        normal=np.concatenate(N)[order],
        uv=np.concatenate(UV)[order],
        source_face=np.concatenate(src)[order],
        to_world=to_world,
    )


def patches_from_triangles(
    positions,
    loop_vertex,
    loop_uv,
    loop_normal,
    tri_loops,
    matrix_world,
    *,
    lock_to_object_scale: bool = True,
) -> PatchMesh:
    """Patches of a triangle list (a mesh given by its loop triangles only)."""
    tri = np.asarray(tri_loops, dtype=np.int64).reshape(-1, 3)
    # Re-express the triangles as polygons whose loops are consecutive.
    loops = tri.reshape(-1)
    return patches_from_polygons(
        np.asarray(positions),
        np.asarray(loop_vertex)[loops],
        np.asarray(loop_uv)[loops],
        np.asarray(loop_normal)[loops],
        np.arange(tri.shape[0]) * 3,
        np.full(tri.shape[0], 3),
        matrix_world,
        lock_to_object_scale=lock_to_object_scale,
    )


def patch_mesh(mesh, matrix_world: np.ndarray, *, lock_to_object_scale: bool = True) -> PatchMesh:
    """Patches of a ``core.shell.MeshArrays``: its polygons when known, else its triangles.

    The corner normals are the mesh's *vertex* normals when it has them: Cycles 5.2 subdivides the
    vertex-normal attribute and displaces along it whatever the faces' shading (measured: a flat-shaded
    cylinder's cap and sides match Cycles within 0.05 % of the displacement range (p95) this way and are
    15 % off with the flat corner normals; tests/test_cycles_curved.py).  Smooth faces without sharp edges or
    custom normals have corner normals equal to their vertex normals, so nothing changes for them.
    """
    if mesh.vertex_normal is not None:
        mesh = dataclasses.replace(
            mesh, loop_normal=np.asarray(mesh.vertex_normal)[np.asarray(mesh.loop_vertex)]
        )
    if mesh.face_loop_start is not None and mesh.face_loop_total is not None:
        return patches_from_polygons(
            mesh.positions,
            mesh.loop_vertex,
            mesh.loop_uv,
            mesh.loop_normal,
            mesh.face_loop_start,
            mesh.face_loop_total,
            matrix_world,
            lock_to_object_scale=lock_to_object_scale,
        )
    return patches_from_triangles(
        mesh.positions,
        mesh.loop_vertex,
        mesh.loop_uv,
        mesh.loop_normal,
        mesh.tri_loops,
        matrix_world,
        lock_to_object_scale=lock_to_object_scale,
    )


def subset(mesh: PatchMesh, keep: np.ndarray) -> PatchMesh:
    """The faces of ``mesh`` where ``keep`` (bool or indices)."""
    return PatchMesh(
        kind=mesh.kind[keep],
        position=mesh.position[keep],
        normal=mesh.normal[keep],
        uv=mesh.uv[keep],
        source_face=mesh.source_face[keep],
        to_world=mesh.to_world,
    )


def nondegenerate_faces(mesh: PatchMesh) -> np.ndarray:
    """(F,) True where a face has both area and UV area (the flat shell drops the others, core/shell.py)."""
    if mesh.face_count == 0:
        return np.zeros(0, dtype=bool)
    P, UV = mesh.position, mesh.uv
    # Twice the area of the polygon (corner 3 repeats corner 2 on a triangle, which adds nothing).
    nxt = [1, 2, 3, 0]
    area3 = np.linalg.norm(sum(np.cross(P[:, k], P[:, nxt[k]]) for k in range(4)), axis=-1)
    area_uv = np.abs(sum(UV[:, k, 0] * UV[:, nxt[k], 1] - UV[:, nxt[k], 0] * UV[:, k, 1] for k in range(4)))
    scale = max(float(np.abs(P).max()), 1e-12)
    # The same thresholds as core/shell.build_shell's (relative to the mesh's size; UV area absolute).
    return (
        (area3 > 1e-12 * scale * scale)
        & (area_uv > 1e-14)
        & np.isfinite(P).all(axis=(1, 2))
        & np.isfinite(UV).all(axis=(1, 2))
    )


# ---- Evaluation ---------------------------------------------------------


def weights(kind: np.ndarray, s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corner weights and their s, t derivatives, each (..., 4)."""
    s, t = np.asarray(s, dtype=np.float64), np.asarray(t, dtype=np.float64)
    quad = np.asarray(kind) == QUAD
    zero, one = np.zeros_like(s), np.ones_like(s)
    w_tri = np.stack([1.0 - s - t, s, t, zero], axis=-1)
    ws_tri = np.stack([-one, one, zero, zero], axis=-1)
    wt_tri = np.stack([-one, zero, one, zero], axis=-1)
    w_quad = np.stack([(1 - s) * (1 - t), s * (1 - t), s * t, (1 - s) * t], axis=-1)
    ws_quad = np.stack([-(1 - t), 1 - t, t, -t], axis=-1)
    wt_quad = np.stack([-(1 - s), -s, s, 1 - s], axis=-1)
    q = quad[..., None]
    return np.where(q, w_quad, w_tri), np.where(q, ws_quad, ws_tri), np.where(q, wt_quad, wt_tri)


def inside_domain(kind: np.ndarray, s: np.ndarray, t: np.ndarray, eps: float = DOMAIN_EPSILON) -> np.ndarray:
    quad = np.asarray(kind) == QUAD
    tri_in = (s >= -eps) & (t >= -eps) & (s + t <= 1.0 + eps)
    quad_in = (s >= -eps) & (t >= -eps) & (s <= 1.0 + eps) & (t <= 1.0 + eps)
    return np.where(quad, quad_in, tri_in)


@dataclass(frozen=True)
class PatchPoint:
    position: np.ndarray  # (..., 3) base point P
    normal: np.ndarray  # (..., 3) unit displacement direction n
    uv: np.ndarray  # (..., 2)
    dP: tuple[np.ndarray, np.ndarray]  # dP/ds, dP/dt
    dn: tuple[np.ndarray, np.ndarray]  # dn/ds, dn/dt (of the normalised normal)
    duv: tuple[np.ndarray, np.ndarray]


def evaluate(mesh: PatchMesh, face: np.ndarray, s: np.ndarray, t: np.ndarray) -> PatchPoint:
    """The base surface, its unit normal and UV at (s, t) of each given face, with derivatives."""
    face = np.asarray(face, dtype=np.int64)
    return _evaluate_corners(mesh.kind[face], _corners(mesh, face), s, t)


def _corners(mesh: PatchMesh, face: np.ndarray) -> tuple:
    """Each face's corner positions, normals and UVs as 4 contiguous arrays apiece (corner-major)."""
    return tuple(
        tuple(np.ascontiguousarray(a[face][..., k, :]) for k in range(4))
        for a in (mesh.position, mesh.normal, mesh.uv)
    )


def _evaluate_corners(kind: np.ndarray, corners: tuple, s: np.ndarray, t: np.ndarray) -> PatchPoint:
    w, ws, wt = weights(kind, s, t)
    Pc, Nc, UVc = corners

    def mix(weights_, c):
        # Four terms by hand over contiguous corner arrays: faster than einsum for so short a contraction.
        return (
            weights_[..., 0:1] * c[0]
            + weights_[..., 1:2] * c[1]
            + weights_[..., 2:3] * c[2]
            + weights_[..., 3:4] * c[3]
        )

    N = mix(w, Nc)
    length = np.linalg.norm(N, axis=-1, keepdims=True)
    length = np.where(length > 1e-300, length, 1e-300)
    n = N / length
    dn = []
    for wd in (ws, wt):
        dN = mix(wd, Nc)
        dn.append((dN - n * np.sum(n * dN, axis=-1, keepdims=True)) / length)
    return PatchPoint(
        position=mix(w, Pc),
        normal=n,
        uv=mix(w, UVc),
        dP=(mix(ws, Pc), mix(wt, Pc)),
        dn=(dn[0], dn[1]),
        duv=(mix(ws, UVc), mix(wt, UVc)),
    )


def _solve3(a: np.ndarray, b: np.ndarray, c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """x with [a b c] x = r for (N, 3) columns a, b, c (Cramer's rule); 0 where the matrix is singular."""
    bc = np.cross(b, c)
    det = np.sum(a * bc, axis=-1)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    x0 = np.sum(r * bc, axis=-1)
    x1 = np.sum(a * np.cross(r, c), axis=-1)
    x2 = np.sum(a * np.cross(b, r), axis=-1)
    return np.stack([x0, x1, x2], axis=-1) * inv[:, None]


def displaced_point(mesh: PatchMesh, face, s, t, d) -> np.ndarray:
    """S = P + n d in displacement space."""
    pt = evaluate(mesh, face, s, t)
    return pt.position + pt.normal * np.asarray(d, dtype=np.float64)[..., None]


def _affine_guess(
    mesh: PatchMesh, face: np.ndarray, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, t, d) of x in the face's flat approximation: corner 0, its two edges, the mean normal."""
    P = mesh.position[face]
    kind = mesh.kind[face]
    e_s = P[:, 1] - P[:, 0]
    e_t = np.where((kind == QUAD)[:, None], P[:, 3] - P[:, 0], P[:, 2] - P[:, 0])
    nbar = _unit(mesh.normal[face].mean(axis=1))
    A = np.stack([e_s, e_t, nbar], axis=-1)
    rhs = x - P[:, 0]
    s0, t0 = np.zeros(face.shape[0]), np.zeros(face.shape[0])
    # A face with a collapsed edge at corner 0 (a quad whose corners 0 and 1 coincide, as pole quads
    # of some meshes do) makes these edges parallel or zero and np.linalg.solve raise: use the
    # patch's mean derivatives about its centre there, and where even those are singular (no area)
    # the centre itself with the offset along the mean normal.
    quad = (kind == QUAD)[:, None]
    centre_st = np.where(quad[:, 0], 0.5, 1.0 / 3.0)
    scale = np.linalg.norm(e_s, axis=-1) * np.linalg.norm(e_t, axis=-1)
    bad = ~(np.abs(np.linalg.det(A)) > 1e-12 * scale) | (scale == 0)
    if bad.any():
        centre = np.where(quad, P.mean(axis=1), P[:, :3].mean(axis=1))
        m_s = np.where(quad, 0.5 * (P[:, 1] - P[:, 0] + P[:, 2] - P[:, 3]), e_s)
        m_t = np.where(quad, 0.5 * (P[:, 3] - P[:, 0] + P[:, 2] - P[:, 1]), e_t)
        A2 = np.stack([m_s, m_t, nbar], axis=-1)
        scale2 = np.linalg.norm(m_s, axis=-1) * np.linalg.norm(m_t, axis=-1)
        bad2 = bad & (~(np.abs(np.linalg.det(A2)) > 1e-12 * scale2) | (scale2 == 0))
        A = np.where(bad[:, None, None], np.where(bad2[:, None, None], np.eye(3), A2), A)
        rhs = np.where(bad[:, None], x - centre, rhs)
        s0, t0 = np.where(bad, centre_st, 0.0), np.where(bad, centre_st, 0.0)
        # The identity's third row must read the offset along the normal, and its first two nothing.
        rhs = np.where(
            bad2[:, None],
            np.stack([np.zeros_like(s0), np.zeros_like(s0), np.sum((x - centre) * nbar, axis=-1)], axis=-1),
            rhs,
        )
    sol = np.linalg.solve(A, rhs[..., None])[..., 0]
    return s0 + sol[:, 0], t0 + sol[:, 1], sol[:, 2]


def invert(
    mesh: PatchMesh,
    face: np.ndarray,
    x: np.ndarray,
    *,
    iterations: int = NEWTON_ITERATIONS,
    guess: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
):
    """(s, t, d, converged) with S(s, t, d) = x for each point x of each given face (Newton, float64).

    Converges quadratically from the affine guess wherever the face's normals
    vary smoothly; ``converged`` is False where the residual stays above 1e-9
    of the face's size (a point far outside a strongly bent face).
    """
    face = np.asarray(face, dtype=np.int64).reshape(-1)
    x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    s, t, d = (
        _affine_guess(mesh, face, x) if guess is None else (np.array(g, dtype=np.float64) for g in guess)
    )
    size = np.linalg.norm(mesh.position[face].max(axis=1) - mesh.position[face].min(axis=1), axis=-1)
    kind, corners = mesh.kind[face], _corners(mesh, face)  # gathered once for every iteration
    for _ in range(iterations):
        pt = _evaluate_corners(kind, corners, s, t)
        r = x - (pt.position + pt.normal * d[:, None])
        delta = _solve3(pt.dP[0] + pt.dn[0] * d[:, None], pt.dP[1] + pt.dn[1] * d[:, None], pt.normal, r)
        s, t, d = s + delta[:, 0], t + delta[:, 1], d + delta[:, 2]
    pt = _evaluate_corners(kind, corners, s, t)
    residual = np.linalg.norm(x - (pt.position + pt.normal * d[:, None]), axis=-1)
    return s, t, d, residual <= 1e-9 * np.maximum(size, 1e-30)


# ---- Which faces need the curved model ----------------------------------


def affine_faces(mesh: PatchMesh, tolerance: float = AFFINE_TOLERANCE) -> np.ndarray:
    """(F,) True where the face's displaced volume is an affine image of (u, v, d): equal corner normals
    and positions an affine function of UVs.  Today's per-triangle maps are exact there."""
    if mesh.face_count == 0:
        return np.zeros(0, dtype=bool)
    P, N, UV = mesh.position, mesh.normal, mesh.uv
    size = np.maximum(np.linalg.norm(P.max(axis=1) - P.min(axis=1), axis=-1), 1e-30)
    same_normal = np.linalg.norm(N - N[:, :1], axis=-1).max(axis=1) <= tolerance
    # Fit P = A uv + c from corners 0, 1, 2 and test corner 3 (a triangle repeats corner 2).
    duv = np.stack([UV[:, 1] - UV[:, 0], UV[:, 2] - UV[:, 0]], axis=-1)  # (F, 2, 2) columns
    dP = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]], axis=-1)  # (F, 3, 2)
    det = np.linalg.det(duv)
    good = np.abs(det) > 1e-300
    inv = np.linalg.inv(np.where(good[:, None, None], duv, np.eye(2)))
    A = dP @ inv
    pred = P[:, 0] + np.einsum("fij,fj->fi", A, UV[:, 3] - UV[:, 0])
    planar_affine = np.linalg.norm(pred - P[:, 3], axis=-1) <= tolerance * size
    return same_normal & planar_affine & good


# ---- Conservative bounding planes ---------------------------------------


def face_planes(mesh: PatchMesh, d_lo: float, d_hi: float) -> np.ndarray:
    """(F, 6, 4) planes (m, offset), m unit, with m . x <= offset for every point of the face's displaced
    volume {P(s, t) + n(s, t) d : (s, t) in the domain, d in [d_lo, d_hi]}.

    Order: top, bottom, then one side per edge (a triangle repeats its last side).
    The bound is the support function split in two, both closed-form:
    m . P <= max_k m . P_k (P is a convex combination of the corners), and
    m . n d with n = N / |N|, N in the convex hull of the unit corner normals,
    so |N| in [rho, 1] with rho = min_k N_k . c (c the unit mean normal):
    m . n lies in [min(a, a / rho), max(b, b / rho)], a, b the extremes of m . N_k.
    """
    F = mesh.face_count
    P, N = mesh.position, mesh.normal
    kind = mesh.kind
    c = _unit(N.sum(axis=1))
    rho = np.einsum("fkc,fc->fk", N, c).min(axis=1)
    bent_over = rho <= 1e-3  # normals spread past a hemisphere: only |m . n| <= 1 is known
    rho = np.where(bent_over, 1.0, rho)

    nxt = np.array([1, 2, 3, 0])
    nxt_tri = np.array([1, 2, 0, 0])
    centroid = np.where((kind == QUAD)[:, None], P.mean(axis=1), P[:, :3].mean(axis=1))
    normals = [c, -c]
    for k in range(4):
        a_idx = np.full(F, k)
        b_idx = np.where(kind == QUAD, nxt[k], nxt_tri[k])
        if k == 3:
            a_idx = np.where(kind == QUAD, 3, 2)
        pa = P[np.arange(F), a_idx]
        pb = P[np.arange(F), b_idx]
        m = _unit(np.cross(pb - pa, c))
        outward = np.sum(m * (pa - centroid), axis=-1) >= 0
        normals.append(np.where(outward[:, None], m, -m))
    m_all = np.stack(normals, axis=1)  # (F, 6, 3)
    mp = np.einsum("fjc,fkc->fjk", m_all, P).max(axis=2)  # (F, 6)
    mn = np.einsum("fjc,fkc->fjk", m_all, N)
    a, b = mn.min(axis=2), mn.max(axis=2)
    r = rho[:, None]
    s_max = np.minimum(np.where(b > 0, b / r, b), 1.0)
    s_min = np.maximum(np.where(a < 0, a / r, a), -1.0)
    s_max = np.where(bent_over[:, None], 1.0, s_max)
    s_min = np.where(bent_over[:, None], -1.0, s_min)
    dn = np.maximum.reduce([d_hi * s_max, d_hi * s_min, d_lo * s_max, d_lo * s_min])
    # Widen by float32 round-off of the shader's test (relative to the face's extent).
    size = np.linalg.norm(P.max(axis=1) - P.min(axis=1), axis=-1)[:, None] + abs(d_hi) + abs(d_lo)
    offset = mp + dn + 1e-5 * size
    return np.concatenate([m_all, offset[..., None]], axis=-1)


def hull_vertices(planes: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """(F, 8, 3) vertices of each face's bounding polytope drawn as a prism (triangle: 6 used, the
    last two repeat) from its planes: corner k at the top and bottom, on the sides before and after it."""
    F = planes.shape[0]
    quad = kind == QUAD
    verts = np.zeros((F, 8, 3))
    n = np.where(quad, 4, 3)
    rows_f = np.arange(F)
    for k in range(4):
        before = 2 + (k - 1) % n  # side of the edge ending at corner k
        after = 2 + k % n  # side of the edge starting at corner k
        for level in (0, 1):  # plane 0 is the top, plane 1 the bottom
            rows = np.stack(
                [planes[rows_f, np.full(F, level)], planes[rows_f, before], planes[rows_f, after]], axis=1
            )  # (F, 3, 4)
            A, rhs = rows[:, :, :3], rows[:, :, 3]
            ok = np.abs(np.linalg.det(A)) > 1e-12
            sol = np.linalg.solve(np.where(ok[:, None, None], A, np.eye(3)), rhs[..., None])[..., 0]
            verts[:, k + 4 * level] = np.where(ok[:, None], sol, np.nan)
    # Triangles: corner 3 repeats corner 2.
    verts[~quad, 3] = verts[~quad, 2]
    verts[~quad, 7] = verts[~quad, 6]
    return verts


def ray_interval(
    planes: np.ndarray, origin: np.ndarray, direction: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Slab test of rays against each row's polytope: (t_in, t_out), t_in > t_out where missed."""
    m, off = planes[..., :3], planes[..., 3]
    num = off - np.einsum("...jc,...c->...j", m, origin)
    den = np.einsum("...jc,...c->...j", m, direction)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    enter = den < 0
    leave = den > 0
    parallel_out = (den == 0) & (num < 0)
    t_in = np.where(enter, t, -np.inf).max(axis=-1)
    t_out = np.where(leave, t, np.inf).min(axis=-1)
    t_out = np.where(parallel_out.any(axis=-1), -np.inf, t_out)
    return t_in, t_out
