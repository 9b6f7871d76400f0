# SPDX-License-Identifier: GPL-3.0-or-later
"""Ground truth A: the subdivided, displaced mesh rasterised into the march pass's buffers.

    sources = ground_truth_sources(scene_read.surfaces)          # or GroundTruthSource(...) by hand
    gt = build_ground_truth(sources, view, max_triangles=10_000_000)
    result = render_ground_truth(gt, view)                        # offscreen.RenderResult

The geometry is built in numpy: every face diced as its patch, Cycles' own
surface for Simple subdivision + true displacement (core/displaced_mesh.py
and core/patches.py say how); no datablock is created, so nothing can be left
behind.  The dicing level follows the height image's texel density and the
faces' size on screen, over the faces the camera can see (faces off screen are
not diced at all), within a triangle budget; no level cap.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Generator
from dataclasses import dataclass, field

import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..core import curved_reference, displaced_mesh, patches
from ..core.records import MethodSettings, Surface, View
from ..core.shell import MeshArrays
from ..gpu_shaders.assemble import PASS_RASTER, ShaderSpec
from . import gpu_resources, offscreen, passes, shaders

# ~380 MiB of vertex data and build temporaries (displaced_mesh.BYTES_PER_TRIANGLE): fits a software
# rasteriser's memory comfortably, and holds every surface of the demo as asked (9.3 M: its brick floor on
# the texel lattice takes 4.7 M).
DEFAULT_MAX_TRIANGLES = 10_000_000
# Micro-triangles built between two cancel checks: about 0.2 s of numpy on one core, so Esc and
# Ctrl-C answer quickly without the per-chunk overhead showing.
CHUNK_TRIANGLES = 500_000


@dataclass(frozen=True)
class GroundTruthSource:
    """One surface and the base mesh it was built from."""

    surface: Surface
    mesh: MeshArrays
    matrix_world: np.ndarray
    displacement_range: tuple[float, float]
    lock_to_object_scale: bool = True

    @classmethod
    def of(cls, surface: Surface) -> "GroundTruthSource":
        """The source a Surface from core/surfaces.build_surface carries."""
        if surface.mesh is None:
            raise ValueError(f"{surface.name}: the surface keeps no base mesh (built by hand from a shell)")
        return cls(
            surface=surface,
            mesh=surface.mesh,
            matrix_world=surface.matrix_world,
            displacement_range=surface.displacement_range,
            lock_to_object_scale=surface.lock_to_object_scale,
        )


@dataclass
class GroundTruth:
    meshes: list[tuple[Surface, displaced_mesh.DisplacedMesh]]
    triangles: int
    build_seconds: float
    levels: dict[str, int] = field(default_factory=dict)
    visible_base_triangles: dict[str, int] = field(default_factory=dict)
    # Per surface: the level both criteria ask (a texel and half a pixel per micro-edge at most), before the
    # budget; the longest visible base edge in height texels and in pixels; the triangles the asked level takes.
    needed_levels: dict[str, int] = field(default_factory=dict)
    texel_edges: dict[str, float] = field(default_factory=dict)
    pixel_edges: dict[str, float] = field(default_factory=dict)
    needed_triangles: dict[str, int] = field(default_factory=dict)
    max_triangles: int = DEFAULT_MAX_TRIANGLES
    # Per surface diced on the height texels' lattice (displaced_mesh.texel_aligned_step): its step, whose
    # multiples put every micro-triangle inside one bilinear cell.
    aligned_steps: dict[str, int] = field(default_factory=dict)
    # Per surface: the patches it was diced from and its displacement range (the preview's shading needs both).
    patch_meshes: dict[str, patches.PatchMesh] = field(default_factory=dict)
    displacement_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)

    def coarser_than_asked(self) -> dict[str, dict]:
        """Surfaces the triangle budget diced coarser than asked (a texel and half a pixel per micro-edge at
        most), each with by how much: its level and the one asked, its micro-edges in texels and pixels, and
        the triangles the asked level would take against the budget."""
        return {
            name: {
                "level": lvl,
                "needed_level": self.needed_levels[name],
                "texels_per_segment": self.texel_edges[name] / lvl,
                "pixels_per_segment": self.pixel_edges.get(name, 0.0) / lvl,
                "needed_triangles": self.needed_triangles.get(name, 0),
                "max_triangles": self.max_triangles,
            }
            for name, lvl in self.levels.items()
            if self.needed_levels.get(name, lvl) > lvl
        }

    def is_aligned(self, name: str) -> bool:
        """Whether the surface was diced on the texel lattice (its level a multiple of its aligned step)."""
        step = self.aligned_steps.get(name)
        return bool(step) and self.levels.get(name, 0) % step == 0

    def describe(self) -> str:
        levels = ", ".join(
            f"{name}: level {lvl}{', on the texel lattice' if self.is_aligned(name) else ''}"
            for name, lvl in self.levels.items()
        )
        return f"{self.triangles:,} triangles built in {self.build_seconds:.2f} s ({levels})"


def _concatenate(parts: list[displaced_mesh.DisplacedMesh]) -> displaced_mesh.DisplacedMesh:
    """One mesh from chunks; normals recomputed over the whole so chunk seams shade as one surface."""
    if len(parts) == 1:
        return parts[0]
    offsets = np.cumsum([0] + [p.position.shape[0] for p in parts[:-1]])
    position = np.concatenate([p.position for p in parts])
    indices = np.concatenate([p.indices + o for p, o in zip(parts, offsets)])
    normal = displaced_mesh._smooth_normals(position.astype(np.float64), indices).astype(np.float32)
    return displaced_mesh.DisplacedMesh(
        position=position,
        normal=normal,
        uvz=np.concatenate([p.uvz for p in parts]),
        tri_id=np.concatenate([p.tri_id for p in parts]),
        indices=np.ascontiguousarray(indices, dtype=np.int32),
        level=parts[0].level,
        face=np.concatenate([p.face for p in parts]),
    )


def build_ground_truth(
    sources: list[GroundTruthSource],
    view: View,
    *,
    max_triangles: int = DEFAULT_MAX_TRIANGLES,
    texels_per_segment: float = 1.0,
    level: int | None = None,
) -> GroundTruth:
    """Dice every face the camera may see as its patch (core/patches.py), one level per surface, to
    micro-triangle edges of at most `texels_per_segment` height texels and at most half a pixel on screen
    (Cycles' adaptive dicing), within `max_triangles` (displaced_mesh.budget_levels: the texel criterion
    first; GroundTruth.coarser_than_asked says by how much a surface fell short).

    Raises displaced_mesh.TooManyTriangles (before allocating anything) only when even the coarsest
    dicing exceeds `max_triangles`.  `level` forces a level (tests).
    """
    steps = build_ground_truth_steps(
        sources,
        view,
        max_triangles=max_triangles,
        texels_per_segment=texels_per_segment,
        level=level,
    )
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def build_ground_truth_steps(
    sources: list[GroundTruthSource],
    view: View,
    *,
    max_triangles: int = DEFAULT_MAX_TRIANGLES,
    texels_per_segment: float = 1.0,
    level: int | None = None,
    chunk_triangles: int = CHUNK_TRIANGLES,
) -> Generator[float, None, GroundTruth]:
    """build_ground_truth in chunks of about `chunk_triangles`, yielding the fraction built after each.

    The caller may stop between chunks (Esc, Ctrl-C): nothing is kept; the GroundTruth is the
    generator's return value.
    """
    start = time.perf_counter()
    plan = []
    vp = view.view_projection
    for src in sources:
        shell = src.surface.shell
        kept = np.asarray(shell.tri_source)  # the shell's triangles (into tri_loops), in the shell's id order
        pm = patches.patch_mesh(src.mesh, src.matrix_world, lock_to_object_scale=src.lock_to_object_scale)
        vis = displaced_mesh.visible_patches(pm, vp, src.displacement_range)
        vis = vis[displaced_mesh.kept_patches(pm, src.mesh, kept)[vis]]
        edges = displaced_mesh.texel_edge_lengths(pm, src.surface.field, vis)
        pixels = displaced_mesh.pixel_edge_lengths(pm, vp, (view.width, view.height), vis)
        even = bool(displaced_mesh.ngon_parts(pm).any())
        texel_level = displaced_mesh.choose_level(
            edges, texels_per_segment=texels_per_segment, max_level=2**31, even=even
        )
        pixel_level = displaced_mesh.choose_level(
            pixels, texels_per_segment=displaced_mesh.MAX_PIXELS_PER_SEGMENT, max_level=2**31, even=even
        )
        plan.append(
            {
                "src": src,
                "pm": pm,
                "kept": kept,
                "vis": vis,
                "even": even,
                "step": displaced_mesh.texel_aligned_step(pm, src.surface.field, vis),
                "texel_level": texel_level,
                "pixel_level": pixel_level,
                "texel_edge": float(edges.max()) if edges.size else 0.0,
                "pixel_edge": float(pixels.max()) if pixels.size else 0.0,
            }
        )

    def count(i: int, lvl: int) -> int:
        return displaced_mesh.triangle_count(plan[i]["pm"], plan[i]["vis"], lvl)

    if level is not None:
        levels = [level] * len(plan)
    else:
        even = [p["even"] for p in plan]
        steps = displaced_mesh.budget_alignment(
            [p["texel_level"] for p in plan],
            [p["pixel_level"] for p in plan],
            [p["step"] for p in plan],
            count,
            max_triangles,
        )
        for p, step in zip(plan, steps):  # an aligned surface asks the multiples of its step only
            p["step"] = step
            p["texel_level"] = displaced_mesh.round_up_to(p["texel_level"], step)
            p["pixel_level"] = displaced_mesh.round_up_to(p["pixel_level"], step)
        levels = displaced_mesh.budget_levels(
            [p["texel_level"] for p in plan],
            [p["pixel_level"] for p in plan],
            count,
            max_triangles,
            even=even,
            steps=steps,
        )
    total = sum(count(i, lvl) for i, lvl in enumerate(levels))
    displaced_mesh.check_budget(total, max_triangles)  # even the coarsest dicing does not fit
    meshes = []
    gt = GroundTruth(meshes=meshes, triangles=0, build_seconds=0.0, max_triangles=max_triangles)
    built = 0
    for p, lvl in zip(plan, levels):
        src, pm, kept, vis = p["src"], p["pm"], p["kept"], p["vis"]
        if vis.size == 0:
            continue
        per_chunk = max(chunk_triangles // (2 * lvl * lvl), 1)  # base faces per chunk (a quad: 2 n^2)
        one_chunk = vis.shape[0] <= per_chunk  # else the normals are welded once, over every chunk
        parts = []
        for first in range(0, vis.shape[0], per_chunk):
            faces = vis[first : first + per_chunk]
            parts.append(
                displaced_mesh.build(
                    src.mesh,
                    src.matrix_world,
                    src.surface.field,
                    src.displacement_range,
                    lvl,
                    faces=faces,
                    kept_triangles=kept,
                    id_offset=src.surface.shell.id_offset,
                    lock_to_object_scale=src.lock_to_object_scale,
                    pm=pm,
                    tri_map=src.surface.shell.tri_map,  # the shell's ids are its maps'
                    with_normals=one_chunk,
                )
            )
            built += parts[-1].triangle_count
            yield built / max(total, 1)
        name = src.surface.name
        meshes.append((src.surface, _concatenate(parts)))
        gt.levels[name] = lvl
        if p["step"]:
            gt.aligned_steps[name] = p["step"]
        forced = level is not None
        gt.needed_levels[name] = lvl if forced else max(p["texel_level"], p["pixel_level"])
        gt.texel_edges[name] = p["texel_edge"]
        gt.pixel_edges[name] = p["pixel_edge"]
        gt.needed_triangles[name] = count(plan.index(p), gt.needed_levels[name])
        gt.visible_base_triangles[name] = int(vis.shape[0])
        gt.patch_meshes[name] = pm
        gt.displacement_ranges[name] = tuple(src.displacement_range)
    gt.triangles = sum(m.triangle_count for _, m in meshes)
    gt.build_seconds = time.perf_counter() - start
    return gt


def _batch(shader: gpu.types.GPUShader, mesh: displaced_mesh.DisplacedMesh) -> gpu.types.GPUBatch:
    # The compiler drops unread inputs, and batch_for_shader rejects attributes the shader lacks.
    active = {name for name, _type in shader.attrs_info_get()}
    attributes = {"pos": mesh.position, "nor": mesh.normal, "uvz": mesh.uvz, "tri_id": mesh.tri_id}
    return batch_for_shader(
        shader, "TRIS", {k: v for k, v in attributes.items() if k in active}, indices=mesh.indices
    )


def draw_ground_truth(
    gt: GroundTruth, view: View, settings: MethodSettings, *, full_outputs: bool, batches: dict | None = None
) -> None:
    """Draw the ground-truth meshes into the bound framebuffer (with depth)."""
    frame = passes.frame_uniforms(view)
    for index, (surface, mesh) in enumerate(gt.meshes):
        albedo = surface.albedo is not None
        shader = shaders.get(ShaderSpec(PASS_RASTER, full_outputs=full_outputs, albedo=albedo))
        shader.bind()
        ubo = passes._bind_common(shader, frame, settings, surface, (1.0, 1.0), albedo)  # noqa: F841 (alive until drawn)
        shader.uniform_sampler(
            "u_height", gpu_resources.height_resources(surface.field, surface.height_key).height
        )
        if albedo:
            shader.uniform_sampler(
                "u_albedo", gpu_resources.image_texture(surface.albedo_key, surface.albedo)
            )
        key = (index, full_outputs)
        batch = batches.get(key) if batches is not None else None
        if batch is None:
            batch = _batch(shader, mesh)
            if batches is not None:
                batches[key] = batch
        batch.draw(shader)


def _draw_targets(gt: GroundTruth, view: View, settings: MethodSettings, full_outputs: bool, batches=None):
    names = shaders.MARCH_OUTPUTS_FULL if full_outputs else shaders.MARCH_OUTPUTS_LEAN
    colors, depth, fb = offscreen._targets((view.width, view.height), len(names))
    with fb.bind():
        fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
        # No culling: Cycles renders both sides of the displaced sheet, and depth testing
        # alone decides visibility.
        with passes.GPUState(culling="NONE"):
            draw_ground_truth(gt, view, settings, full_outputs=full_outputs, batches=batches)
    return colors


def render_ground_truth(
    gt: GroundTruth, view: View, settings: MethodSettings | None = None
) -> offscreen.RenderResult:
    """Every buffer of the march pass (offscreen.RenderResult), from the real geometry."""
    settings = settings or MethodSettings()
    colors = _draw_targets(gt, view, settings, True)
    out = dict(zip(shaders.MARCH_OUTPUTS_FULL, (offscreen._read(c) for c in colors)))
    color, surface, position, normal = out["color"], out["surface"], out["position"], out["normal"]
    mask = color[..., 3] > 0.0
    zeros = np.zeros(mask.shape, dtype=np.float32)
    result = offscreen.RenderResult(
        color=color[..., :3],
        mask=mask,
        uv=surface[..., :2],
        height=surface[..., 2],
        t=zeros,
        position=position[..., :3],
        view_depth=color[..., 3],
        normal=normal[..., :3],
        map_id=np.where(mask, np.rint(position[..., 3]), -1).astype(np.int64),
        fetches=zeros,
        iterations=zeros,
        used_interval=np.zeros(mask.shape, dtype=bool),
        t_lo=zeros,
        t_hi=zeros,
        ray_origin=np.zeros(mask.shape + (3,), np.float32),
        ray_dir=np.zeros(mask.shape + (3,), np.float32),
        ray_end=zeros,
        settings=settings,
    )
    result.info = {
        "backend": gpu.platform.backend_type_get(),
        "renderer": gpu.platform.renderer_get(),
        "triangles": gt.triangles,
        "levels": dict(gt.levels),
        "build_seconds": gt.build_seconds,
    }
    return result


def time_ground_truth(
    gt: GroundTruth, view: View, settings: MethodSettings | None = None, *, repeats: int = 3, warmup: int = 1
) -> list[float]:
    """Seconds per frame of the subdivided mesh (colour + depth), synchronised by a read-back."""
    settings = settings or MethodSettings()
    batches: dict = {}
    times = []
    for i in range(warmup + repeats):
        start = time.perf_counter()
        colors = _draw_targets(gt, view, settings, False, batches)
        colors[0].read()
        if i >= warmup:
            times.append(time.perf_counter() - start)
    return times


# ---- The preview's shading on the mesh's hits -----------------------------------------------------

# Newton steps from the mesh's hit back to its patch's (s, t): the hit lies on a micro-triangle, within a
# fraction of a texel of the patch's surface, so a few steps settle it (patches.invert converges quadratically).
SHADING_NEWTON_ITERATIONS = 8
NEUTRAL_ALBEDO = 0.8  # lib_shading.glsl's grey where the material has no base-colour image


def _albedo_at(albedo: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N, 3) the base-colour image bilinearly at uv (texel centres at (i + 0.5) / W, repeating), as the
    preview's linear sampler reads it."""
    rows, cols = albedo.shape[:2]
    x, y = uv[:, 0] * cols - 0.5, uv[:, 1] * rows - 0.5
    i0, j0 = np.floor(x), np.floor(y)
    fx, fy = (x - i0)[:, None], (y - j0)[:, None]
    i0, j0 = i0.astype(np.int64) % cols, j0.astype(np.int64) % rows
    i1, j1 = (i0 + 1) % cols, (j0 + 1) % rows
    a = np.asarray(albedo, np.float64)[..., :3]
    return (a[j0, i0] * (1 - fx) + a[j0, i1] * fx) * (1 - fy) + (a[j1, i0] * (1 - fx) + a[j1, i1] * fx) * fy


