# SPDX-License-Identifier: GPL-3.0-or-later
"""The ground-truth geometry: every face diced as its patch and displaced (no Blender).

This is what Cycles renders for a Subdivision Surface modifier (Simple) and
true displacement, and what ``core/patches.py`` defines, built in numpy:

* every face is diced as **its own patch** (``patches.patch_mesh``): a
  triangle as a barycentric grid of ``level`` segments per edge
  (``level**2`` micro-triangles), a quad as an ``level`` x ``level`` grid over
  its bilinear (s, t) square (never two triangles), an n-gon as the n quads
  around its centroid that patches.py splits it into, each diced at
  ``level / 2`` so that their outer edges (half an edge of the n-gon each)
  have the same vertices as the neighbouring face's full edge (no cracks);
  ``level`` is even when a surface has n-gons;
* positions, UVs and corner normals are interpolated as the patch
  interpolates them (``patches.evaluate``: the normal is normalised after
  interpolation, as Cycles' LinearQuadPatch::eval does), in displacement
  space (object space when locked to the object's scale);
* each vertex moves along that unit normal by ``(raw(u, v) - midlevel) *
  scale`` with ``raw`` the height image sampled bilinearly at the vertex's
  UV, texel centres at (i + 0.5) / W, as ``core.heightfield.sample_bilinear``
  does; then the patch mesh's ``to_world`` takes it to world space;
* the shading normal is the area-weighted average of the micro-faces around
  a vertex (smooth shading), shared across patch seams.

Cells of a quad grid are split along the (i, j)-(i+1, j+1) diagonal, as
Cycles' QuadDice::add_grid splits them.  A single level per surface keeps
neighbouring faces' shared edges identical (positions and normals along an
edge depend on its two corners only), so the mesh has no cracks.  Building
it here rather than through the modifiers keeps the user's data out of it
entirely (no temporary objects) and gives exactly the sampler the per-pixel
methods use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from . import grouping, patches
from .heightfield import HeightField, sample_bilinear
from .shell import MeshArrays

BYTES_PER_TRIANGLE = (
    40  # ~0.5 vertex (40 B of attributes) + 3 indices (12 B) + build temporaries, per micro-triangle
)


class TooManyTriangles(ValueError):
    """The mesh needed for the chosen texel density would not fit; the message says how to override."""


@dataclass(frozen=True)
class DisplacedMesh:
    position: np.ndarray  # (V, 3) float32 world
    normal: np.ndarray  # (V, 3) float32 world shading normal
    uvz: np.ndarray  # (V, 3) float32: u, v and texture-space height z in [0, 1]
    tri_id: np.ndarray  # (V,) float32 global id of the shell triangle each vertex lies in (-1: none)
    indices: np.ndarray  # (F, 3) int32
    level: int
    face: np.ndarray | None = None  # (V,) int32 patch (patches.PatchMesh face) each vertex was diced from

    @property
    def triangle_count(self) -> int:
        return int(self.indices.shape[0])


def _grid_pattern(level: int):
    """(s, t) of a regular triangle grid and its micro-triangles (shared by every triangle patch).

    Barycentric weights are (1 - s - t, s, t) on corners 0, 1, 2; micro-triangles keep the corners' winding.
    Vertices row by row (t = j / n, then s = i / n for i + j <= n); triangles in the same order, each grid
    position's upward triangle followed by its downward one where there is one.
    """
    n = level
    j = np.repeat(np.arange(n + 1), n + 1 - np.arange(n + 1))
    row_start = j * (n + 1) - j * (j - 1) // 2  # vertices in the rows below row j
    i = np.arange(j.size) - row_start
    st = np.stack([i, j], axis=1).astype(np.float64) / n
    # Grid positions (i, j) with i + j < n, in the vertices' order; index(i, j) = row_start(j) + i.
    pos = i + j < n
    i, j, below = i[pos], j[pos], row_start[pos]
    above = below + (n + 1 - j)  # row j + 1's start
    up = np.stack([below + i, below + i + 1, above + i], axis=1)
    down = np.stack([below + i + 1, above + i + 1, above + i], axis=1)
    tris = np.stack([up, down], axis=1)  # (P, 2, 3): up, then down
    keep = np.stack([np.ones(i.size, dtype=bool), i + j < n - 1], axis=1)
    return st, tris[keep].astype(np.int64)


def _quad_pattern(level: int):
    """(s, t) of an n x n grid over the unit square and its micro-triangles, each cell split along its
    (i, j)-(i+1, j+1) diagonal (Cycles' QuadDice::add_grid); corners 0..3 at (0,0), (1,0), (1,1), (0,1)."""
    n = level
    j, i = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    st = np.stack([i.ravel(), j.ravel()], axis=1).astype(np.float64) / n
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)  # [j, i]
    v00, v10, v11, v01 = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    tris = np.concatenate(
        [np.stack([v00, v10, v11], -1).reshape(-1, 3), np.stack([v00, v11, v01], -1).reshape(-1, 3)]
    )
    return st, tris


