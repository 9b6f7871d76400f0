# SPDX-License-Identifier: GPL-3.0-or-later
"""The exact reference on curved surfaces: first hits of rays with Blender's displaced surface.

The surface is ``core/patches.py``'s, face by face: S(s, t) = P + n (d_lo + (d_hi - d_lo) h(uv)).
Each face has its own texture space (u, v, z), z = (d - d_lo) / (d_hi - d_lo), reached from a
displacement-space point by ``patches.invert``.  A straight ray is a *curve* in that space; this
module follows it with chords and runs the exact bilinear cell walk (``reference.first_hit``) on
each chord.

Semantics (the GPU curved tracer follows the same rules):

* candidate (ray, face) pairs: the ray's slab interval [t_in, t_out] against the face's
  conservative bounding planes (``patches.face_planes``), clamped to t >= t_min;
* a face's *domain* is (s, t) in the face's parameter domain, widened by
  ``patches.DOMAIN_EPSILON`` so that neighbours overlap by a hair, and 0 <= z <= 1 (the floor
  widened by ``Z_FLOOR_EPS`` so that a descending ray reaches z = 0 itself);
* the face's hit is the first ray point in its domain with z <= h(uv), unless the ray's first
  point in the domain is already under the surface, i.e. z < h(uv) and z < 1 - ``Z_TOP_EPS``
  (the ray came in through an interior wall below the surface, where a nearer face holds its
  hit, or through the shell floor / an open boundary under the sheet): then the face gives no hit,
  as the affine renderer does (``core/rays.reference_hits``); with ``back_sides`` (Cycles' rule: a
  ray meets whichever side of a sheet it reaches; ``CurvedSurface`` takes it on open meshes, as the
  GPU does) its hit is the first point where the ray rises through the sheet (z >= h(uv)).  A ray
  entering through the top (z = 1) is never "under", even where h = 1;
* seams (``stitch_seams``, on by default): where a UV seam gives two neighbouring faces different
  heights along their shared edge, Cycles stitches the sheets together; here the step is a wall.
  A face entered under its surface through one of its edges (not its floor or top) whose entry
  point lies in a neighbouring face's domain above that neighbour's sheet is hit there (on the
  wall, whose normal is spanned by the edge and the displacement direction).  Under the
  neighbour's sheet too, the ray came from under the sheet: no hit; no neighbour (an open edge):
  no hit.  The GPU's rule (any entry under the surface through a shared edge is a hit) agrees
  except for rays that cross a shared edge under both sheets;
* the ray's hit is the nearest face hit.  Faces whose inversion does not converge at a point
  (far outside a strongly bent face) treat that point as outside their domain.

Accuracy.  The curve is cut at its exact crossings of every domain boundary (each found on the
true curve by regula falsi to ~1e-13 in s, t or z), so where a face's trace starts and ends is
exact, and neighbouring faces meet without a gap.  Between crossings the curve is replaced by
chords, bisected until the exactly inverted midpoint of the curve lies within
``UV_TOLERANCE_TEXELS`` (1e-4 texel) in uv and ``Z_TOLERANCE`` (1e-6) in z of the chord's
midpoint, at the same ray parameter.  For a curve whose deviation from the chord is quadratic
(any smooth curve, once the chord is short) the midpoint deviation is the chord's largest, so the
hit returned is the exact first hit (float64 cell walk) of a path within 1e-4 texel / 1e-6 z of
the true curve.  Where the surface is crossed transversally the hit moves by about that much
divided by the sine of the crossing angle in texture space (tests: <= 1e-3 texel, p99 <= 2e-4,
against a brute force); tangential (grazing) hits can move further, as for any finite-precision
reference.  The bound is only needed where the curve can come near the surface: a chord whose
curve provably stays above (or below) the height field over its uv box (min/max pyramid, with the
curve taken to stay within ``CLEAR_SAFETY`` x its midpoint deviation of the chord) is not refined
further; above the surface it cannot hit, below it its exact start node is the hit.  Those tests
are only applied once the midpoint deviation is below ``CLEAR_MAX_UV`` / ``CLEAR_MAX_Z``, where the
curve is close to quadratic.  Chords still over the tolerance after ``MAX_DEPTH`` bisections are
counted in ``stats["unresolved"]``.

Pure numpy; no bpy, no gpu.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field

import numpy as np

from . import camera, curved_shell, patches, pyramids, reference
from .heightfield import HeightField, height_and_gradient, sample_bilinear
from .patches import QUAD, PatchMesh

UV_TOLERANCE_TEXELS = 1e-4  # largest chord midpoint deviation in uv, texels of the height image
Z_TOLERANCE = 1e-6  # ... and in z (fractions of the shell's thickness)
# Uniform pieces of each slab interval before adaptive bisection: enough that no piece spans an
# inflection of the curve whose midpoint happens to lie on its chord (a face is ~1/3 of its slab).
INITIAL_INTERVALS = 8
MAX_DEPTH = 22  # bisection levels per initial piece: 2^-22 of a face, far below any tolerance above
WARM_NEWTON = 4  # Newton steps from a warm start (quadratic convergence: 1e-3 -> 1e-24)
CROSSING_ITERATIONS = 8  # Illinois steps per domain crossing: near-linear constraints, ~1e-13 after 5
CROSSING_DONE = 1e-13  # a crossing node this close to its boundary (in s, t or z units) is converged
# Far enough outside a constraint (in s, t or z units) that an interval whose three samples all
# lie beyond it cannot dip into the domain: the curve moves less than this off its chord within
# one face long before the chords are accurate.
FAR_OUTSIDE = 0.25
# The floor z >= 0 is widened a little so that a descending chord reaches z = 0 itself, where the
# cell walk counts it as a hit even on texels with h = 0 exactly (the crossing node is only within
# ~1e-12 of z = 0, possibly above it).
Z_FLOOR_EPS = 1e-7
# A face's trace that begins at the top of the shell (z = 1 to round-off) never counts as starting
# under the surface, even where h = 1: the top is above or on the sheet (rays.reference_hits' rule).
Z_TOP_EPS = 1e-9
# Domain-crossing nodes are within ~1e-12 of their boundary; endpoint tests allow this much.
CROSS_TOL = 1e-9
# Chords need the tolerances above only where the curve may come near the surface.  A chord whose
# curve provably stays above (or below) the height field over its uv box (min/max pyramid,
# core/pyramids.query_minmax) cannot hold a crossing: it is kept as it is.  "Provably": the curve
# is taken to stay within CLEAR_SAFETY times the midpoint deviation (plus the pads) of the chord,
# which holds once the deviation is quadratic in the chord's length; the test is only applied to
# chords already that close (CLEAR_MAX_UV / CLEAR_MAX_Z).
CLEAR_SAFETY = 2.0
CLEAR_PAD_TEXELS = 1e-3
CLEAR_PAD_Z = 1e-4
CLEAR_MAX_UV = 0.5  # texels
CLEAR_MAX_Z = 0.05
# A seam candidate's neighbour holds the entry point when inside its domain to this much (s, t or z):
# the entry node is within ~1e-13 of the entered face's edge, which the two faces share up to
# float64 round-off of the positions, and the neighbour's own DOMAIN_EPSILON is included already.
SEAM_TOL = 1e-9
MIN_THICKNESS = 1e-6  # of the mesh's size, as core/shell.build_shell: a flat image still has a shell
PAIR_CHUNK = 20000  # (ray, face) pairs processed at a time: bounds memory
RAY_CHUNK = 2048  # rays per cull block ...
CULL_ELEMENTS = 2_000_000  # ... and at most this many (ray, face) tests in one (~16 MB per array)

_S, _T, _D, _U, _V, _Z, _OK = range(7)
FINE, ABOVE, BELOW, UNRESOLVED = range(4)  # chord status


@dataclass(frozen=True)
class CurvedHits:
    hit: np.ndarray  # (N,) bool
    t: np.ndarray  # (N,) world ray parameter (nan where missed)
    face: np.ndarray  # (N,) int64 patch index into the PatchMesh (-1 where missed)
    st: np.ndarray  # (N, 2) patch parameters (s, t) of the hit: the hit point inverted exactly
    uv: np.ndarray  # (N, 2) (unwrapped) uv of the hit on its chord (within the chord bound of uv(st))
    z: np.ndarray  # (N,) texture-space height of the hit, z <= h(uv) (z = h on a transversal hit,
    #                z < h on a seam's wall)
    position: np.ndarray  # (N, 3) world position (the ray's point at t)
    normal: np.ndarray  # (N, 3) world unit shading normal: normalize(dS/ds x dS/dt) with the height
    #                     gradient, outward; on a seam's wall, the wall's, facing the ray
    # pairs, skipped (entered after a nearer hit), chords, pieces (in-domain chord pieces),
    # unresolved (chords over the tolerance after MAX_DEPTH), stitched (hits on seams' walls)
    stats: dict = dc_field(default_factory=dict)


def _thickness(mesh: PatchMesh, d_lo: float, d_hi: float) -> float:
    size = float(np.abs(mesh.position).max()) if mesh.position.size else 1.0
    return max(float(d_hi) - float(d_lo), MIN_THICKNESS * max(1.0, size))


def _uv_of(mesh: PatchMesh, face: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    w, _, _ = patches.weights(mesh.kind[face], s, t)
    return np.einsum("nk,nkc->nc", w, mesh.uv[face])


def _newton(
    mesh: PatchMesh,
    face: np.ndarray,
    x: np.ndarray,
    s: np.ndarray,
    t: np.ndarray,
    d: np.ndarray,
    iterations: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """patches.invert's Newton iteration (same equations, same convergence test) from a given
    start, written out per corner with Cramer's rule: the reference spends most of its time here."""
    Pc, Nc = mesh.position[face], mesh.normal[face]
    quad = mesh.kind[face] == QUAD
    size = np.linalg.norm(Pc.max(axis=1) - Pc.min(axis=1), axis=-1)
    Pc, Nc = (np.ascontiguousarray(a.transpose(1, 0, 2)) for a in (Pc, Nc))  # (4, M, 3): corner-major
    s, t, d = (np.array(a, dtype=np.float64) for a in (s, t, d))
    one = np.ones_like(s)

    def mix(c0, c1, c2, c3, corners):
        return (
            c0[:, None] * corners[0]
            + c1[:, None] * corners[1]
            + c2[:, None] * corners[2]
            + c3[:, None] * corners[3]
        )

    def dot(a, b):
        return np.sum(a * b, axis=1)

    for it in range(iterations + 1):
        w = (
            np.where(quad, (1 - s) * (1 - t), 1 - s - t),
            np.where(quad, s * (1 - t), s),
            np.where(quad, s * t, t),
            np.where(quad, (1 - s) * t, 0.0),
        )
        ws = (
            np.where(quad, t - 1, -one),
            np.where(quad, 1 - t, one),
            np.where(quad, t, 0.0),
            np.where(quad, -t, 0.0),
        )
        wt = (
            np.where(quad, s - 1, -one),
            np.where(quad, -s, 0.0),
            np.where(quad, s, one),
            np.where(quad, 1 - s, 0.0),
        )
        N = mix(*w, Nc)
        length = np.maximum(np.linalg.norm(N, axis=1), 1e-300)
        n = N / length[:, None]
        r = x - (mix(*w, Pc) + n * d[:, None])
        if it == iterations:
            break
        dNs, dNt = mix(*ws, Nc), mix(*wt, Nc)
        dns = (dNs - n * dot(n, dNs)[:, None]) / length[:, None]
        dnt = (dNt - n * dot(n, dNt)[:, None]) / length[:, None]
        a = mix(*ws, Pc) + dns * d[:, None]
        b = mix(*wt, Pc) + dnt * d[:, None]
        bc = np.cross(b, n)
        det = dot(a, bc)
        ok = np.abs(det) > 1e-300
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        # Where J is singular patches.invert steps by r itself (J replaced by the identity).
        s = s + np.where(ok, dot(r, bc) * inv, r[:, 0])
        t = t + np.where(ok, dot(a, np.cross(r, n)) * inv, r[:, 1])
        d = d + np.where(ok, dot(a, np.cross(b, r)) * inv, r[:, 2])
    return s, t, d, np.linalg.norm(r, axis=1) <= 1e-9 * np.maximum(size, 1e-30)


