# SPDX-License-Identifier: GPL-3.0-or-later
"""Shell geometry and per-triangle texture-space maps, from plain mesh arrays.

Every base triangle gets an affine map between world space and texture space
(u, v, z) (see ``heightfield.py``):

    world = C + A @ (u, v, z)
    A = [M3 @ dP/du,  M3 @ dP/dv,  n_disp * (d_hi - d_lo)]

where dP/du, dP/dv come from the triangle's positions and UVs (so mirrored
UVs and flipped handedness are exact, not a convention), M3 is the object's
linear part and ``n_disp`` is the object-space unit face normal pushed through
M3 (displacement in object space, as Blender's Displace modifier and the
Displacement node's default Object space do) or the unit world normal when
the depth is not locked to the object's scale.  On a flat patch this map is
exact; on a curved mesh every pixel marches the height field over the plane
of the triangle its ray entered (the usual per-pixel assumption, stated in the
README).

The shell drawn to start each ray is the base mesh pushed to the top of the
displacement range along the corner normals (continuous across triangles), plus
walls along boundary edges so grazing rays that enter from the side are not
lost.  Triangles with no area or no UV area are dropped and counted.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import threading
from dataclasses import dataclass

import numpy as np

from . import grouping


@dataclass(frozen=True)
class MeshArrays:
    """What the shell needs from a mesh: loops (corners), not vertices, because UVs are per corner."""

    positions: np.ndarray  # (V, 3) object space
    loop_vertex: np.ndarray  # (L,) vertex index of each corner
    loop_uv: np.ndarray  # (L, 2)
    loop_normal: np.ndarray  # (L, 3) object-space corner normals (smooth or flat as the mesh says)
    tri_loops: np.ndarray  # (T, 3) corner indices of each triangle
    # The polygons the triangles come from (Blender's faces: quads stay quads for the curved model,
    # core/patches.py); None when only triangles are known, which are then the faces.
    face_loop_start: np.ndarray | None = None  # (F,) first corner of each polygon
    face_loop_total: np.ndarray | None = None  # (F,) its number of corners
    # Blender's vertex normals (smooth, whatever the faces' shading): what Cycles' subdivision displaces along
    # (core/patches.py, tests/test_cycles_curved.py); None when unknown (the corner normals are used).
    vertex_normal: np.ndarray | None = None  # (V, 3) object space


@dataclass(frozen=True)
class Shell:
    # Per emitted vertex (triangle list, flat per-triangle data repeated on each corner).
    position: np.ndarray  # (n, 3) float32 world
    tex_from_world: np.ndarray  # (n, 3, 4) float32 rows of the world -> texture map
    world_from_tex: np.ndarray  # (n, 3, 4) float32 rows of the texture -> world map
    tri_id: np.ndarray  # (n,) float32 global *map* id, id_offset + index into map_* (exact in float to 2^24)
    floor: np.ndarray  # (n,) float32: 1 on the shell's floor (drawn for cameras inside the shell), else 0
    # Per base triangle (the ground truth tessellates these, in this order).
    tri_tex_from_world: np.ndarray  # (T', 3, 4) float64
    tri_world_from_tex: np.ndarray  # (T', 3, 4) float64
    tri_source: np.ndarray  # (T',) index into the input triangles
    tri_map: np.ndarray  # (T',) index of each triangle's map in map_*
    # Per texture-space map: triangles with the same affine map (coplanar, one continuous UV
    # mapping) share one, so the interval grid's blocks do not split along their edges.
    map_tex_from_world: np.ndarray  # (M, 3, 4) float64
    map_world_from_tex: np.ndarray  # (M, 3, 4) float64
    uv_domain: tuple[float, float, float, float]  # UV bounding box of the triangles kept
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]]  # world AABB of the shell
    has_boundary: bool
    dropped_triangles: int
    id_offset: int
    vertex_owner: (
        np.ndarray
    )  # (n,) int32: the kept triangle (index into tri_*) each emitted vertex belongs to

    @property
    def triangle_count(self) -> int:
        return int(self.tri_source.shape[0])

    @property
    def map_count(self) -> int:
        """Ids this shell uses: the next surface's id_offset is this one's plus this."""
        return int(self.map_tex_from_world.shape[0])


def build_shell(
    mesh: MeshArrays,
    matrix_world: np.ndarray,
    displacement_range: tuple[float, float],
    *,
    lock_to_object_scale: bool = True,
    id_offset: int = 0,
    min_thickness: float = 1e-6,
) -> Shell:
    """Build the shell and per-triangle maps of one mesh under one world matrix."""
    M = np.asarray(matrix_world, dtype=np.float64).reshape(4, 4)
    M3 = M[:3, :3]
    positions = np.asarray(mesh.positions, dtype=np.float64)
    tri_loops = np.asarray(mesh.tri_loops, dtype=np.int64).reshape(-1, 3)
    loop_vertex = np.asarray(mesh.loop_vertex, dtype=np.int64)
    uv = np.asarray(mesh.loop_uv, dtype=np.float64)
    loop_normal = np.asarray(mesh.loop_normal, dtype=np.float64)
    d_lo, d_hi = float(displacement_range[0]), float(displacement_range[1])
    scale_ref = max(float(np.abs(positions).max()) if positions.size else 1.0, 1e-12)
    tri_verts = loop_vertex[tri_loops]  # (T, 3)
    kept = _kept_triangles(positions[tri_verts], uv[tri_loops], scale_ref)
    src, p, t_uv = kept.src, kept.p, kept.t_uv
    T = src.shape[0]
    if lock_to_object_scale:
        n_disp = kept.n_face @ M3.T
    else:
        n_world = np.cross(kept.e1 @ M3.T, kept.e2 @ M3.T)
        n_disp = n_world / np.linalg.norm(n_world, axis=1, keepdims=True)
    # The z axis of texture space must point to the outside of the surface in world space,
    # whatever the sign of det(M3): n_disp is M3 applied to the outward normal, so it does.
    thickness = max(d_hi - d_lo, min_thickness * max(1.0, scale_ref))
    world_from_tex, tex_from_world = _texture_maps(kept, M, n_disp, thickness, d_lo)

    # Cap corners: base corner pushed along its corner normal to d_hi (object space when locked).
    cn = loop_normal[tri_loops[src]]  # (T, 3, 3)
    cn_len = np.linalg.norm(cn, axis=2, keepdims=True)
    cn = np.where(cn_len > 1e-12, cn / np.maximum(cn_len, 1e-30), kept.n_face[:, None, :])
    flip_winding = np.linalg.det(M3) < 0
    cap, floor = _cap_and_floor(p, cn, M, (d_lo, d_hi), lock_to_object_scale, flip_winding)
    boundary, walls, wall_tri = _boundary_walls(
        p, cn, n_disp, tri_verts[src], positions.shape[0], M, (d_lo, d_hi), lock_to_object_scale, flip_winding
    )

    all_tris = np.concatenate([cap, floor] + walls, axis=0)
    owner = np.concatenate([np.arange(T), np.arange(T)] + wall_tri)
    is_floor = np.concatenate([np.zeros(T), np.ones(T)] + [np.zeros(w.shape[0]) for w in wall_tri])
    position = all_tris.reshape(-1, 3).astype(np.float32)
    per_vertex_owner = np.repeat(owner, 3)
    tri_map, map_rows = _group_maps(world_from_tex)
    uv_kept = t_uv.reshape(-1, 2)
    domain = (
        (
            float(uv_kept[:, 0].min()),
            float(uv_kept[:, 1].min()),
            float(uv_kept[:, 0].max()),
            float(uv_kept[:, 1].max()),
        )
        if T
        else (0.0, 0.0, 0.0, 0.0)
    )
    return Shell(
        position=position,
        tex_from_world=tex_from_world.astype(np.float32)[per_vertex_owner],
        world_from_tex=world_from_tex.astype(np.float32)[per_vertex_owner],
        tri_id=(tri_map + id_offset).astype(np.float32)[per_vertex_owner],
        floor=np.repeat(is_floor, 3).astype(np.float32),
        tri_tex_from_world=tex_from_world,
        tri_world_from_tex=world_from_tex,
        tri_source=src,
        tri_map=tri_map,
        map_tex_from_world=tex_from_world[map_rows],
        map_world_from_tex=world_from_tex[map_rows],
        uv_domain=domain,
        bounds=_bounds(position) if position.size else ((0.0,) * 3, (0.0,) * 3),
        has_boundary=bool(boundary.any()),
        dropped_triangles=int(tri_loops.shape[0] - T),
        id_offset=id_offset,
        vertex_owner=per_vertex_owner.astype(np.int32),
    )


@dataclass(frozen=True)
class _KeptTriangles:
    """The triangles a shell keeps (area and UV area above rounding, finite) and their object-space
    geometry: source indices, corners, corner UVs, edges, UV edges and determinant, unit face normal."""

    src: np.ndarray
    p: np.ndarray
    t_uv: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    du1: np.ndarray
    dv1: np.ndarray
    du2: np.ndarray
    dv2: np.ndarray
    uv_det: np.ndarray
    n_face: np.ndarray


def _kept_triangles(p: np.ndarray, t_uv: np.ndarray, scale_ref: float) -> _KeptTriangles:
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    face_cross = np.cross(e1, e2)
    area2 = np.linalg.norm(face_cross, axis=1)
    du1, dv1 = t_uv[:, 1, 0] - t_uv[:, 0, 0], t_uv[:, 1, 1] - t_uv[:, 0, 1]
    du2, dv2 = t_uv[:, 2, 0] - t_uv[:, 0, 0], t_uv[:, 2, 1] - t_uv[:, 0, 1]
    uv_det = du1 * dv2 - du2 * dv1
    keep = (area2 > 1e-12 * scale_ref * scale_ref) & (np.abs(uv_det) > 1e-14) & np.isfinite(uv_det)
    keep &= np.isfinite(p).all(axis=(1, 2)) & np.isfinite(t_uv).all(axis=(1, 2))
    src = np.nonzero(keep)[0]
    return _KeptTriangles(
        src=src,
        p=p[src],
        t_uv=t_uv[src],
        e1=e1[src],
        e2=e2[src],
        du1=du1[src],
        dv1=dv1[src],
        du2=du2[src],
        dv2=dv2[src],
        uv_det=uv_det[src],
        n_face=face_cross[src] / area2[src, None],
    )


def _texture_maps(kept: _KeptTriangles, M: np.ndarray, n_disp: np.ndarray, thickness: float, d_lo: float):
    """(world_from_tex, tex_from_world), (T, 3, 4) each: each triangle's affine map between texture space
    (u, v, z) and world space."""
    M3 = M[:3, :3]
    e1, e2, t_uv = kept.e1, kept.e2, kept.t_uv
    # dP/du, dP/dv from [e1 e2] = [a b] [[du1 du2], [dv1 dv2]].
    inv = 1.0 / kept.uv_det
    a = (e1 * kept.dv2[:, None] - e2 * kept.dv1[:, None]) * inv[:, None]
    b = (e2 * kept.du1[:, None] - e1 * kept.du2[:, None]) * inv[:, None]
    A = np.empty((kept.src.shape[0], 3, 3))
    A[:, :, 0] = a @ M3.T
    A[:, :, 1] = b @ M3.T
    A[:, :, 2] = n_disp * thickness
    p0_world = kept.p[:, 0] @ M3.T + M[:3, 3]
    C = p0_world - A[:, :, 0] * t_uv[:, 0, 0:1] - A[:, :, 1] * t_uv[:, 0, 1:2] + n_disp * d_lo
    world_from_tex = np.concatenate([A, C[:, :, None]], axis=2)
    A_inv = _inverse3(A)
    tex_from_world = np.concatenate([A_inv, -(A_inv @ C[:, :, None])], axis=2)
    return world_from_tex, tex_from_world


def _cap_and_floor(p, cn, M, d_range, lock_to_object_scale: bool, flip_winding: bool):
    """The cap (corners pushed along their corner normals to d_hi) and the floor (the same at d_lo), both
    wound to face outwards.  Rays normally start on the cap; where the camera (or the near plane) is inside
    the shell there is no cap in front of it, and the floor is what starts them (the shader drops floor
    fragments otherwise)."""
    M3 = M[:3, :3]
    d_lo, d_hi = d_range
    if lock_to_object_scale:
        cap = (p + cn * d_hi) @ M3.T + M[:3, 3]
        floor = (p + cn * d_lo) @ M3.T + M[:3, 3]
    else:
        cn_w = cn @ np.linalg.inv(M3)  # normals transform with the inverse transpose
        cn_w /= np.linalg.norm(cn_w, axis=2, keepdims=True)
        cap = p @ M3.T + M[:3, 3] + cn_w * d_hi
        floor = p @ M3.T + M[:3, 3] + cn_w * d_lo
    tri_order = [0, 2, 1] if flip_winding else [0, 1, 2]
    return cap[:, tri_order], floor[:, tri_order]


def _boundary_walls(p, cn, n_disp, tv, vertex_count: int, M, d_range, lock_to_object_scale, flip_winding):
    """(boundary edge mask, wall triangles, their owning triangles): walls on boundary edges (edges used by
    a single kept triangle, by vertex index)."""
    M3 = M[:3, :3]
    d_lo, d_hi = d_range
    T = tv.shape[0]
    edges = np.stack([tv[:, [0, 1]], tv[:, [1, 2]], tv[:, [2, 0]]], axis=1).reshape(-1, 2)
    vertex_count = max(int(vertex_count), 1)
    edge_ids = grouping.value_groups(edges.min(axis=1) * vertex_count + edges.max(axis=1))
    boundary = np.bincount(edge_ids)[edge_ids] == 1
    walls = []
    wall_tri = []
    if boundary.any():
        edge_tri = np.repeat(np.arange(T), 3)[boundary]
        local = np.tile(np.array([[0, 1], [1, 2], [2, 0]]), (T, 1))[boundary]
        base_world = p @ M3.T + M[:3, 3]  # (T, 3, 3)
        wn = n_disp
        pb = base_world[edge_tri, local[:, 0]] + wn[edge_tri] * d_lo
        qb = base_world[edge_tri, local[:, 1]] + wn[edge_tri] * d_lo
        top = (p[edge_tri, local[:, 0]] + cn[edge_tri, local[:, 0]] * d_hi) @ M3.T + M[:3, 3]
        top_q = (p[edge_tri, local[:, 1]] + cn[edge_tri, local[:, 1]] * d_hi) @ M3.T + M[:3, 3]
        if not lock_to_object_scale:
            pw, qw = base_world[edge_tri, local[:, 0]], base_world[edge_tri, local[:, 1]]
            top, top_q = pw + wn[edge_tri] * d_hi, qw + wn[edge_tri] * d_hi
        quad = np.stack([pb, qb, top_q, pb, top_q, top], axis=1)  # outward for CCW base winding
        if flip_winding:
            quad = quad[:, [0, 2, 1, 3, 5, 4]]
        walls.append(quad.reshape(-1, 2, 3, 3).reshape(-1, 3, 3))
        wall_tri.append(np.repeat(edge_tri, 2))
    return boundary, walls, wall_tri


def moved(
    shell: Shell,
    matrix_from: np.ndarray,
    matrix_to: np.ndarray,
    *,
    lock_to_object_scale: bool,
    id_offset: int,
) -> Shell | None:
    """``shell`` (built under ``matrix_from``) under ``matrix_to`` and another id range, without rebuilding:
    with the displacement locked to the object's scale every part of the build is affine in the object
    matrix (positions, the maps' columns, the walls), so the shell moves with ``matrix_to @ matrix_from^-1``.
    None where only a build gives it: world-space displacement (unit world normals), or a matrix that
    mirrors where the other did not (the winding flips).  Always move from a shell that was built, not
    from a moved one: float32 positions would drift move after move."""
    M0 = np.asarray(matrix_from, dtype=np.float64).reshape(4, 4)
    M1 = np.asarray(matrix_to, dtype=np.float64).reshape(4, 4)
    same_place = np.array_equal(M0, M1)
    if not lock_to_object_scale and not same_place:
        return None
    if np.linalg.det(M0[:3, :3]) * np.linalg.det(M1[:3, :3]) <= 0:
        return None
    if same_place and id_offset == shell.id_offset:
        return shell
    owner = shell.vertex_owner
    if same_place:
        world_from_tex, tex_from_world = shell.tri_world_from_tex, shell.tri_tex_from_world
        map_world, map_tex, position = shell.map_world_from_tex, shell.map_tex_from_world, shell.position
        bounds = shell.bounds
    else:
        delta = M1 @ np.linalg.inv(M0)
        inverse = np.linalg.inv(delta)

        # One matrix product each over every triangle's rows (a stacked (3, 3) @ (T, 3, 4) is a loop).
        def world_side(rows: np.ndarray) -> np.ndarray:  # delta o (world <- tex)
            count = rows.shape[0]
            out = (delta[:3, :3] @ rows.transpose(1, 0, 2).reshape(3, -1)).reshape(3, count, 4)
            out = np.ascontiguousarray(out.transpose(1, 0, 2))
            out[:, :, 3] += delta[:3, 3]
            return out

        def tex_side(rows: np.ndarray) -> np.ndarray:  # (tex <- world) o delta^-1
            out = (rows[:, :, :3].reshape(-1, 3) @ inverse[:3, :]).reshape(rows.shape)
            out[:, :, 3] += rows[:, :, 3]
            return out

        world_from_tex, tex_from_world = (
            world_side(shell.tri_world_from_tex),
            tex_side(shell.tri_tex_from_world),
        )
        map_world, map_tex = world_side(shell.map_world_from_tex), tex_side(shell.map_tex_from_world)
        position = (shell.position @ delta[:3, :3].T + delta[:3, 3]).astype(np.float32)
        bounds = _bounds(position) if position.size else shell.bounds
    return dataclasses.replace(
        shell,
        position=position,
        tex_from_world=tex_from_world.astype(np.float32)[owner],
        world_from_tex=world_from_tex.astype(np.float32)[owner],
        tri_id=(shell.tri_map + id_offset).astype(np.float32)[owner],
        tri_tex_from_world=tex_from_world,
        tri_world_from_tex=world_from_tex,
        map_tex_from_world=map_tex,
        map_world_from_tex=map_world,
        bounds=bounds,
        id_offset=id_offset,
    )


class ShellCache:
    """Faceted shells by what they are built from, each built once and moved (``moved``) for every object
    on the same mesh content (linked duplicates) and every move of one: the key is the mesh content's hash
    (the caller's, core/curved_shell.mesh_key), the displacement range and the lock; in world space (no
    lock) the matrix is part of it.  ``shell_for`` answers (shell, key of its content): a moved shell's key
    is the build's content hash with the placement, not a hash of its arrays.  Thread-safe: builds run
    outside the lock (two threads building one key both build; the later is kept)."""

    def __init__(self, kept: int = 16) -> None:
        self.kept = kept
        self._table: collections.OrderedDict[tuple, tuple[Shell, np.ndarray, str]] = collections.OrderedDict()
        self._lock = threading.Lock()
        self.builds = 0
        self.moves = 0

    def shell_for(
        self,
        mesh: MeshArrays,
        mesh_key: str,
        matrix_world: np.ndarray,
        displacement_range: tuple[float, float],
        *,
        lock_to_object_scale: bool,
        id_offset: int,
        content_key,
    ) -> tuple[Shell, str]:
        """(the shell, its content key); ``content_key(shell)`` hashes a new build (records.shell_key)."""
        M = np.asarray(matrix_world, dtype=np.float64).reshape(4, 4)
        key = (
            mesh_key,
            tuple(map(float, displacement_range)),
            bool(lock_to_object_scale),
            None if lock_to_object_scale else M.tobytes(),
        )
        with self._lock:
            known = self._table.get(key)
            if known is not None:
                self._table.move_to_end(key)
        if known is not None:
            built, built_matrix, built_key = known
            shell = moved(
                built, built_matrix, M, lock_to_object_scale=lock_to_object_scale, id_offset=id_offset
            )
            if shell is not None:
                self.moves += shell is not built
                if shell is built:
                    return shell, built_key
                placement = hashlib.blake2b(M.tobytes() + str(id_offset).encode(), digest_size=8).hexdigest()
                return shell, f"{built_key}@{placement}"
        shell = build_shell(
            mesh, M, displacement_range, lock_to_object_scale=lock_to_object_scale, id_offset=id_offset
        )
        shell_key = content_key(shell)
        with self._lock:
            self.builds += 1
            self._table[key] = (shell, M, shell_key)
            self._table.move_to_end(key)
            while len(self._table) > self.kept:
                self._table.popitem(last=False)
        return shell, shell_key

    def clear(self) -> None:
        with self._lock:
            self._table.clear()


def _bounds(position: np.ndarray) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The AABB of (n, 3) points, a column at a time (a reduction over axis 0 of a 3-wide array runs
    twenty times slower)."""
    columns = [position[:, c] for c in range(3)]
    return tuple(float(c.min()) for c in columns), tuple(float(c.max()) for c in columns)


def _inverse3(a: np.ndarray) -> np.ndarray:
    """(T, 3, 3) inverses written out (adjugate over determinant): 5x faster than a LAPACK call per
    matrix, the same to float64 round-off; the shell's maps are never singular (degenerate triangles are
    dropped and the depth axis has at least min_thickness)."""
    c0, c1, c2 = a[:, :, 0], a[:, :, 1], a[:, :, 2]
    rows = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=1)
    det = np.einsum("ij,ij->i", c0, rows[:, 0])
    return rows / det[:, None, None]


