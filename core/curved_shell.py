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
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from . import patches, pyramids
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


def _tex_point(mesh: PatchMesh, face, s, t, d, d_lo, d_hi, texels):
    pt = patches.evaluate(mesh, face, s, t)
    thickness = max(d_hi - d_lo, 1e-30)
    return np.concatenate(
        [pt.uv * texels / CHORD_TOLERANCE_TEXELS, ((d - d_lo) / thickness / CHORD_TOLERANCE_Z)[..., None]],
        axis=-1,
    )


def chord_constants(
    mesh: PatchMesh, planes: np.ndarray, d_lo: float, d_hi: float, texels: tuple[int, int], affine: np.ndarray
) -> np.ndarray:
    """sqrt of each face's largest chord-midpoint deviation per squared length (tolerance units)."""
    F = mesh.face_count
    out = np.zeros(F)
    curved = np.nonzero(~affine)[0]
    if curved.size == 0:
        return out
    hull = patches.hull_vertices(planes[curved], mesh.kind[curved])  # (C, 8, 3)
    # Sample chords through the hull (corners 0-3 on the top, 4-7 below them): the verticals, the top's
    # and the bottom's diagonals, the space diagonals, and the space diagonals pulled halfway to the
    # centre (chords that stay inside the volume).  Grazing and steep rays both bend most along these.
    centre = np.nanmean(hull, axis=1, keepdims=True)
    points = np.concatenate([hull, 0.5 * (hull + centre)], axis=1)  # (C, 16, 3)
    i = np.array(SAMPLE_CHORDS)[:, 0]
    j = np.array(SAMPLE_CHORDS)[:, 1]
    a, b = points[:, i], points[:, j]  # (C, P, 3)
    C, P = a.shape[0], a.shape[1]
    face = np.repeat(curved, P)
    tex = []
    for x in (a, 0.5 * (a + b), b):
        s, t, d, ok = patches.invert(mesh, face, x.reshape(-1, 3), iterations=CHORD_SAMPLE_NEWTON)
        tx = _tex_point(mesh, face, s, t, d, d_lo, d_hi, np.asarray(texels, dtype=np.float64))
        tex.append(np.where(ok[:, None], tx, np.nan))
    deviation = np.linalg.norm(0.5 * (tex[0] + tex[2]) - tex[1], axis=-1)
    length2 = np.sum((b - a) ** 2, axis=-1).reshape(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        per = np.where(length2 > 0, deviation / length2, 0.0).reshape(C, P)
    out[curved] = np.sqrt(
        CHORD_SAFETY
        * np.nan_to_num(np.nanmax(np.where(np.isnan(per), -np.inf, per), axis=1), nan=0.0, neginf=0.0)
    )
    return out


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
    F = mesh.face_count
    out = np.full((F, 4), -1, dtype=np.int64)
    if F == 0:
        return out
    n = np.where(mesh.kind == QUAD, 4, 3)
    scale = max(float(np.abs(mesh.position).max()), 1e-30)
    step = np.full(3, 1e-9 * scale)
    rows = np.arange(F)
    owners: dict[bytes, list[tuple[int, int]]] = {}
    for k in range(4):
        valid = k < n
        a = mesh.position[rows, k][valid]
        b = mesh.position[rows, (k + 1) % n][valid]
        for key, face in zip(map(bytes, _edge_key(a, b, step)), rows[valid].tolist()):
            owners.setdefault(key, []).append((face, k))
    for pair in owners.values():
        if len(pair) == 2:
            (f0, k0), (f1, k1) = pair
            out[f0, k0], out[f1, k1] = f1, f0
    return out


def _all_edge_bits(mesh: PatchMesh) -> np.ndarray:
    return np.where(mesh.kind == QUAD, 0b1111, 0b0111).astype(np.int64)


def _edge_bits(mesh: PatchMesh, *, with_uv: bool) -> np.ndarray:
    """(F,) bits of the edges another face shares (whole, or by a half), matched by position (and UV)."""
    F = mesh.face_count
    if F == 0:
        return np.zeros(0, dtype=np.int64)
    n = np.where(mesh.kind == QUAD, 4, 3)
    points = mesh.position
    scale = max(float(np.abs(points).max()), 1e-30)
    steps = [1e-9 * scale] * 3
    if with_uv:
        points = np.concatenate([points, mesh.uv], axis=-1)
        steps += [1e-7, 1e-7]  # UVs agree to float32 round-off of a shared corner
    step = np.asarray(steps)
    rows = np.arange(F)
    full_keys, half_keys, second_keys, owners, bits = [], [], [], [], []
    for k in range(4):
        valid = k < n
        a = points[rows, k][valid]
        b = points[rows, (k + 1) % n][valid]
        full_keys.append(_edge_key(a, b, step))
        half_keys.append(_edge_key(a, 0.5 * (a + b), step))
        second_keys.append(_edge_key(0.5 * (a + b), b, step))
        owners.append(rows[valid])
        bits.append(np.full(int(valid.sum()), 1 << k))
    full, half, second = np.concatenate(full_keys), np.concatenate(half_keys), np.concatenate(second_keys)
    owner, bit = np.concatenate(owners), np.concatenate(bits)
    # Owners of every key: whole edges and both halves alike.
    seen: dict[bytes, set] = {}
    for keys in (full, half, second):
        for key, who in zip(map(bytes, keys), owner.tolist()):
            seen.setdefault(key, set()).add(who)
    shared = np.array(
        [
            any(len(seen[k]) >= 2 for k in ks)
            for ks in zip(map(bytes, full), map(bytes, half), map(bytes, second))
        ],
        dtype=bool,
    )
    out = np.zeros(F, dtype=np.int64)
    np.bitwise_or.at(out, owner[shared], bit[shared])
    return out


def _edge_key(a: np.ndarray, b: np.ndarray, step) -> np.ndarray:
    qa, qb = np.rint(a / step).astype(np.int64), np.rint(b / step).astype(np.int64)
    less = _lex_less(qa, qb)[:, None]
    return np.concatenate([np.where(less, qa, qb), np.where(less, qb, qa)], axis=1)


def _lex_less(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise lexicographic a < b of integer (N, C) arrays."""
    less = np.zeros(a.shape[0], dtype=bool)
    equal = np.ones(a.shape[0], dtype=bool)
    for c in range(a.shape[1]):
        less |= equal & (a[:, c] < b[:, c])
        equal &= a[:, c] == b[:, c]
    return less


def _polytope_triangles(hull: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """(F, 12, 3) corner indices into each face's 8 hull vertices, two triangles per side."""
    quad = np.array(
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
    # A triangle's corner 3 repeats corner 2: its quad side 2-3 and the second cap halves degenerate.
    return np.broadcast_to(quad, (kind.shape[0], 12, 3))


def face_tops(mesh: PatchMesh, field: HeightField) -> np.ndarray:
    """(F,) the highest texture-space height the field reaches over each face's uv footprint (the bounding
    rectangle of its corners' uvs, which holds a bilinear quad's uv image too), conservatively with
    bilinear filtering (core/pyramids.query_minmax)."""
    if mesh.face_count == 0:
        return np.zeros(0)
    pyr = pyramids.build_minmax_pyramid(field)
    uv_lo, uv_hi = mesh.uv.min(axis=1), mesh.uv.max(axis=1)
    _, hi = pyramids.query_minmax(pyr, uv_lo[:, 0], uv_lo[:, 1], uv_hi[:, 0], uv_hi[:, 1])
    return np.clip(np.asarray(hi, dtype=np.float64), 0.0, 1.0)


def build_curved_shell(
    mesh: PatchMesh, d_lo: float, d_hi: float, texels: tuple[int, int], field: HeightField | None = None
) -> CurvedShell:
    """The polytopes, their face data and chord constants of one mesh's faces.

    With ``field`` each face's polytope ends at the highest displacement its own uv footprint reaches
    (what RMIP and tessellation-free displacement do with rectangle bounds): rays enter it later and
    fewer fragments overlap.  Its floor stays at the shell's floor, so a ray under a neighbour's surface
    still enters it through their shared edge (a UV seam's step)."""
    F = mesh.face_count
    if d_hi <= d_lo:
        d_hi = d_lo + 1e-6 * max(1.0, float(np.abs(mesh.position).max()) if F else 1.0)
    top = d_hi if field is None else (d_lo + (d_hi - d_lo) * face_tops(mesh, field))[:, None]
    planes = patches.face_planes(mesh, d_lo, top)
    affine = patches.affine_faces(mesh)
    chord = chord_constants(mesh, planes, d_lo, d_hi, texels, affine)
    hull = patches.hull_vertices(planes, mesh.kind)  # displacement space

    rows = max(-(-F // FACES_PER_ROW), 1)
    if rows > MAX_FACE_ROWS:
        raise ValueError(
            f"{F:,} faces: the curved preview draws at most {MAX_FACE_ROWS * FACES_PER_ROW:,} faces "
            "per object (decimate it, or split it into objects)"
        )
    data = np.zeros((rows * FACES_PER_ROW, FACE_TEXELS, 4), dtype=np.float64)
    data[:F, 0:4, :3] = mesh.position
    data[:F, 0:4, 3] = mesh.uv[..., 0]
    data[:F, 4:8, :3] = mesh.normal
    data[:F, 4:8, 3] = mesh.uv[..., 1]
    data[:F, 8, 0] = mesh.kind
    data[:F, 8, 1] = chord
    data[:F, 8, 2] = open_edges(mesh)
    data[:F, 8, 3] = seam_edges(mesh)
    data[:F, 9:15] = planes
    data[:F, 15] = edge_neighbours(mesh)
    face_data = data.reshape(rows, FACES_PER_ROW * FACE_TEXELS, 4).astype(np.float32)
    position, face_id, bounds = _placed(hull, mesh.kind, mesh.to_world)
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
    )


def moved(shell: CurvedShell, matrix_world: np.ndarray) -> CurvedShell:
    """The same shell under another object matrix (displacement in object space: everything in
    displacement space stays, only the drawn polytopes and the world -> displacement map change)."""
    M = np.asarray(matrix_world, dtype=np.float64).reshape(4, 4)
    position, face_id, bounds = _placed(shell.hull, shell.patches.kind, M)
    return dataclasses.replace(
        shell,
        patches=dataclasses.replace(shell.patches, to_world=M),
        position=position,
        face_id=face_id,
        bounds=bounds,
        disp_from_world=np.linalg.inv(M),
    )


def _placed(hull: np.ndarray, kind: np.ndarray, M: np.ndarray):
    """(triangle positions, face ids, world bounds) of the polytopes under M, wound outward."""
    F = hull.shape[0]
    hull_world = hull @ M[:3, :3].T + M[:3, 3]
    tri_idx = _polytope_triangles(hull, kind)
    tris = np.take_along_axis(hull_world[:, None, :, :], tri_idx[..., None], axis=2)  # (F, 12, 3, 3)
    # Wind every triangle counter-clockwise seen from outside its polytope (gl_FrontFacing).
    centre = np.nanmean(hull_world, axis=1)[:, None, :] if F else np.zeros((0, 1, 3))
    normal = np.cross(tris[:, :, 1] - tris[:, :, 0], tris[:, :, 2] - tris[:, :, 0])
    inward = np.sum(normal * (tris.mean(axis=2) - centre), axis=-1) < 0
    tris[inward] = tris[inward][:, [0, 2, 1]]
    area = np.linalg.norm(normal, axis=-1)
    keep = (area > 0) & np.isfinite(tris).all(axis=(2, 3))
    position = tris[keep].reshape(-1, 3).astype(np.float32)
    face_id = np.repeat(np.broadcast_to(np.arange(F)[:, None], keep.shape)[keep], 3).astype(np.float32)
    finite = hull_world[np.isfinite(hull_world).all(axis=-1)]
    bounds = (
        (tuple(map(float, finite.min(axis=0))), tuple(map(float, finite.max(axis=0))))
        if finite.size
        else ((0.0,) * 3, (0.0,) * 3)
    )
    return position, face_id, bounds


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
    mesh_patches = patches.patch_mesh(mesh, matrix_world, lock_to_object_scale=lock_to_object_scale)
    # Faces with no area or no UV area are not displaced, as on the flat shell (which counts them).
    mesh_patches = patches.subset(mesh_patches, patches.nondegenerate_faces(mesh_patches))
    if model == "AUTO" and not needs_curved_model(mesh_patches):
        return None
    return build_curved_shell(
        mesh_patches, float(displacement_range[0]), float(displacement_range[1]), texels, field=field
    )


def needs_curved_model(mesh: PatchMesh) -> bool:
    """Whether any face's displaced surface differs from the per-triangle affine model."""
    return bool(mesh.face_count) and not bool(patches.affine_faces(mesh).all())


def is_closed(shell: CurvedShell) -> bool:
    """Whether every face edge has a neighbour (no open edge bits in the face data)."""
    F = shell.face_count
    return bool(F) and not shell.face_data.reshape(-1, FACE_TEXELS, 4)[:F, 8, 2].any()


def floor_triangles(shell: CurvedShell) -> np.ndarray:
    """(triangles,) bool: which of the drawn polytope triangles (``shell.position``) lie on their polytope's
    floor (hull corners 4-7, not also its top corners 0-3 as on a polytope of no height).  Only a ray from
    under every sheet enters a polytope there: on a closed mesh seen from outside its shell that ray has met
    the surface already (render/passes.py leaves them out there).  Read from the drawn arrays, so it holds
    for any builder that keeps their format."""
    tri = shell.position.reshape(-1, 3, 3).astype(np.float64)
    if tri.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    face = np.rint(shell.face_id.reshape(-1, 3)[:, 0]).astype(np.int64)
    M = shell.patches.to_world
    world = shell.hull @ M[:3, :3].T + M[:3, 3]  # (F, 8, 3)
    lo, hi = (np.asarray(b, dtype=np.float64) for b in shell.bounds)
    tol = 1e-5 * max(float(np.linalg.norm(hi - lo)), 1e-30)  # float32 positions: ~1e-7 of the extent

    def on(corners: np.ndarray) -> np.ndarray:
        nearest = np.full(tri.shape[:2], np.inf)  # (T, 3): each vertex's distance to the nearest corner
        for c in range(corners.shape[1]):
            dist = np.linalg.norm(tri - corners[face, c][:, None, :], axis=-1)
            nearest = np.minimum(nearest, np.nan_to_num(dist, nan=np.inf))
        return (nearest <= tol).all(axis=1)

    return on(world[:, 4:8]) & ~on(world[:, 0:4])


__all__ = [
    "CurvedShell",
    "FACE_TEXELS",
    "FACES_PER_ROW",
    "MAX_CHORDS",
    "QUAD",
    "build_curved_shell",
    "chord_constants",
    "curved_shell_for",
    "edge_neighbours",
    "floor_triangles",
    "is_closed",
    "moved",
    "needs_curved_model",
]
