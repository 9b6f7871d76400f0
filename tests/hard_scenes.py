# SPDX-License-Identifier: GPL-3.0-or-later
"""Hard scenes for the numerical-stability suite, generated in numpy (no files).

Each scene is a list of :class:`Surface` records, a small :class:`View` and the
flip settings it needs.  Resolutions are tiny (64x48) because llvmpipe is slow
and the exact reference is traced in numpy for every pixel.  The base plane is
``grid_mesh``'s 2x2 square in the XY plane (UV [0, 1]), unless the scene says
otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pixel_displacement.core import camera, height_maps, heightfield
from pixel_displacement.core import shell as shell_mod
from pixel_displacement.core.records import Surface, View
from pixel_displacement.core.shell import MeshArrays
from pixel_displacement.core.surfaces import build_surface

WIDTH, HEIGHT = 64, 48


@dataclass(frozen=True)
class HardScene:
    name: str
    surfaces: list[Surface]
    view: View
    flip_u: bool = False
    flip_v: bool = False
    note: str = ""
    tags: frozenset[str] = field(default_factory=frozenset)


def surface(
    name: str,
    mesh: MeshArrays,
    raw: np.ndarray,
    *,
    wrap: str = "REPEAT",
    scale: float = 0.1,
    midlevel: float = 0.5,
    matrix: np.ndarray | None = None,
    lock: bool = True,
) -> Surface:
    """A Surface as scene reading builds one (displacement (h - midlevel) * scale, in object space)."""
    field_ = heightfield.from_raw(raw, wrap, scale=scale)
    matrix = np.eye(4) if matrix is None else np.asarray(matrix, dtype=np.float64)
    built, problems = build_surface(
        name, mesh, matrix, field_, midlevel=midlevel, scale=scale, lock_to_object_scale=lock, model="FACETED"
    )
    assert built is not None, problems
    return built


def orbit_view(
    distance: float = 2.6,
    elevation: float = 35.0,
    azimuth: float = -70.0,
    *,
    target=(0.0, 0.0, 0.0),
    fov: float = 45.0,
    near: float = 0.05,
    far: float = 200.0,
    ortho: float | None = None,
    width: int = WIDTH,
    height: int = HEIGHT,
) -> View:
    eye = camera.orbit_eye(target, distance, elevation, azimuth)
    aspect = width / height
    proj = (
        camera.orthographic(ortho, aspect, near, far) if ortho else camera.perspective(fov, aspect, near, far)
    )
    return View(camera.look_at(eye, target), proj, width, height)


def eye_view(eye, target, *, fov: float = 60.0, near: float = 0.01, far: float = 100.0) -> View:
    return View(
        camera.look_at(eye, target), camera.perspective(fov, WIDTH / HEIGHT, near, far), WIDTH, HEIGHT
    )


# ---- Height maps ------------------------------------------------------------------------------------------


def rock(size: int = 64) -> np.ndarray:
    return height_maps.rock_noise(size)


def single_spikes(size: int = 64) -> np.ndarray:
    """Isolated single texels at exactly 1 on a floor at exactly 0."""
    h = np.zeros((size, size), dtype=np.float32)
    for i, j in ((5, 7), (20, 33), (40, 12), (50, 50), (31, 31), (0, 0), (size - 1, size - 1)):
        h[i, j] = 1.0
    return h


def step(size: int = 64) -> np.ndarray:
    h = np.zeros((size, size), dtype=np.float32)
    h[:, size // 2 :] = 1.0
    return h


def plateau_top(size: int = 64) -> np.ndarray:
    """Almost everything at the shell's top (z = 1), a few pits to the floor."""
    h = np.ones((size, size), dtype=np.float32)
    h[10:14, 10:14] = 0.0
    h[40, 20] = 0.0
    return h


def plateau_bottom(size: int = 64) -> np.ndarray:
    """Almost everything on the shell's floor (z = 0), a few blocks to the top."""
    h = np.zeros((size, size), dtype=np.float32)
    h[30:34, 30:34] = 1.0
    h[8, 50] = 1.0
    return h