def _group_maps(world_from_tex: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(map index of each triangle, one representative triangle per map): triangles whose affine
    maps agree to 1e-7 of the maps' scale share one; maps are numbered in the order of their first
    triangle."""
    if world_from_tex.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    flat = world_from_tex.reshape(world_from_tex.shape[0], -1)
    tol = 1e-7 * max(float(np.abs(flat).max()), 1e-30)
    keys = np.rint(flat / tol).astype(np.int64)
    return grouping.first_occurrence_order(grouping.row_groups(keys))


def grid_mesh(
    nu: int,
    nv: int,
    size: tuple[float, float] = (2.0, 2.0),
    uv_scale: tuple[float, float] = (1.0, 1.0),
    height_fn=None,
) -> MeshArrays:
    """A flat (or height_fn-bent) grid in the XY plane, normal +Z, UV [0, uv_scale]; for tests and demo scenes."""
    xs = np.linspace(-size[0] / 2, size[0] / 2, nu + 1)
    ys = np.linspace(-size[1] / 2, size[1] / 2, nv + 1)
    gx, gy = np.meshgrid(xs, ys)
    gz = np.zeros_like(gx) if height_fn is None else height_fn(gx, gy)
    positions = np.stack([gx, gy, gz], axis=-1).reshape(-1, 3)
    uu, vv = np.meshgrid(np.linspace(0, uv_scale[0], nu + 1), np.linspace(0, uv_scale[1], nv + 1))
    vert_uv = np.stack([uu, vv], axis=-1).reshape(-1, 2)
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nv + 1, nu + 1)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    normals = np.tile([0.0, 0.0, 1.0], (positions.shape[0], 1))
    if height_fn is not None:
        # Smooth normals from the triangles, as Blender's smooth shading would give.
        fn = np.cross(
            positions[tris[:, 1]] - positions[tris[:, 0]], positions[tris[:, 2]] - positions[tris[:, 0]]
        )
        normals = np.zeros_like(positions)
        for k in range(3):
            np.add.at(normals, tris[:, k], fn)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    loops = tris.reshape(-1)
    return MeshArrays(
        positions=positions,
        loop_vertex=loops,
        loop_uv=vert_uv[loops],
        loop_normal=normals[loops],
        tri_loops=np.arange(loops.shape[0]).reshape(-1, 3),
    )