def ngon_parts(pm: patches.PatchMesh) -> np.ndarray:
    """(F,) True for the quads an n-gon was split into (several patches share its source face)."""
    if pm.face_count == 0:
        return np.zeros(0, dtype=bool)
    _, inverse, counts = np.unique(pm.source_face, return_inverse=True, return_counts=True)
    return counts[inverse.reshape(-1)] > 1


def patch_levels(pm: patches.PatchMesh, level: int) -> np.ndarray:
    """(F,) segments per edge of each patch: ``level``, half of it on the quads of an n-gon."""
    parts = ngon_parts(pm)
    return np.where(parts, max(int(level) // 2, 1), max(int(level), 1))


def texel_edge_lengths(
    pm: patches.PatchMesh, field_: HeightField, faces: np.ndarray | None = None
) -> np.ndarray:
    """Longest UV edge (a quad's split diagonal included) of each patch in height texels, counted double on an
    n-gon's quads (they are diced at half the level)."""
    sel = np.arange(pm.face_count) if faces is None else np.asarray(faces, dtype=np.int64)
    if sel.size == 0:
        return np.zeros(0)
    uv = pm.uv[sel] * np.array([field_.width, field_.height])
    edges = np.stack(
        [
            uv[:, 1] - uv[:, 0],
            uv[:, 2] - uv[:, 1],
            uv[:, 3] - uv[:, 2],
            uv[:, 0] - uv[:, 3],
            uv[:, 2] - uv[:, 0],
        ],
        axis=1,
    )
    longest = np.linalg.norm(edges, axis=2).max(axis=1)
    return np.where(ngon_parts(pm)[sel], 2.0 * longest, longest)


def visible_patches(
    pm: patches.PatchMesh, view_projection: np.ndarray, displacement_range: tuple[float, float]
) -> np.ndarray:
    """Indices of patches whose displaced volume may be in the view frustum (conservative: the bounding
    polytope of ``patches.face_planes``; a patch whose polytope cannot be built is kept)."""
    if pm.face_count == 0:
        return np.zeros(0, dtype=np.int64)
    lo, hi = displacement_range
    hull = patches.hull_vertices(patches.face_planes(pm, lo, hi), pm.kind)  # (F, 8, 3) displacement space
    M = np.asarray(pm.to_world, dtype=np.float64)
    world = hull @ M[:3, :3].T + M[:3, 3]
    clip = np.concatenate([world, np.ones(world.shape[:2] + (1,))], axis=2) @ np.asarray(view_projection).T
    w = clip[..., 3]
    outside = np.zeros(pm.face_count, dtype=bool)
    for axis in range(3):
        outside |= (clip[..., axis] > w).all(axis=1) | (clip[..., axis] < -w).all(axis=1)
    outside &= np.isfinite(world).all(axis=(1, 2))
    return np.nonzero(~outside)[0]


def choose_level(
    texel_edges: np.ndarray, *, texels_per_segment: float = 1.0, max_level: int = 512, even: bool = False
) -> int:
    """Segments per base edge so that micro-triangle edges are about `texels_per_segment` texels
    (rounded up to even when asked: surfaces with n-gons)."""
    if texel_edges.size == 0:
        return 2 if even else 1
    level = int(np.clip(np.ceil(float(texel_edges.max()) / texels_per_segment), 1, max_level))
    return level + (level % 2) if even else level


# UV corners within this many texels of a lattice value count as on it: float32 UVs of a face spanning a few
# thousand texels carry ~1e-4 texel of rounding, and a micro-vertex that far off a texel centre moves the diced
# surface by far less than any comparison resolves.
ALIGN_TOLERANCE_TEXELS = 1e-3
# Faces whose texel spans or corner offsets are not multiples of 1/16 texel are not aligned to the texels (a
# finer lattice would take more micro-triangles than the texel and pixel criteria ask).
MAX_ALIGN_DENOMINATOR = 16
# A texel-aligned level above this is no use (the budget would coarsen it anyway).
MAX_ALIGNED_STEP = 1 << 16


def texel_aligned_step(pm: patches.PatchMesh, field_: HeightField, faces: np.ndarray) -> int | None:
    """The smallest level whose every multiple dices each given patch so that every micro-triangle lies inside
    one bilinear cell of the height map (the square between four texel centres); None where no level does.

    The exact surface the methods search is bilinear between texel centres, with a kink along every line
    through them (a brick's wall is one texel-wide ramp). A micro-mesh whose vertices fall elsewhere cuts
    across those kinks and moves the walls by a fraction of a texel, which a grazing ray turns into errors of
    several texels; a mesh whose micro-triangles each sit inside one cell is the bilinear surface up to its
    saddle term (zero along a wall). That needs the patch's UV map to be affine and its micro-edges to be
    axis-aligned steps of one lattice spacing in texels (planes, grids, boxes unwrapped to the texel grid);
    curved unwraps never are. n-gons' parts are not considered (None).
    """
    sel = np.asarray(faces, dtype=np.int64)
    if sel.size == 0 or ngon_parts(pm)[sel].any():
        return None
    x = pm.uv[sel] * np.array([field_.width, field_.height]) - 0.5  # texel centres at integers
    tri = pm.kind[sel] == patches.TRIANGLE
    if (~tri).any() and (
        np.abs(x[~tri, 0] + x[~tri, 2] - x[~tri, 1] - x[~tri, 3]) > ALIGN_TOLERANCE_TEXELS
    ).any():
        return None  # a quad whose UVs are no parallelogram: its UV map is not affine
    # Micro-edge directions (times the level): a triangle's e1, e2, e2 - e1; a quad's e1, e2 and its split diagonal.
    e1 = x[:, 1] - x[:, 0]
    e2 = np.where(tri[:, None], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0])
    e3 = np.where(tri[:, None], e2 - e1, e1 + e2)
    edges = np.abs(np.stack([e1, e2, e3], axis=1))  # (F, 3, 2)
    span = edges.max(axis=1)  # (F, 2): the one non-zero step per axis, in texels times the level
    if (span <= ALIGN_TOLERANCE_TEXELS).any():
        return None
    step_or_zero = (edges <= ALIGN_TOLERANCE_TEXELS) | (
        np.abs(edges - span[:, None, :]) <= ALIGN_TOLERANCE_TEXELS
    )
    if not step_or_zero.all():
        return None
    offset = x[:, 0] - np.floor(x[:, 0])  # the first corner's place in its cell
    step = 1
    rows = np.unique(np.round(np.concatenate([span, offset], axis=1), 6), axis=0)
    for row in rows:
        for axis in range(2):
            a = Fraction(float(row[axis])).limit_denominator(MAX_ALIGN_DENOMINATOR)
            f = Fraction(float(row[2 + axis])).limit_denominator(MAX_ALIGN_DENOMINATOR)
            if (
                abs(float(a) - row[axis]) > ALIGN_TOLERANCE_TEXELS
                or abs(float(f) - row[2 + axis]) > ALIGN_TOLERANCE_TEXELS
            ):
                return None
            # level n = m * a with m micro-edges per texel; m must be an integer with m * f an integer too
            p, q, s = a.numerator, a.denominator, f.denominator
            step = math.lcm(step, p * s // math.gcd(q, s))
            if step > MAX_ALIGNED_STEP:
                return None
    return step


def round_up_to(level: int, step: int | None) -> int:
    """The smallest multiple of ``step`` at or above ``level`` (``level`` itself without a step)."""
    return level if not step else -(-int(level) // step) * step


# Cycles' adaptive subdivision dices to micro-edges of at most this many pixels on screen (its default,
# Subdivision Surface > Adaptive > Pixel Size); the ground truth asks the same, and at most a texel.
MAX_PIXELS_PER_SEGMENT = 0.5


def pixel_edge_lengths(
    pm: patches.PatchMesh, view_projection: np.ndarray, size: tuple[int, int], faces: np.ndarray
) -> np.ndarray:
    """Longest base edge (a quad's split diagonal included) of each patch on screen, in pixels, as Cycles
    measures its dicing (on the undisplaced surface): each edge clipped to the camera's near side, and no
    longer than the screen's diagonal (what lies off screen needs no finer dicing than what shows)."""
    sel = np.asarray(faces, dtype=np.int64)
    if sel.size == 0:
        return np.zeros(0)
    M = np.asarray(pm.to_world, dtype=np.float64)
    world = pm.position[sel] @ M[:3, :3].T + M[:3, 3]  # (F, 4, 3); a triangle repeats its last corner
    clip = np.concatenate([world, np.ones(world.shape[:2] + (1,))], axis=2) @ np.asarray(view_projection).T
    width, height = size
    pairs = ((0, 1), (1, 2), (2, 3), (3, 0), (0, 2))
    longest = np.zeros(sel.size)
    w_min = 1e-6
    for a, b in pairs:
        ca, cb = clip[:, a], clip[:, b]
        wa, wb = ca[:, 3], cb[:, 3]
        # Clip the segment to w >= w_min (in front of the camera).
        ta = np.where(wa < w_min, (w_min - wa) / np.where(wb != wa, wb - wa, 1.0), 0.0)
        tb = np.where(wb < w_min, (w_min - wa) / np.where(wb != wa, wb - wa, 1.0), 1.0)
        both_behind = (wa < w_min) & (wb < w_min)
        pa = ca + np.clip(ta, 0, 1)[:, None] * (cb - ca)
        pb = ca + np.clip(tb, 0, 1)[:, None] * (cb - ca)
        xa = pa[:, :2] / pa[:, 3:4] * 0.5 * np.array([width, height])
        xb = pb[:, :2] / pb[:, 3:4] * 0.5 * np.array([width, height])
        length = np.where(both_behind, 0.0, np.linalg.norm(xb - xa, axis=1))
        longest = np.maximum(longest, np.nan_to_num(length))
    longest = np.minimum(longest, float(np.hypot(width, height)))
    return np.where(
        ngon_parts(pm)[sel], 2.0 * longest, longest
    )  # an n-gon's quads are diced at half the level


def budget_levels(
    texel_levels: list[int],
    pixel_levels: list[int],
    count,
    max_triangles: int,
    *,
    even: list[bool],
    steps: list[int | None] | None = None,
) -> list[int]:
    """One level per surface within ``max_triangles`` (``count(i, level)``: surface i's triangles at a level).

    The texel criterion first: when every surface's texel level fits, the pixel criterion is met as far as
    the rest of the budget allows (each surface's level between its texel level and its pixel level, all
    scaled by one factor); when even the texel levels do not fit, they are scaled down by one factor.
    A surface with a texel-aligned step (``steps[i]``, texel_aligned_step) takes only multiples of it, as far
    as its first multiple fits (the levels given are expected rounded up to it).
    """
    steps = steps or [None] * len(texel_levels)

    def scaled(levels: list[int], floor: list[int], f: float) -> list[int]:
        out = []
        for i, (lvl, lo) in enumerate(zip(levels, floor)):
            v = max(int(lvl * f), lo, 1)
            if steps[i] and v >= steps[i]:
                v = max(v // steps[i] * steps[i], lo)
            out.append(v + (v % 2) if even[i] else v)
        return out

    def total(levels: list[int]) -> int:
        return sum(count(i, lvl) for i, lvl in enumerate(levels))

    wanted = [max(t, p) for t, p in zip(texel_levels, pixel_levels)]
    if total(wanted) <= max_triangles:
        return wanted
    floor, target = (
        (texel_levels, wanted) if total(texel_levels) <= max_triangles else ([1] * len(wanted), texel_levels)
    )
    lo, hi = 0.0, 1.0
    for _ in range(40):  # bisection on the common factor
        mid = 0.5 * (lo + hi)
        if total(scaled(target, floor, mid)) <= max_triangles:
            lo = mid
        else:
            hi = mid
    return scaled(target, floor, lo)


# A surface whose lattice takes more than this many times the triangles its criteria ask is diced as asked
# instead (its micro-edges are then within the texel and pixel criteria; the budget serves the others).
MAX_ALIGNMENT_COST = 2.0


def budget_alignment(
    texel_levels: list[int],
    pixel_levels: list[int],
    steps: list[int | None],
    count,
    max_triangles: int,
) -> list[int | None]:
    """Which surfaces to dice on their texel lattice (the step of each, None for the others).

    Aligned, a surface is the exact bilinear surface but for its saddle terms (none along a brick's wall), so
    it is worth more triangles than the two criteria ask. Each surface that can be (``steps[i]``,
    texel_aligned_step) is, in order of the triangles its first multiple at or above its texel level takes
    against those both criteria ask (the cheapest first), as long as every surface's texel level (an aligned
    one's rounded up to its step) still fits ``max_triangles``; the first that does not fit ends the list
    (the rest cost more for the same gain), and so does the first whose lattice costs more than
    MAX_ALIGNMENT_COST times what is asked.
    """
    wanted = [max(t, p) for t, p in zip(texel_levels, pixel_levels)]

    def cost(i: int) -> float:
        return count(i, round_up_to(texel_levels[i], steps[i])) / max(count(i, wanted[i]), 1)

    chosen: list[int | None] = [None] * len(steps)
    for i in sorted((i for i, step in enumerate(steps) if step), key=cost):
        trial = list(chosen)
        trial[i] = steps[i]
        fits = sum(count(k, round_up_to(t, trial[k])) for k, t in enumerate(texel_levels)) <= max_triangles
        if cost(i) > MAX_ALIGNMENT_COST or not fits:
            break
        chosen = trial
    return chosen


def triangle_count(pm: patches.PatchMesh, faces: np.ndarray, level: int) -> int:
    """Micro-triangles of the given patches at ``level``: n^2 per triangle, 2 n^2 per quad."""
    faces = np.asarray(faces, dtype=np.int64)
    n = patch_levels(pm, level)[faces].astype(np.int64)
    per = np.where(pm.kind[faces] == patches.QUAD, 2 * n * n, n * n)
    return int(per.sum())


def check_budget(triangles: int, max_triangles: int) -> None:
    if triangles > max_triangles:
        raise TooManyTriangles(
            f"the subdivided ground truth needs {triangles:,} triangles (about "
            f"{triangles * BYTES_PER_TRIANGLE / 2**30:.1f} GiB), over the limit of {max_triangles:,}; "
            "lower the resolution of the height image, show less of the surface, or raise the limit "
            "with --max-triangles (the operator's Max Triangles)"
        )


def _patch_ids(
    pm: patches.PatchMesh,
    mesh: MeshArrays,
    kept_triangles: np.ndarray | None,
    faces: np.ndarray,
    st: np.ndarray,
) -> np.ndarray:
    """(len(faces), V) id of the loop triangle (its index among ``kept_triangles``, the shell's) each diced vertex
    lies in; -1 where its face has no kept triangle.  A quad's vertex gets the loop triangle on its side of the
    quad's split diagonal; an n-gon's vertices its first kept loop triangle."""
    tl = np.asarray(mesh.tri_loops, dtype=np.int64).reshape(-1, 3)
    T = tl.shape[0]
    kept_id = np.full(T, -1, dtype=np.int64)
    kept = np.arange(T) if kept_triangles is None else np.asarray(kept_triangles, dtype=np.int64)
    kept_id[kept] = np.arange(kept.shape[0])
    polygons = mesh.face_loop_start is not None and mesh.face_loop_total is not None
    if polygons:
        start = np.asarray(mesh.face_loop_start, dtype=np.int64)
        order = np.argsort(start, kind="stable")
        pos = np.searchsorted(start[order], tl[:, 0], side="right") - 1
        face_of_tri = order[np.clip(pos, 0, None)]
        F = start.shape[0]
    else:
        start = np.arange(T) * 3  # patches_from_triangles' consecutive loops
        face_of_tri = np.arange(T)
        F = T
    valid = np.nonzero(kept_id >= 0)[0]
    first = np.full(F, T, dtype=np.int64)
    last = np.full(F, -1, dtype=np.int64)
    np.minimum.at(first, face_of_tri[valid], valid)
    np.maximum.at(last, face_of_tri[valid], valid)
    src = pm.source_face[faces]
    f_first, f_last = first[src], last[src]
    has = f_last >= 0
    id_first = np.where(has, kept_id[np.where(has, f_first, 0)], -1)
    id_last = np.where(has, kept_id[np.where(has, f_last, 0)], -1)
    ids = np.repeat(id_first[:, None], st.shape[0], axis=1)
    # A quad split into two kept loop triangles: the first one's missing corner m says its side of the diagonal.
    quad = (pm.kind[faces] == patches.QUAD) & ~ngon_parts(pm)[faces] & has & (f_first != f_last) & polygons
    if quad.any():
        rows = np.nonzero(quad)[0]
        slots = tl[f_first[rows]] - start[src[rows]][:, None]  # corner slots 0..3 of the first loop triangle
        missing = 6 - slots.sum(axis=1)
        s, t = st[None, :, 0], st[None, :, 1]
        m = missing[:, None]
        inside = np.where(m == 3, t <= s, np.where(m == 1, t >= s, np.where(m == 0, s + t >= 1, s + t <= 1)))
        ids[rows] = np.where(inside, id_first[rows, None], id_last[rows, None])
    return ids


def kept_patches(pm: patches.PatchMesh, mesh: MeshArrays, kept_triangles: np.ndarray | None) -> np.ndarray:
    """(F,) True for patches whose face has a triangle the shell kept (the shell drops faces with no area
    or no UV area; the ground truth draws what the shell draws)."""
    if pm.face_count == 0:
        return np.zeros(0, dtype=bool)
    return (
        _patch_ids(pm, mesh, kept_triangles, np.arange(pm.face_count), np.array([[1 / 3, 1 / 3]]))[:, 0] >= 0
    )


def build(
    mesh: MeshArrays,
    matrix_world: np.ndarray,
    field_: HeightField,
    displacement_range: tuple[float, float],
    level: int,
    *,
    faces: np.ndarray | None = None,
    kept_triangles: np.ndarray | None = None,
    id_offset: int = 0,
    lock_to_object_scale: bool = True,
    pm: patches.PatchMesh | None = None,
    tri_map: np.ndarray | None = None,
    with_normals: bool = True,
) -> DisplacedMesh:
    """Dice patches `faces` (default all) of the mesh at `level` segments per edge and displace them.

    ``displacement_range`` is (d_lo, d_hi) of the field (HeightField.displacement_range), so a
    vertex at texture height z moves by d_lo + z (d_hi - d_lo) = (raw - midlevel) * scale.
    ``kept_triangles`` are the shell's triangles (indices into ``mesh.tri_loops``): each vertex carries the id
    (``id_offset`` + index among them) of the one it lies in; with ``tri_map`` (the shell's ``tri_map``: the
    texture-space map of each kept triangle) the id of that triangle's map instead, as the shell's ids are.
    ``with_normals=False`` leaves the normals zero (a chunk whose normals are welded once over every chunk).
    """
    if pm is None:
        pm = patches.patch_mesh(mesh, matrix_world, lock_to_object_scale=lock_to_object_scale)
    sel = np.arange(pm.face_count) if faces is None else np.asarray(faces, dtype=np.int64)
    levels = patch_levels(pm, level)[sel]
    d_lo, d_hi = displacement_range
    M = np.asarray(pm.to_world, dtype=np.float64)
    parts = []  # (world, uv, z, ids, faces) per (kind, level) group
    base = 0
    for kind in (patches.TRIANGLE, patches.QUAD):
        for n in np.unique(levels):
            group = sel[(pm.kind[sel] == kind) & (levels == n)]
            if group.size == 0:
                continue
            st, pattern = (_grid_pattern if kind == patches.TRIANGLE else _quad_pattern)(int(n))
            k = st.shape[0]
            face = np.repeat(group, k)
            s = np.tile(st[:, 0], group.size)
            t = np.tile(st[:, 1], group.size)
            pt = patches.evaluate(pm, face, s, t)
            z = sample_bilinear(field_, pt.uv[:, 0], pt.uv[:, 1])
            disp = d_lo + z * (d_hi - d_lo)
            world = (pt.position + pt.normal * disp[:, None]) @ M[:3, :3].T + M[:3, 3]
            ids = _patch_ids(pm, mesh, kept_triangles, group, st).reshape(-1)
            if tri_map is not None:
                ids = np.where(ids >= 0, np.asarray(tri_map, np.int64)[np.maximum(ids, 0)], -1)
            tris = (pattern[None, :, :] + (base + np.arange(group.size) * k)[:, None, None]).reshape(-1, 3)
            parts.append((world, pt.uv, z, ids, tris, face))
            base += group.size * k
    if not parts:
        empty = np.zeros((0, 3), np.float32)
        return DisplacedMesh(
            empty,
            empty,
            empty,
            np.zeros(0, np.float32),
            np.zeros((0, 3), np.int32),
            int(level),
            np.zeros(0, np.int32),
        )
    world = np.concatenate([p[0] for p in parts])
    uvs = np.concatenate([p[1] for p in parts])
    z = np.concatenate([p[2] for p in parts])
    ids = np.concatenate([p[3] for p in parts])
    faces_ = np.concatenate([p[4] for p in parts])
    patch_of_vertex = np.concatenate([p[5] for p in parts]).astype(np.int32)
    if np.linalg.det(M[:3, :3]) < 0:
        faces_ = np.ascontiguousarray(
            faces_[:, [0, 2, 1]]
        )  # keep the outside facing the camera under mirroring
    normals = _smooth_normals(world, faces_) if with_normals else np.zeros_like(world)
    return DisplacedMesh(
        position=world.astype(np.float32),
        normal=normals.astype(np.float32),
        uvz=np.concatenate([uvs, z[:, None]], axis=1).astype(np.float32),
        tri_id=np.where(ids >= 0, ids + id_offset, -1).astype(np.float32),
        indices=np.ascontiguousarray(
            faces_, dtype=np.int32
        ),  # GPUIndexBuf takes C order only; the mirror swap is not
        level=int(level),
        face=patch_of_vertex,
    )


def _smooth_normals(world: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, merged across vertices at the same place (base-triangle seams)."""
    fn = np.cross(world[faces[:, 1]] - world[faces[:, 0]], world[faces[:, 2]] - world[faces[:, 0]])
    # Weld by position: seams between base triangles duplicate vertices; a tolerance of
    # 1e-6 of the mesh size joins them without joining distinct vertices.
    extent = max(float(np.ptp(world, axis=0).max()) if world.size else 1.0, 1e-12)
    quant = np.rint(world / (extent * 1e-6)).astype(np.int64)
    weld = grouping.row_groups(quant)  # one sort of a 64-bit mix per row (np.unique sorts by every column)
    count = int(weld.max()) + 1 if weld.size else 0
    acc = np.zeros((count, 3))
    for corner in range(3):  # bincount: np.add.at is ~20x slower on millions of faces
        for axis in range(3):
            acc[:, axis] += np.bincount(weld[faces[:, corner]], weights=fn[:, axis], minlength=count)
    n = acc[weld]
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.maximum(length, 1e-30)