def nan_inf(size: int = 64) -> np.ndarray:
    h = rock(size).astype(np.float32).copy()
    h[3, 4] = np.nan
    h[20, 20] = np.inf
    h[40, 41] = -np.inf
    h[50:52, 10:12] = np.nan
    return h


# ---- Meshes (MeshArrays built directly) ---------------------------------------------------------------------


def _grid_topology(nu: int, nv: int, vertex_of: Callable[[int, int], int]):
    """Two triangles per (u, v) cell, CCW seen from the outside; loops carry per-corner data."""
    tris = []
    for j in range(nv):
        for i in range(nu):
            a, b, c, d = (i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)
            tris.append((a, b, c))
            tris.append((a, c, d))
    corners = [corner for tri in tris for corner in tri]
    loop_vertex = np.array([vertex_of(i, j) for i, j in corners], dtype=np.int64)
    loop_uv = np.array([(i / nu, j / nv) for i, j in corners], dtype=np.float64)
    return loop_vertex, loop_uv, np.arange(len(corners)).reshape(-1, 3)


def uv_sphere(nu: int = 16, nv: int = 8, radius: float = 1.0) -> MeshArrays:
    """A closed UV sphere: the seam and the poles share vertices, so it has no boundary edge.
    The degenerate half of each pole quad has no area and is dropped by build_shell."""

    def vertex_of(i: int, j: int) -> int:
        if j == 0:
            return 0
        if j == nv:
            return 1
        return 2 + (j - 1) * nu + (i % nu)

    positions = [(0.0, 0.0, -radius), (0.0, 0.0, radius)]
    for j in range(1, nv):
        theta = np.pi * j / nv
        for i in range(nu):
            phi = 2 * np.pi * i / nu
            positions.append(
                (
                    radius * np.sin(theta) * np.cos(phi),
                    radius * np.sin(theta) * np.sin(phi),
                    -radius * np.cos(theta),
                )
            )
    positions = np.array(positions)
    loop_vertex, loop_uv, tri_loops = _grid_topology(nu, nv, vertex_of)
    normals = positions[loop_vertex] / radius
    return MeshArrays(positions, loop_vertex, loop_uv, normals, tri_loops)


def cylinder(nu: int = 16, nv: int = 2, radius: float = 0.8, length: float = 2.0) -> MeshArrays:
    """An open tube along Z (boundary at both ends), seam vertices shared, smooth radial normals."""

    def vertex_of(i: int, j: int) -> int:
        return j * nu + (i % nu)

    positions = np.array(
        [
            (
                radius * np.cos(2 * np.pi * i / nu),
                radius * np.sin(2 * np.pi * i / nu),
                -length / 2 + length * j / nv,
            )
            for j in range(nv + 1)
            for i in range(nu)
        ]
    )
    loop_vertex, loop_uv, tri_loops = _grid_topology(nu, nv, vertex_of)
    normals = positions[loop_vertex] * np.array([1.0, 1.0, 0.0]) / radius
    return MeshArrays(positions, loop_vertex, loop_uv, normals, tri_loops)


def low_poly_bumpy() -> MeshArrays:
    """A 3x3 grid bent into a bump, with smooth (averaged) corner normals."""
    return shell_mod.grid_mesh(3, 3, height_fn=lambda x, y: 0.35 * np.cos(1.4 * x) * np.cos(1.4 * y))


def mirrored_plane() -> MeshArrays:
    """The plane with u mirrored (u -> 1 - u): dP/du points along -X, handedness flips."""
    m = shell_mod.grid_mesh(1, 1)
    uv = m.loop_uv.copy()
    uv[:, 0] = 1.0 - uv[:, 0]
    return MeshArrays(m.positions, m.loop_vertex, uv, m.loop_normal, m.tri_loops)


def tiled_plane() -> MeshArrays:
    """UVs from -1.5 to 1.5: the ray crosses several REPEAT tiles and the seams at integer UVs."""
    m = shell_mod.grid_mesh(2, 2, uv_scale=(3.0, 3.0))
    return MeshArrays(m.positions, m.loop_vertex, m.loop_uv - 1.5, m.loop_normal, m.tri_loops)


# ---- The scenes ---------------------------------------------------------------------------------------------