def preview_shading(
    gt: GroundTruth,
    result: offscreen.RenderResult,
    view: View,
    settings: MethodSettings | None = None,
) -> np.ndarray:
    """(H, W, 3) the mesh's hits shaded with the preview's own model (gpu_shaders/lib_shading.glsl's
    shade()): the normal of the displaced surface from the height map's gradient at the hit (the flat
    march's and the curved march's normal alike: core/curved_reference.surface_normal), the same light,
    no shadow.  The mesh's interpolated vertex normals differ from that at every texel kink, so the colours
    of an exact method and of the mesh could never agree; this way a colour difference is a geometric one.

    Each pixel's patch comes from a second draw of the mesh that writes the patch index where the first
    wrote the map id; its (s, t) from the hit by Newton (patches.invert)."""
    settings = settings or MethodSettings()
    with_faces = dataclasses.replace(
        gt,
        meshes=[
            (surface, dataclasses.replace(mesh, tri_id=mesh.face.astype(np.float32)))
            for surface, mesh in gt.meshes
        ],
    )
    colors = _draw_targets(with_faces, view, settings, True)
    out = dict(zip(shaders.MARCH_OUTPUTS_FULL, (offscreen._read(c) for c in colors)))
    face_of = np.rint(out["position"][..., 3]).astype(np.int64)
    light = np.asarray(settings.light_dir, np.float64)
    light = light / np.linalg.norm(light)
    rgb = np.zeros(result.mask.shape + (3,))
    for surface, _mesh in gt.meshes:
        shell = surface.shell
        sel = (
            result.mask
            & (result.map_id >= shell.id_offset)
            & (result.map_id < shell.id_offset + shell.map_count)
        )
        if not sel.any():
            continue
        pm = gt.patch_meshes[surface.name]
        d_lo, d_hi = gt.displacement_ranges[surface.name]
        faces = np.clip(face_of[sel], 0, pm.face_count - 1)
        s, t, _d, _ok = patches.invert(
            pm,
            faces,
            _disp_space(pm, result.position[sel]),
            iterations=SHADING_NEWTON_ITERATIONS,
        )
        normal = curved_reference.surface_normal(pm, surface.field, d_lo, d_hi, faces, s, t)
        lambert = np.maximum(normal @ light, 0.0)[:, None]
        albedo = (
            _albedo_at(surface.albedo, result.uv[sel].astype(np.float64))
            if surface.albedo is not None
            else NEUTRAL_ALBEDO
        )
        rgb[sel] = albedo * (0.2 + 0.8 * lambert)
    return rgb.astype(np.float32)


def _disp_space(pm: patches.PatchMesh, world: np.ndarray) -> np.ndarray:
    """World points in the patch mesh's displacement space (its to_world inverted)."""
    M = np.asarray(pm.to_world, np.float64)
    return (np.asarray(world, np.float64) - M[:3, 3]) @ np.linalg.inv(M[:3, :3]).T


# ---- From the surfaces ---------------------------------------------------------------------------


def ground_truth_sources(surfaces: list[Surface]) -> list[GroundTruthSource]:
    """The base mesh each surface was built from (core/surfaces.build_surface keeps it): no scene data
    is read again, so the truth dices exactly the mesh, matrix and range the preview draws."""
    return [GroundTruthSource.of(surface) for surface in surfaces]