def _states(
    mesh: PatchMesh,
    d_lo: float,
    thickness: float,
    face: np.ndarray,
    x: np.ndarray,
    guess: np.ndarray | None = None,
) -> np.ndarray:
    """(M, 7) [s, t, d, u, v, z, converged] of displacement-space points x on their faces."""
    if guess is None:
        s, t, d, ok = patches.invert(mesh, face, x)
    else:
        s, t, d, ok = _newton(mesh, face, x, guess[:, _S], guess[:, _T], guess[:, _D], WARM_NEWTON)
        bad = np.nonzero(~ok)[0]
        if bad.size:
            # A poor warm start (a chord far outside a bent face): retry from the affine guess.
            s2, t2, d2, ok2 = patches.invert(mesh, face[bad], x[bad])
            s[bad], t[bad], d[bad], ok[bad] = s2, t2, d2, ok2
    uv = _uv_of(mesh, face, s, t)
    z = (d - d_lo) / thickness
    return np.column_stack([s, t, d, uv[:, 0], uv[:, 1], z, ok.astype(np.float64)])


def _constraints(kind: np.ndarray, st: np.ndarray) -> np.ndarray:
    """(M, 6) domain constraints, all >= 0 inside: s, t, the far edge(s), z >= 0, z <= 1.
    A point whose inversion did not converge is outside (-1 everywhere)."""
    eps = patches.DOMAIN_EPSILON
    s, t, z = st[:, _S], st[:, _T], st[:, _Z]
    quad = kind == QUAD
    c = np.empty((st.shape[0], 6))
    c[:, 0] = s + eps
    c[:, 1] = t + eps
    c[:, 2] = np.where(quad, 1.0 + eps - s, 1.0 + eps - s - t)
    c[:, 3] = np.where(quad, 1.0 + eps - t, 1.0)  # a triangle has three edges
    c[:, 4] = z + Z_FLOOR_EPS
    c[:, 5] = 1.0 - z
    ok = st[:, _OK] > 0.5
    c[~ok] = -1.0
    c[~np.isfinite(c)] = -1.0
    return c