def _plane_scene(
    name: str, raw: np.ndarray, view: View | None = None, note: str = "", tags=(), **kwargs
) -> HardScene:
    mesh = kwargs.pop("mesh", None) or shell_mod.grid_mesh(1, 1)
    flips = {k: kwargs.pop(k) for k in ("flip_u", "flip_v") if k in kwargs}
    return HardScene(
        name,
        [surface(name, mesh, raw, **kwargs)],
        view or orbit_view(),
        note=note,
        tags=frozenset(tags),
        **flips,
    )


def _builders() -> dict[str, Callable[[], HardScene]]:
    b: dict[str, Callable[[], HardScene]] = {}
    for deg in (1, 3, 5):
        b[f"grazing_{deg}deg"] = lambda deg=deg: _plane_scene(
            f"grazing_{deg}deg",
            rock(),
            orbit_view(2.4, deg, -60.0),
            "camera elevation above the base plane",
            tags=("grazing",),
        )
    b["single_texel_spikes"] = lambda: _plane_scene(
        "single_texel_spikes", single_spikes(), orbit_view(2.4, 25.0), tags=("discontinuous",)
    )
    b["step_0_1"] = lambda: _plane_scene(
        "step_0_1", step(), orbit_view(2.4, 20.0, -20.0), tags=("discontinuous",)
    )
    b["checker_0_1"] = lambda: _plane_scene(
        "checker_0_1",
        height_maps.checker(64, 8),
        orbit_view(2.4, 15.0, -35.0),
        scale=0.2,
        tags=("discontinuous",),
    )
    b["plateau_top"] = lambda: _plane_scene("plateau_top", plateau_top(), orbit_view(2.4, 30.0), scale=0.2)
    b["plateau_bottom"] = lambda: _plane_scene(
        "plateau_bottom", plateau_bottom(), orbit_view(2.4, 30.0), scale=0.2
    )
    b["scale_zero"] = lambda: _plane_scene("scale_zero", rock(), scale=0.0)
    b["scale_tiny"] = lambda: _plane_scene("scale_tiny", rock(), scale=1e-5)
    b["scale_huge"] = lambda: _plane_scene(
        "scale_huge",
        rock(),
        orbit_view(9.0, 40.0, -70.0, target=(0, 0, 1.0)),
        "shell 5 units thick over a 2-unit plane (UV extent 1)",
        scale=5.0,
    )
    b["scale_negative"] = lambda: _plane_scene("scale_negative", rock(), scale=-0.15)
    for mid in (0.0, 0.5, 1.0):
        b[f"midlevel_{mid:g}"] = lambda mid=mid: _plane_scene(
            f"midlevel_{mid:g}", rock(), scale=0.2, midlevel=mid
        )
    b["mirrored_uv"] = lambda: _plane_scene("mirrored_uv", rock(), mesh=mirrored_plane())
    # Cameras over the middle of the flipped axis, and one off both axes (test_flip_mirrors_about_the_entry_point).
    b["flip_tangent"] = lambda: _plane_scene(
        "flip_tangent", rock(), orbit_view(2.6, 35.0, -90.0), flip_u=True
    )
    b["flip_bitangent"] = lambda: _plane_scene(
        "flip_bitangent", rock(), orbit_view(2.6, 35.0, 180.0), flip_v=True
    )
    b["flip_both_off_axis"] = lambda: _plane_scene(
        "flip_both_off_axis", rock(), orbit_view(2.6, 35.0, -70.0), flip_u=True, flip_v=True
    )
    b["nonuniform_scale"] = lambda: _plane_scene(
        "nonuniform_scale", rock(), matrix=np.diag([1.6, 0.5, 2.0, 1.0])
    )
    b["negative_scale_x"] = lambda: _plane_scene(
        "negative_scale_x", rock(), matrix=np.diag([-1.0, 1.0, 1.0, 1.0])
    )
    b["negative_scale_xyz"] = lambda: _plane_scene(
        "negative_scale_xyz",
        rock(),
        orbit_view(2.6, -35.0, -70.0),
        "all axes negative: the surface faces -Z",
        matrix=np.diag([-1.0, -1.0, -1.0, 1.0]),
    )
    b["sphere"] = lambda: _plane_scene(
        "sphere", rock(), orbit_view(3.4, 20.0), mesh=uv_sphere(), scale=0.08, tags=("curved",)
    )
    b["cylinder"] = lambda: _plane_scene(
        "cylinder", rock(), orbit_view(3.4, 10.0), mesh=cylinder(), scale=0.08, tags=("curved",)
    )
    b["low_poly_smooth"] = lambda: _plane_scene(
        "low_poly_smooth", rock(), orbit_view(3.0, 35.0), mesh=low_poly_bumpy(), scale=0.1, tags=("curved",)
    )
    b["camera_inside_shell"] = lambda: _plane_scene(
        "camera_inside_shell",
        height_maps.smooth_noise(64),
        eye_view((-0.3, -0.4, 0.46), (0.4, 0.5, 0.0)),
        "eye between the shell floor (-0.5) and top (0.5), above the surface under it",
        scale=1.0,
    )
    b["near_plane_cuts_shell"] = lambda: _plane_scene(
        "near_plane_cuts_shell", rock(), orbit_view(0.6, 40.0, -60.0, near=0.55), scale=0.3
    )
    b["orthographic"] = lambda: _plane_scene("orthographic", rock(), orbit_view(4.0, 30.0, -60.0, ortho=2.6))
    b["orthographic_grazing"] = lambda: _plane_scene(
        "orthographic_grazing", rock(), orbit_view(4.0, 3.0, -60.0, ortho=1.2), tags=("grazing",)
    )
    b["distant_minification"] = lambda: _plane_scene(
        "distant_minification",
        height_maps.rock_noise(256),
        orbit_view(40.0, 35.0, fov=4.0),
        "about 9 texels per pixel",
    )
    b["tiling_repeat_seams"] = lambda: _plane_scene("tiling_repeat_seams", rock(32), mesh=tiled_plane())
    b["npot_37x53"] = lambda: _plane_scene("npot_37x53", np.random.default_rng(7).random((53, 37)))
    b["thin_1000x37"] = lambda: _plane_scene(
        "thin_1000x37", np.random.default_rng(8).random((37, 1000)), orbit_view(2.4, 30.0, 0.0)
    )
    b["image_1x1"] = lambda: _plane_scene("image_1x1", np.array([[0.7]]))
    b["extend_wrap"] = lambda: _plane_scene("extend_wrap", rock(), wrap="EXTEND", mesh=tiled_plane())
    b["nan_inf_texels"] = lambda: _plane_scene("nan_inf_texels", nan_inf())
    return b


BUILDERS = _builders()
NAMES = tuple(BUILDERS)


def build(name: str) -> HardScene:
    return BUILDERS[name]()


# ---- Production sizes (issue 26): 4096^2 and 8192^2 maps, grazing and inside views ------------------------
#
# Maps the size scanning and texturing tools write, generated fast enough for CI (a few seconds at 8192^2:
# detail octaves are value noise interpolated separably, two gathers per octave, float32), each tileable so
# REPEAT has no seam of its own making.  Rays at 1-3 degrees over them cross thousands to tens of thousands
# of cells, which is what broke the exact walks there (README, Accuracy).


def big_bricks(size: int) -> np.ndarray:
    """Running-bond bricks, 32 rows of 16: flat tops, bevels a few texels wide, cliffs into the mortar."""
    return height_maps.bricks(size, rows=32, cols=16, mortar=0.08, bevel=0.05)


def photo_like(size: int, seed: int = 12) -> np.ndarray:
    """What a photographed surface scan looks like: broad shapes, terraces with sharp edges (stones,
    cracks), fine grain down to single texels.  Above 4096^2 the shapes of a 4096^2 map are tiled (so an
    8192^2 map costs a quarter to make) and the texel grain is drawn afresh over the whole map."""
    rng = np.random.default_rng(seed)
    if size > 4096:
        reps = -(-size // 4096)
        shapes = np.tile(photo_like(4096, seed), (reps, reps))[:size, :size]
        return height_maps._normalize(shapes + 0.08 * rng.random((size, size), dtype=np.float32))
    broad = height_maps.periodic_resample(rng.random((8, 8)), size)
    stones = np.floor(height_maps.periodic_resample(rng.random((64, 64)), size) * 5.0) / 5.0
    grain = height_maps.periodic_resample(rng.random((size // 4, size // 4)), size, smooth=False)
    h = 0.45 * broad + 0.35 * stones + 0.12 * grain + 0.08 * rng.random((size, size), dtype=np.float32)
    return height_maps._normalize(h)


PRODUCTION_MAPS: dict[str, Callable[[int], np.ndarray]] = {
    "fbm": height_maps.fbm,
    "bricks": big_bricks,
    "photo": photo_like,
}
PRODUCTION_WIDTH, PRODUCTION_HEIGHT = 80, 48
PRODUCTION_DEPTH = 0.1  # Scale 0.1 on a plane 2 units wide (the settings)


def production_plane(tiles: float) -> MeshArrays:
    """The 2-unit plane with UVs spanning `tiles` tiles, centred on the origin of UV space's tile grid."""
    m = shell_mod.grid_mesh(1, 1, uv_scale=(tiles, tiles))
    return MeshArrays(m.positions, m.loop_vertex, m.loop_uv - (tiles - 1) / 2, m.loop_normal, m.tri_loops)


def grazing_view(elevation: float, azimuth: float, *, fov: float = 14.0, distance: float = 2.2) -> View:
    """An orbit camera at `elevation` degrees above the plane, aimed a little past its centre so the
    frame is mostly surface up to the far edge and the horizon."""
    eye = camera.orbit_eye((0.0, 0.0, 0.0), distance, elevation, azimuth)
    target = -0.35 * np.asarray(eye) * np.array([1.0, 1.0, 0.0])
    w, h = PRODUCTION_WIDTH, PRODUCTION_HEIGHT
    return View(camera.look_at(eye, target), camera.perspective(fov, w / h, 0.05, 100.0), w, h)


def inside_view(
    eye_xy, heading: float, *, z: float = 0.045, pitch: float = -0.03, fov: float = 40.0, size=None
) -> View:
    """An eye inside the shell (z between the floor -0.05 and the top 0.05), looking along `heading`
    degrees, pitched down by `pitch` per unit of travel: the horizon crosses the frame.  `size`: the
    target's (width, height), PRODUCTION_WIDTH x PRODUCTION_HEIGHT by default."""
    eye = np.array([eye_xy[0], eye_xy[1], z])
    a = np.radians(heading)
    target = eye + np.array([np.cos(a), np.sin(a), pitch])
    w, h = size or (PRODUCTION_WIDTH, PRODUCTION_HEIGHT)
    return View(camera.look_at(eye, target), camera.perspective(fov, w / h, 0.005, 100.0), w, h)


@dataclass(frozen=True)
class ProductionMap:
    """A production-size map on the 2-unit plane, and the views it is judged from (the map, its pyramid
    and its GPU textures are built once for all of them)."""

    name: str
    generator: str  # PRODUCTION_MAPS key
    size: int
    wrap: str
    tiles: float  # UV tiles across the plane
    views: dict[str, Callable[[], View]]


PRODUCTION_SCENES = (
    ProductionMap(
        "fbm4096_repeat",
        "fbm",
        4096,
        "REPEAT",
        3.0,
        {"2deg": lambda: grazing_view(2.0, -60.0)},
    ),
    ProductionMap(
        "bricks4096_extend", "bricks", 4096, "EXTEND", 1.0, {"1deg": lambda: grazing_view(1.0, -120.0)}
    ),
    ProductionMap(
        "photo8192_repeat",
        "photo",
        8192,
        "REPEAT",
        3.0,
        {"inside": lambda: inside_view((0.9, 0.8), 215.0), "3deg": lambda: grazing_view(3.0, 150.0)},
    ),
)
PRODUCTION = {s.name: s for s in PRODUCTION_SCENES}


def production_surface(scene: ProductionMap) -> Surface:
    raw = PRODUCTION_MAPS[scene.generator](scene.size)
    return surface(scene.name, production_plane(scene.tiles), raw, wrap=scene.wrap, scale=PRODUCTION_DEPTH)