def _candidate_pairs(
    mesh: PatchMesh, planes: np.ndarray, o: np.ndarray, d: np.ndarray, t_min: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(ray, face, t_in, t_out) of every pair whose slab interval is non-empty past t_min, culled
    first by each face's AABB of its bounding polytope (patches.hull_vertices)."""
    F = mesh.face_count
    hull = patches.hull_vertices(planes, mesh.kind)
    with np.errstate(invalid="ignore"):
        lo, hi = np.nanmin(hull, axis=1), np.nanmax(hull, axis=1)
    unbounded = ~(np.isfinite(lo).all(axis=1) & np.isfinite(hi).all(axis=1))
    lo[unbounded], hi[unbounded] = -np.inf, np.inf
    # Widen by round-off of the vertices' solve, relative to the polytope's size.
    pad = 1e-9 * (1.0 + np.where(unbounded[:, None], 0.0, np.abs(hi - lo) + np.abs(lo)))
    lo, hi = lo - pad, hi + pad
    # Bounding spheres of the AABBs first, all pairs at once through matrix products (distance of
    # the centre from the ray's line), then the AABB slab test on the survivors only.
    bounded = ~unbounded
    centre = np.where(bounded[:, None], 0.5 * (lo + hi), 0.0)
    radius = np.where(bounded, 0.5 * np.linalg.norm(hi - lo, axis=1), np.inf)
    length = np.linalg.norm(d, axis=1)
    dn = d / np.where(length > 0, length, 1.0)[:, None]
    cc = np.sum(centre * centre, axis=1)
    rays, faces = [], []
    chunk = max(1, min(RAY_CHUNK, CULL_ELEMENTS // max(F, 1)))  # bounded (rays x faces) blocks
    for start in range(0, o.shape[0], chunk):
        oc, dc = o[start : start + chunk], dn[start : start + chunk]
        proj = dc @ centre.T - np.sum(oc * dc, axis=1)[:, None]  # (R, F) along the ray, world units
        w2 = cc[None, :] - 2.0 * (oc @ centre.T) + np.sum(oc * oc, axis=1)[:, None]
        dist2 = np.maximum(w2 - proj * proj, 0.0)
        # Round-off of the expanded squares: ~1e-16 of |o|^2 + |c|^2; pad far more than that.
        pad = 1e-9 * (1.0 + cc[None, :] + np.sum(oc * oc, axis=1)[:, None])
        tmin_world = t_min[start : start + chunk, None] * length[start : start + chunk, None]
        near = (dist2 <= radius[None, :] ** 2 + pad) & (proj + radius[None, :] >= tmin_world - pad)
        r, f = np.nonzero(near)
        rays.append(r + start)
        faces.append(f)
    ray = np.concatenate(rays) if rays else np.zeros(0, dtype=np.int64)
    face = np.concatenate(faces) if faces else np.zeros(0, dtype=np.int64)
    # AABB slab test per surviving pair.
    op, dp = o[ray], d[ray]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dp
        ta = (lo[face] - op) * inv
        tb = (hi[face] - op) * inv
    tlo, thi = np.minimum(ta, tb), np.maximum(ta, tb)
    par = dp == 0  # axis-parallel: inside the slab -> (-inf, inf), outside -> empty
    inside = (op >= lo[face]) & (op <= hi[face])
    tlo = np.where(par, np.where(inside, -np.inf, np.inf), tlo)
    thi = np.where(par, np.where(inside, np.inf, -np.inf), thi)
    tlo = np.where(np.isnan(tlo), -np.inf, tlo)
    thi = np.where(np.isnan(thi), np.inf, thi)
    keep = np.maximum(tlo.max(axis=1), t_min[ray]) <= thi.min(axis=1)
    ray, face = ray[keep], face[keep]
    t_in, t_out = patches.ray_interval(planes[face], o[ray], d[ray])
    t_in = np.maximum(t_in, t_min[ray])
    keep = (t_in <= t_out) & np.isfinite(t_in) & np.isfinite(t_out)
    return ray[keep], face[keep].astype(np.int64), t_in[keep], t_out[keep]


def _point(o: np.ndarray, d: np.ndarray, tau: np.ndarray) -> np.ndarray:
    return o + tau[:, None] * d


def _chords(
    mesh: PatchMesh,
    field: HeightField,
    pyr: pyramids.MinMaxPyramid,
    d_lo: float,
    thickness: float,
    o: np.ndarray,
    d: np.ndarray,
    face: np.ndarray,
    t0: np.ndarray,
    t1: np.ndarray,
    uv_tol: float,
    z_tol: float,
):
    """Chords of each pair's texture-space curve over [t0, t1] (pairs given by their rays' o, d).

    Returns (pair, tau_a, tau_b, state_a, state_b, status, unresolved): chords accurate to the
    tolerances (status FINE) or clear of the surface (ABOVE: provably above it, so no hit; BELOW)
    or still coarse after MAX_DEPTH bisections (UNRESOLVED), as yet uncut at
    domain boundaries, possibly outside the domain."""
    P = face.shape[0]
    scale_uv = np.array([field.width, field.height], dtype=np.float64)
    # Initial nodes, each warm-started from the previous one along the ray.
    K = INITIAL_INTERVALS
    taus = t0[:, None] + (t1 - t0)[:, None] * (np.arange(K + 1) / K)[None, :]
    nodes = []
    prev = None
    for k in range(K + 1):
        st = _states(mesh, d_lo, thickness, face, _point(o, d, taus[:, k]), prev)
        nodes.append(st)
        prev = np.where((st[:, _OK] > 0.5)[:, None], st, prev) if prev is not None else st
    pair = np.repeat(np.arange(P), K)
    ta = taus[:, :-1].reshape(-1)
    tb = taus[:, 1:].reshape(-1)
    node_arr = np.stack(nodes, axis=1)  # (P, K+1, 7)
    sa = node_arr[:, :-1].reshape(-1, 7)
    sb = node_arr[:, 1:].reshape(-1, 7)

    out = ([], [], [], [], [], [])
    unresolved = 0
    W, H = field.width, field.height
    for depth in range(MAX_DEPTH + 1):
        if pair.size == 0:
            break
        tm = 0.5 * (ta + tb)
        fm = face[pair]
        guess = 0.5 * (sa + sb)
        sm = _states(mesh, d_lo, thickness, fm, _point(o[pair], d[pair], tm), guess)
        kind = mesh.kind[fm]
        ca, cm, cb = _constraints(kind, sa), _constraints(kind, sm), _constraints(kind, sb)
        all_ok = (sa[:, _OK] > 0.5) & (sm[:, _OK] > 0.5) & (sb[:, _OK] > 0.5)
        err_uv = np.linalg.norm((sm[:, _U : _V + 1] - guess[:, _U : _V + 1]) * scale_uv, axis=1)
        err_z = np.abs(sm[:, _Z] - guess[:, _Z])
        fine = all_ok & (err_uv <= uv_tol) & (err_z <= z_tol)
        out_same = (ca < 0) & (cm < 0) & (cb < 0)
        far = (out_same & ((ca < -FAR_OUTSIDE) & (cm < -FAR_OUTSIDE) & (cb < -FAR_OUTSIDE))).any(axis=1)
        not_ok = ~((sa[:, _OK] > 0.5) | (sm[:, _OK] > 0.5) | (sb[:, _OK] > 0.5))
        drop = far | (fine & out_same.any(axis=1)) | not_ok
        # Clear of the surface over the chord's uv box?
        near = all_ok & ~fine & ~drop & (err_uv <= CLEAR_MAX_UV) & (err_z <= CLEAR_MAX_Z)
        above = np.zeros(pair.size, dtype=bool)
        below = np.zeros(pair.size, dtype=bool)
        if near.any():
            q = np.nonzero(near)[0]
            trio = np.stack([sa[q], sm[q], sb[q]], axis=1)  # (q, 3, 7)
            pad_uv = CLEAR_SAFETY * err_uv[q] + CLEAR_PAD_TEXELS
            pad_z = CLEAR_SAFETY * err_z[q] + CLEAR_PAD_Z
            h_lo, h_hi = pyramids.query_minmax(
                pyr,
                trio[:, :, _U].min(axis=1) - pad_uv / W,
                trio[:, :, _V].min(axis=1) - pad_uv / H,
                trio[:, :, _U].max(axis=1) + pad_uv / W,
                trio[:, :, _V].max(axis=1) + pad_uv / H,
            )
            above[q] = trio[:, :, _Z].min(axis=1) - pad_z > h_hi
            below[q] = trio[:, :, _Z].max(axis=1) + pad_z < h_lo
        last = depth == MAX_DEPTH
        done = ~drop & (fine | last | above | below)
        if last:
            unresolved += int((~drop & ~fine & ~above & ~below).sum())
        status = np.where(fine, FINE, np.where(above, ABOVE, np.where(below, BELOW, UNRESOLVED)))
        status = status.astype(np.int8)
        for lst, val in zip(out, (pair[done], ta[done], tb[done], sa[done], sb[done], status[done])):
            lst.append(val)
        split = ~drop & ~done
        pair = np.concatenate([pair[split], pair[split]])
        ta, tb = np.concatenate([ta[split], tm[split]]), np.concatenate([tm[split], tb[split]])
        sa, sb = np.concatenate([sa[split], sm[split]]), np.concatenate([sm[split], sb[split]])
    return (*(np.concatenate(x) for x in out), unresolved)


def _cut_at_crossings(
    mesh: PatchMesh,
    d_lo: float,
    thickness: float,
    o: np.ndarray,
    d: np.ndarray,
    face: np.ndarray,
    pair: np.ndarray,
    ta: np.ndarray,
    tb: np.ndarray,
    sa: np.ndarray,
    sb: np.ndarray,
    flag: np.ndarray,
):
    """Split chords at their exact domain crossings and keep the pieces inside the domain (each
    piece keeps its chord's ``flag``, and says which constraint its start crosses: -1 for none)."""
    M = pair.shape[0]
    kind = mesh.kind[face[pair]]
    ca, cb = _constraints(kind, sa), _constraints(kind, sb)
    # A crossing of constraint k matters only where no other constraint is negative at both ends
    # of the chord: such a chord's pieces all have that constraint negative at an end (a second
    # constraint's double crossing within one chord is not followed anyway), so they are outside.
    outside_both = (ca < 0) & (cb < 0)
    others_out = outside_both.sum(axis=1, keepdims=True) - outside_both > 0
    cross_r, cross_k = np.nonzero(((ca >= 0) != (cb >= 0)) & ~others_out)
    node_tau = np.full((M, 8), np.nan)
    node_st = np.zeros((M, 8, 7))
    node_kind = np.full((M, 8), -1, dtype=np.int64)  # the constraint a node crosses, -1: a chord end
    node_tau[:, 0], node_st[:, 0] = ta, sa
    node_tau[:, 7], node_st[:, 7] = tb, sb
    if cross_r.size:
        # Regula falsi (Illinois) on the exact constraint along the true curve.
        fr = face[pair[cross_r]]
        kr = mesh.kind[fr]
        lo_t, hi_t = ta[cross_r].copy(), tb[cross_r].copy()
        lo_s, hi_s = sa[cross_r].copy(), sb[cross_r].copy()
        flo = ca[cross_r, cross_k].copy()
        fhi = cb[cross_r, cross_k].copy()
        oo, dd = o[pair[cross_r]], d[pair[cross_r]]
        true_lo, true_hi = flo.copy(), fhi.copy()  # unhalved values, to pick the better end
        side = np.zeros(cross_r.size, dtype=np.int8)
        for _ in range(CROSSING_ITERATIONS):
            # Rows whose better end is already at the boundary (to round-off) are done.
            act = np.nonzero(np.minimum(np.abs(true_lo), np.abs(true_hi)) > CROSSING_DONE)[0]
            if act.size == 0:
                break
            with np.errstate(divide="ignore", invalid="ignore"):
                w = flo[act] / (flo[act] - fhi[act])
            # Clipped, not reset: w rounds to exactly 0 or 1 once one end has converged.
            w = np.where(np.isfinite(w), np.clip(w, 0.0, 1.0), 0.5)
            tc_a = lo_t[act] + w * (hi_t[act] - lo_t[act])
            guess = lo_s[act] + w[:, None] * (hi_s[act] - lo_s[act])
            sc_a = _states(mesh, d_lo, thickness, fr[act], _point(oo[act], dd[act], tc_a), guess)
            fc_a = _constraints(kr[act], sc_a)[np.arange(act.size), cross_k[act]]
            # Rows not iterated keep their brackets: give them "tc" = their better end, unchanged.
            keep_lo = np.abs(true_lo) <= np.abs(true_hi)
            tc = np.where(keep_lo, lo_t, hi_t)
            fc = np.where(keep_lo, true_lo, true_hi)
            sc = np.where(keep_lo[:, None], lo_s, hi_s)
            tc[act], fc[act], sc[act] = tc_a, fc_a, sc_a
            moving = np.zeros(cross_r.size, dtype=bool)
            moving[act] = True
            same_lo = (fc >= 0) == (flo >= 0)
            up_lo, up_hi = moving & same_lo, moving & ~same_lo
            # Illinois: halve the value kept twice in a row, so both ends converge.
            fhi = np.where(up_lo & (side == 1), 0.5 * fhi, fhi)
            flo = np.where(up_hi & (side == -1), 0.5 * flo, flo)
            lo_t = np.where(up_lo, tc, lo_t)
            flo = np.where(up_lo, fc, flo)
            true_lo = np.where(up_lo, fc, true_lo)
            lo_s = np.where(up_lo[:, None], sc, lo_s)
            hi_t = np.where(up_hi, tc, hi_t)
            fhi = np.where(up_hi, fc, fhi)
            true_hi = np.where(up_hi, fc, true_hi)
            hi_s = np.where(up_hi[:, None], sc, hi_s)
            side = np.where(up_lo, 1, np.where(up_hi, -1, side)).astype(np.int8)
        # The node is the bracket end nearer the boundary (within ~1e-13 of it: pieces are then
        # classified with CROSS_TOL).
        use_lo = np.abs(true_lo) <= np.abs(true_hi)
        node_t = np.where(use_lo, lo_t, hi_t)
        node_s = np.where(use_lo[:, None], lo_s, hi_s)
        node_tau[cross_r, 1 + cross_k] = node_t
        node_st[cross_r, 1 + cross_k] = node_s
        node_kind[cross_r, 1 + cross_k] = cross_k
    order = np.argsort(np.where(np.isnan(node_tau), np.inf, node_tau), axis=1, kind="stable")
    node_tau = np.take_along_axis(node_tau, order, axis=1)
    node_st = np.take_along_axis(node_st, order[..., None], axis=1)
    node_kind = np.take_along_axis(node_kind, order, axis=1)
    valid = ~np.isnan(node_tau)
    count = valid.sum(axis=1)
    # Pieces between consecutive valid nodes (valid nodes are first after the sort).
    j = np.arange(7)[None, :]
    piece = j < (count[:, None] - 1)
    r, jj = np.nonzero(piece)
    pa_t, pb_t = node_tau[r, jj], node_tau[r, jj + 1]
    pa_s, pb_s = node_st[r, jj], node_st[r, jj + 1]
    k2 = mesh.kind[face[pair[r]]]
    inside = (
        (_constraints(k2, pa_s) >= -CROSS_TOL).all(axis=1)
        & (_constraints(k2, pb_s) >= -CROSS_TOL).all(axis=1)
        & (pb_t >= pa_t)
    )
    return (
        pair[r][inside],
        pa_t[inside],
        pb_t[inside],
        pa_s[inside],
        pb_s[inside],
        flag[r][inside],
        node_kind[r, jj][inside],
    )


def _seam_walls(
    mesh: PatchMesh,
    field: HeightField,
    d_lo: float,
    thickness: float,
    o: np.ndarray,
    d: np.ndarray,
    ray: np.ndarray,
    face: np.ndarray,
    t0: np.ndarray,
    t1: np.ndarray,
    cand_ray: np.ndarray,
    cand_face: np.ndarray,
    cand_tau: np.ndarray,
    cand_state: np.ndarray,
) -> np.ndarray:
    """Which candidates (a face entered under its surface through one of its edges) meet a seam's wall:
    at the entry point some other face's domain holds the point (a neighbour across the edge) and the
    point is above every such neighbour's sheet.  Under a neighbour's sheet too, the ray came from under
    the sheet (the floor, an open edge): no wall.  No neighbour: an open edge, no wall."""
    C = cand_ray.size
    if C == 0:
        return np.zeros(0, dtype=bool)
    # All pairs of the candidates' rays whose slab holds the entry point, other than the entered face.
    by_ray = np.argsort(ray, kind="stable")
    ray_sorted = ray[by_ray]
    lo = np.searchsorted(ray_sorted, cand_ray, side="left")
    hi = np.searchsorted(ray_sorted, cand_ray, side="right")
    counts = hi - lo
    owner = np.repeat(np.arange(C), counts)
    offset = np.arange(owner.size) - np.repeat(np.cumsum(counts) - counts, counts)
    other = by_ray[lo[owner] + offset]
    # The slab is conservative, so a face whose volume holds the point has it in its slab interval.
    slack = 1e-9 * (1.0 + np.abs(cand_tau[owner]))
    use = (
        (face[other] != cand_face[owner])
        & (t0[other] <= cand_tau[owner] + slack)
        & (t1[other] >= cand_tau[owner] - slack)
    )
    owner, other = owner[use], other[use]
    near = np.zeros(C, dtype=bool)
    under_any = np.zeros(C, dtype=bool)
    if owner.size:
        fo = face[other]
        x = o[cand_ray[owner]] + cand_tau[owner, None] * d[cand_ray[owner]]
        st = _states(mesh, d_lo, thickness, fo, x, None)
        c = _constraints(mesh.kind[fo], st)
        # In the neighbour's domain, with the same allowance as the entered face's crossing node (its
        # sheet may sit at another height across a seam: any z of its shell counts).
        inside = (c >= -SEAM_TOL).all(axis=1)
        h = sample_bilinear(field, st[:, _U], st[:, _V])
        np.logical_or.at(near, owner[inside], True)
        np.logical_or.at(under_any, owner[inside], st[inside, _Z] < h[inside])
    return near & ~under_any


def _wall_normal(
    mesh: PatchMesh,
    face: np.ndarray,
    s: np.ndarray,
    t: np.ndarray,
    edge: np.ndarray,
    direction_world: np.ndarray,
) -> np.ndarray:
    """World unit normal of a seam's wall: spanned by the edge's tangent and the displacement direction,
    facing the ray."""
    pt = patches.evaluate(mesh, face, s, t)
    quad = mesh.kind[face] == QUAD
    # Constraints 0 (s = 0) and 2 (s = 1, or s + t = 1) run along t; 1 and 3 (t = 0, 1) along s.
    along_t = (edge == 0) | (edge == 2)
    tangent = np.where(along_t[:, None], pt.dP[1], pt.dP[0])
    hyp = ~quad & (edge == 2)
    tangent = np.where(hyp[:, None], pt.dP[1] - pt.dP[0], tangent)
    n = np.cross(tangent, pt.normal) @ np.linalg.inv(np.asarray(mesh.to_world, dtype=np.float64)[:3, :3])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return n * np.where(np.sum(n * direction_world, axis=1) > 0, -1.0, 1.0)[:, None]


def surface_normal(
    mesh: PatchMesh,
    field: HeightField,
    d_lo: float,
    d_hi: float,
    face: np.ndarray,
    s: np.ndarray,
    t: np.ndarray,
) -> np.ndarray:
    """World unit normal of the displaced surface S = P + n d(h(uv)) at (s, t): cross(dS/ds, dS/dt)
    with the height gradient term, oriented like cross(dP/ds, dP/dt) . n (the face's outside)."""
    face = np.asarray(face, dtype=np.int64)
    thickness = _thickness(mesh, d_lo, d_hi)
    pt = patches.evaluate(mesh, face, s, t)
    h, grad = height_and_gradient(field, pt.uv[:, 0], pt.uv[:, 1])
    disp = d_lo + thickness * h
    tangents = []
    for k in range(2):
        dd = thickness * np.sum(grad * pt.duv[k], axis=1)  # d(displacement)/d(s or t)
        tangents.append(pt.dP[k] + pt.dn[k] * disp[:, None] + pt.normal * dd[:, None])
    n = np.cross(tangents[0], tangents[1])
    outside = np.sign(np.sum(np.cross(pt.dP[0], pt.dP[1]) * pt.normal, axis=1))
    n = n * np.where(outside == 0, 1.0, outside)[:, None]
    # Normals are covectors: world normal = inverse transpose of the linear part, which keeps the
    # outside outside under mirroring (negative scale) too.
    lin_inv = np.linalg.inv(np.asarray(mesh.to_world, dtype=np.float64)[:3, :3])
    n = n @ lin_inv
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def first_hits(
    mesh: PatchMesh,
    field: HeightField,
    d_lo: float,
    d_hi: float,
    origin_world: np.ndarray,
    direction_world: np.ndarray,
    *,
    t_min: float | np.ndarray | None = None,
    uv_tolerance: float = UV_TOLERANCE_TEXELS,
    z_tolerance: float = Z_TOLERANCE,
    stitch_seams: bool = True,
    back_sides: bool = False,
) -> CurvedHits:
    """First hits of world rays with the mesh's displaced surface (semantics: the module docstring).

    ``d_lo``, ``d_hi``: the displacement at z = 0 and z = 1 (``HeightField.displacement_range``).
    ``direction_world`` need not be unit; ``t`` is in its units, and since rays are moved into
    displacement space by the inverse of the affine ``mesh.to_world``, the same t there.
    ``t_min`` (default 0): no hit before it.  ``stitch_seams``: close the steps that UV seams leave
    between neighbouring faces' sheets with walls, as Cycles stitches its patches (module docstring).
    ``back_sides`` (Cycles' rule, which the GPU's curved march follows on open meshes): a face entered
    under its sheet is hit where the ray first rises through the sheet (its back side; the normal turned
    to the ray), not missed.
    """
    o_w = np.atleast_2d(np.asarray(origin_world, dtype=np.float64)).reshape(-1, 3)
    d_w = np.atleast_2d(np.asarray(direction_world, dtype=np.float64)).reshape(-1, 3)
    o_w, d_w = (np.array(a) for a in np.broadcast_arrays(o_w, d_w))
    N = o_w.shape[0]
    tmin = np.broadcast_to(np.asarray(0.0 if t_min is None else t_min, dtype=np.float64), (N,)).copy()
    M = np.asarray(mesh.to_world, dtype=np.float64)
    Minv = np.linalg.inv(M)
    o = o_w @ Minv[:3, :3].T + Minv[:3, 3]
    d = d_w @ Minv[:3, :3].T
    thickness = _thickness(mesh, d_lo, d_hi)
    planes = patches.face_planes(mesh, d_lo, d_lo + thickness)
    best = _BestHits(N)
    stats = {"pairs": 0, "skipped": 0, "chords": 0, "pieces": 0, "unresolved": 0, "stitched": 0}
    if mesh.face_count and N:
        ray, face, t0, t1 = _ordered_pairs(mesh, planes, o, d, tmin)
        stats["pairs"] = int(ray.size)
        tracer = _PieceTracer(
            mesh, field, d_lo, thickness, uv_tolerance, z_tolerance, stitch_seams, back_sides
        )
        for start in range(0, ray.size, PAIR_CHUNK):
            sl = slice(start, start + PAIR_CHUNK)
            open_ = t0[sl] <= best.t[ray[sl]]
            stats["skipped"] += int((~open_).sum())
            r, f, c0, c1 = ray[sl][open_], face[sl][open_], t0[sl][open_], t1[sl][open_]
            if r.size:
                tracer.trace(o, d, r, f, c0, c1, best, stats)
        if tracer.stitch:
            _stitch_seam_walls(
                mesh, field, d_lo, thickness, o, d, (ray, face, t0, t1), tracer.stitch, best, stats
            )
    return _curved_hits(mesh, field, d_lo, d_hi, thickness, o, d, o_w, d_w, best, stats)


class _BestHits:
    """Each ray's nearest hit so far: t, face, texture point (u, v, z), the face state there (Newton's
    guess for the final inversion), whether it is a back side and the seam wall's edge (-1: the sheet)."""

    def __init__(self, n: int) -> None:
        self.t = np.full(n, np.inf)
        self.face = np.full(n, -1, dtype=np.int64)
        self.uvz = np.full((n, 3), np.nan)
        self.guess = np.zeros((n, 7))
        self.back = np.zeros(n, dtype=bool)
        self.wall_edge = np.full(n, -1, dtype=np.int64)


def _nearest_per_ray(rays: np.ndarray, tau: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """Of the candidates `sel` (indices into rays and tau), the nearest one of each ray."""
    sel = sel[np.lexsort((tau[sel], rays[sel]))]
    keep = np.ones(sel.size, dtype=bool)
    keep[1:] = rays[sel][1:] != rays[sel][:-1]
    return sel[keep]


def _ordered_pairs(mesh: PatchMesh, planes, o, d, tmin) -> tuple[np.ndarray, ...]:
    """(ray, face, t0, t1) of every ray and face slab it crosses, each ray's pairs in the order it enters
    their slabs, and all rays' first pairs first: a pair entered after its ray's best hit so far cannot
    hold the nearest hit and is skipped (the far side of a closed mesh, mostly)."""
    ray, face, t0, t1 = _candidate_pairs(mesh, planes, o, d, tmin)
    order = np.lexsort((t0, ray))
    first_of_ray = np.ones(order.size, dtype=bool)
    first_of_ray[1:] = ray[order][1:] != ray[order][:-1]
    rank = np.arange(order.size) - np.maximum.accumulate(np.where(first_of_ray, np.arange(order.size), 0))
    order = order[np.argsort(rank, kind="stable")]
    return ray[order], face[order], t0[order], t1[order]


class _PieceTracer:
    """Traces chunks of (ray, face) pairs: their chords, cut where they cross the sheet's bounds, each
    piece searched exactly in texture space, the nearest hits kept in a _BestHits; seams entered under the
    sheet are collected for the walls (``stitch``)."""

    def __init__(self, mesh, field, d_lo, thickness, uv_tolerance, z_tolerance, stitch_seams, back_sides):
        self.mesh, self.field, self.d_lo, self.thickness = mesh, field, d_lo, thickness
        self.uv_tolerance, self.z_tolerance = uv_tolerance, z_tolerance
        self.stitch_seams, self.back_sides = stitch_seams, back_sides
        self.pyramid = pyramids.build_minmax_pyramid(field)
        # From under the sheet its first rise through it is the first hit of the mirrored ray (z -> 1 - z)
        # with the mirrored field (h -> 1 - h): z >= h is z' <= h'.
        self.mirrored = dataclasses.replace(
            field, normalized=(1.0 - np.asarray(field.normalized)).astype(np.float32)
        )
        self.stitch: list[tuple[np.ndarray, ...]] = []

    def trace(self, o, d, r, f, c0, c1, best: _BestHits, stats: dict) -> None:
        mesh, field, d_lo, thickness = self.mesh, self.field, self.d_lo, self.thickness
        oo, dd = o[r], d[r]
        pair, ta, tb, sa, sb, status, unresolved = _chords(
            mesh, field, self.pyramid, d_lo, thickness, oo, dd, f, c0, c1, self.uv_tolerance, self.z_tolerance
        )
        stats["chords"] += int(pair.size)
        stats["unresolved"] += unresolved
        pair, ta, tb, sa, sb, status, entry = _cut_at_crossings(
            mesh, d_lo, thickness, oo, dd, f, pair, ta, tb, sa, sb, status
        )
        above = status == ABOVE
        stats["pieces"] += int(pair.size)
        if pair.size == 0:
            return
        # The first piece of each pair: does the face's trace begin under the surface?
        order = np.lexsort((ta, pair))
        pair, ta, tb, sa, sb = pair[order], ta[order], tb[order], sa[order], sb[order]
        above, entry = above[order], entry[order]
        first = np.ones(pair.size, dtype=bool)
        first[1:] = pair[1:] != pair[:-1]
        h0 = sample_bilinear(field, sa[:, _U], sa[:, _V])
        starts_under = first & (sa[:, _Z] < 1.0 - Z_TOP_EPS) & (sa[:, _Z] < h0)
        under_pair = np.zeros(f.size, dtype=bool)
        under_pair[pair[starts_under]] = True
        if self.stitch_seams:
            # Entered under the surface through an edge (s, t constraints 0-3): a seam's wall,
            # if a neighbour's sheet there is below the ray (resolved once all pairs are known).
            seam = np.nonzero(starts_under & (entry >= 0) & (entry <= 3))[0]
            self.stitch.append((r[pair[seam]], f[pair[seam]], ta[seam], sa[seam], entry[seam]))
        # Pieces provably above the surface cannot hit: no need to walk them (from below either: a
        # rise through the sheet lies in the piece before one that is clear above it).
        back = under_pair[pair] & ~above
        live = (~under_pair[pair] & ~above) | (back if self.back_sides else False)
        pair, ta, tb, sa, sb, back = pair[live], ta[live], tb[live], sa[live], sb[live], back[live]
        if pair.size == 0:
            return
        oc = sa[:, _U : _Z + 1]
        dc = sb[:, _U : _Z + 1] - oc
        hits = reference.first_hit(field, oc, dc, 1.0)
        if back.any():
            flip = np.array([1.0, 1.0, -1.0])
            from_below = reference.first_hit(
                self.mirrored, oc[back] * flip + np.array([0.0, 0.0, 1.0]), dc[back] * flip, 1.0
            )
            hits = _with_back_hits(hits, back, from_below)
        hit = hits.hit
        frac = np.where(hit, hits.t, np.inf)
        tau = np.where(hit, ta + np.clip(frac, 0.0, 1.0) * (tb - ta), np.inf)
        # Nearest hit per ray among this chunk's pieces, then against earlier chunks.
        rr = r[pair]
        sel = np.nonzero(hit)[0]
        if sel.size == 0:
            return
        sel = _nearest_per_ray(rr, tau, sel)
        rays_hit = rr[sel]
        better = tau[sel] < best.t[rays_hit]
        sel, rays_hit = sel[better], rays_hit[better]
        best.t[rays_hit] = tau[sel]
        best.face[rays_hit] = f[pair[sel]]
        best.uvz[rays_hit, 0:2] = hits.uv[sel]
        best.uvz[rays_hit, 2] = hits.z[sel]
        best.back[rays_hit] = back[sel]
        w = np.clip(frac[sel], 0.0, 1.0)[:, None]
        best.guess[rays_hit] = sa[sel] + w * (sb[sel] - sa[sel])


def _stitch_seam_walls(mesh, field, d_lo, thickness, o, d, pairs, stitch, best: _BestHits, stats) -> None:
    """Seam walls nearer than each ray's best hit replace it (the nearest wall of a ray)."""
    ray, face, t0, t1 = pairs
    sr, sf, st_tau, st_state, st_edge = (np.concatenate(x) for x in zip(*stitch))
    walls = _seam_walls(mesh, field, d_lo, thickness, o, d, ray, face, t0, t1, sr, sf, st_tau, st_state)
    nearer = walls & (st_tau < best.t[sr])
    sel = _nearest_per_ray(sr, st_tau, np.nonzero(nearer)[0])
    stats["stitched"] = int(sel.size)
    rays_hit = sr[sel]
    best.t[rays_hit] = st_tau[sel]
    best.face[rays_hit] = sf[sel]
    best.uvz[rays_hit] = st_state[sel][:, _U : _Z + 1]
    best.guess[rays_hit] = st_state[sel]
    best.wall_edge[rays_hit] = st_edge[sel]
    best.back[rays_hit] = False


def _curved_hits(mesh, field, d_lo, d_hi, thickness, o, d, o_w, d_w, best: _BestHits, stats) -> CurvedHits:
    """The hits' exact face states, normals (back sides and seam walls facing the ray) and positions."""
    N = o.shape[0]
    hit = np.isfinite(best.t)
    idx = np.nonzero(hit)[0]
    st = np.full((N, 2), np.nan)
    normal = np.full((N, 3), np.nan)
    position = np.full((N, 3), np.nan)
    if idx.size:
        x = _point(o[idx], d[idx], best.t[idx])
        exact = _states(mesh, d_lo, thickness, best.face[idx], x, best.guess[idx])
        st[idx] = exact[:, _S : _T + 1]
        normal[idx] = surface_normal(mesh, field, d_lo, d_hi, best.face[idx], exact[:, _S], exact[:, _T])
        normal[idx[best.back[idx]]] *= -1.0  # the back side, facing the ray
        wall = best.wall_edge[idx] >= 0
        if wall.any():
            normal[idx[wall]] = _wall_normal(
                mesh,
                best.face[idx[wall]],
                exact[wall, _S],
                exact[wall, _T],
                best.wall_edge[idx[wall]],
                d_w[idx[wall]],
            )
        position[idx] = o_w[idx] + best.t[idx, None] * d_w[idx]
    return CurvedHits(
        hit=hit,
        t=np.where(hit, best.t, np.nan),
        face=best.face,
        st=st,
        uv=np.where(hit[:, None], best.uvz[:, :2], np.nan),
        z=np.where(hit, best.uvz[:, 2], np.nan),
        position=position,
        normal=normal,
        stats=stats,
    )


def _with_back_hits(
    front: reference.RayHits, back: np.ndarray, from_below: reference.RayHits
) -> reference.RayHits:
    """The pieces' hits, those of ``back`` pieces replaced by their mirrored walk's (z mirrored back)."""
    hit, t, uv, z = (np.array(a, copy=True) for a in (front.hit, front.t, front.uv, front.z))
    hit[back], t[back], uv[back] = from_below.hit, from_below.t, from_below.uv
    z[back] = 1.0 - np.asarray(from_below.z)
    return dataclasses.replace(front, hit=hit, t=t, uv=uv, z=z)


# ---- Whole views --------------------------------------------------------


@dataclass(frozen=True)
class CurvedSurface:
    """One drawn surface: its patches, height field and displacement range (z = 0 and z = 1)."""

    mesh: PatchMesh
    field: HeightField
    d_lo: float
    d_hi: float
    # Whether rays meet its sheets' back sides (first_hits): None, on open meshes (an edge no other face
    # shares), as the GPU's curved march draws them; a closed mesh seen from outside is met from outside.
    back_sides: bool | None = None

    def shows_back_sides(self) -> bool:
        if self.back_sides is not None:
            return bool(self.back_sides)
        return bool(self.mesh.face_count) and bool(curved_shell.open_edges(self.mesh).any())


@dataclass(frozen=True)
class CurvedView:
    mask: np.ndarray  # (H, W) bool
    uv: np.ndarray  # (H, W, 2)
    z: np.ndarray  # (H, W)
    depth: np.ndarray  # (H, W) view-space depth (distance along the view axis, -z_view), nan where missed
    face: np.ndarray  # (H, W) int64 patch index in its surface's PatchMesh, -1 where missed
    polygon: np.ndarray  # (H, W) int64 the Blender polygon of that patch (PatchMesh.source_face), -1
    surface_index: np.ndarray  # (H, W) int64, -1 where missed
    position: np.ndarray  # (H, W, 3) world
    normal: np.ndarray  # (H, W, 3) world unit shading normal
    t: np.ndarray  # (H, W) ray parameter of camera.pixel_rays' rays


def reference_view(
    surfaces: Sequence[CurvedSurface] | CurvedSurface,
    view_matrix: np.ndarray,
    projection: np.ndarray,
    width: int,
    height: int,
) -> CurvedView:
    """The exact curved reference for every pixel of a camera view (rays: ``camera.pixel_rays``,
    from the near plane), nearest hit across the surfaces."""
    if isinstance(surfaces, CurvedSurface):
        surfaces = [surfaces]
    V = np.asarray(view_matrix, dtype=np.float64)
    origin, direction = camera.pixel_rays(V, np.asarray(projection, dtype=np.float64), width, height)
    origin, direction = origin.reshape(-1, 3), direction.reshape(-1, 3)
    n = origin.shape[0]
    t = np.full(n, np.inf)
    uv = np.full((n, 2), np.nan)
    z = np.full(n, np.nan)
    face = np.full(n, -1, dtype=np.int64)
    polygon = np.full(n, -1, dtype=np.int64)
    which = np.full(n, -1, dtype=np.int64)
    position = np.full((n, 3), np.nan)
    normal = np.full((n, 3), np.nan)
    for index, surf in enumerate(surfaces):
        h = first_hits(
            surf.mesh, surf.field, surf.d_lo, surf.d_hi, origin, direction, back_sides=surf.shows_back_sides()
        )
        better = h.hit & (h.t < t)
        t[better] = h.t[better]
        uv[better], z[better], face[better] = h.uv[better], h.z[better], h.face[better]
        polygon[better] = surf.mesh.source_face[h.face[better]]
        position[better], normal[better] = h.position[better], h.normal[better]
        which[better] = index
    mask = np.isfinite(t)
    view_pos = position @ V[:3, :3].T + V[:3, 3]
    depth = np.where(mask, -view_pos[:, 2], np.nan)
    shape = (height, width)
    return CurvedView(
        mask=mask.reshape(shape),
        uv=uv.reshape(shape + (2,)),
        z=z.reshape(shape),
        depth=depth.reshape(shape),
        face=face.reshape(shape),
        polygon=polygon.reshape(shape),
        surface_index=which.reshape(shape),
        position=position.reshape(shape + (3,)),
        normal=normal.reshape(shape + (3,)),
        t=np.where(mask, t, np.nan).reshape(shape),
    )
