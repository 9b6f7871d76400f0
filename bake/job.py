# SPDX-License-Identifier: GPL-3.0-or-later
"""One bake comparison, as steps: the operator runs one step per timer tick, the command line all at once.

    job = BakeJob(scene, BakeOptions(out_dir=Path("out")))
    for fraction, message in job.steps():
        print(message)
    job.results  # a core.results.Results: what results.json holds
    job.log  # a core.log.Log: the warnings, replayed by the operator (reports) and the CLI (stderr)

Every failure a user can act on is a BakeError with a message; nothing in the
user's data is changed (the ground truth is built in numpy, the Cycles
reference works on temporary copies and restores every setting).
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import gpu
import numpy as np

from ..core import (
    bake_plan,
    comparison,
    curved_reference,
    cycles_compare,
    displaced_mesh,
    evaluate,
    images,
    method_choice,
    methods,
    report,
)
from ..core.bake_plan import PlanEntry
from ..core.comparison import Buffers, SurfaceInfo
from ..core.log import WARNING, Entry, Log
from ..core.records import MethodSettings, View
from ..core.results import JSON_NAME, GroundTruthResult, MethodResult, Results
from ..render import accuracy, cost_calibration, gpu_context, ground_truth, offscreen, scene_reading

STEP_HEATMAP_UNIT = "fetches"
IMAGE_TEST_SHADING = (
    "the mesh's hits shaded as the preview shades its own: the displaced surface's normal from the height "
    "map's gradient, the same light, no shadow"
)
# Top of the depth-error-vs-Cycles heatmap, % of the displacement range: twice the exact methods' p99 target
# (1%), so a pixel at the target is mid-ramp.
CYCLES_DEPTH_SCALE_PCT = 2.0


class BakeError(RuntimeError):
    """A bake that cannot run or finish; the message says why and what to do."""


def resolve_out_dir(text: str | Path) -> Path:
    """The output folder as Blender reads a path: ``//`` is the folder of the saved .blend."""
    text = str(text)
    if text.startswith("//"):
        if not bpy.data.filepath:
            raise BakeError(
                f"{text!r} is relative to the .blend file ('//'), and this file is not saved: "
                "save it first or give an absolute folder"
            )
        return Path(bpy.path.abspath(text))
    return Path(text)


@dataclass
class BakeOptions:
    out_dir: Path
    plan: list[PlanEntry] = field(default_factory=bake_plan.default_plan)
    resolution: tuple[int, int] | None = None  # None: the scene's render resolution x percentage
    camera: str = ""  # object name; "" for the scene camera
    max_triangles: int = ground_truth.DEFAULT_MAX_TRIANGLES
    texels_per_segment: float = 1.0
    repeats: int = 5
    cycles: bool = True
    cycles_samples: int = 16
    # Of the resolution: 1 judges every method at the bake's own pixels (a smaller Cycles render re-renders
    # each method at its size, and dices coarser in the world: its micro-polygons are sized in its pixels).
    cycles_scale: float = 1.0
    error_scale: float = 4.0  # texels at the top of the error heatmaps
    objects: tuple[str, ...] = ()  # only these objects (names); () for every visible one
    materials: tuple[str, ...] = ()  # only these materials (names); () for every enabled one
    enable_preview: bool = False  # enable the preview on the chosen materials for this run only

    def problems(self) -> list[str]:
        """What is wrong with these options, each saying what is allowed (empty: fine)."""
        out = []
        if not (math.isfinite(self.texels_per_segment) and self.texels_per_segment > 0):
            out.append(
                f"texels per segment must be a number above 0 (1 = one height texel per micro-triangle "
                f"edge), got {self.texels_per_segment}"
            )
        if self.repeats < 1:
            out.append(f"repeats must be at least 1, got {self.repeats}")
        if self.cycles_samples < 0:
            out.append(
                f"Cycles samples must be 0 (skip the Cycles reference) or more, got {self.cycles_samples}"
            )
        if self.max_triangles < 1:
            out.append(f"max triangles must be at least 1, got {self.max_triangles}")
        if not self.plan:
            out.append("choose at least one method")
        for entry in self.plan:
            steps = entry.params.get("steps", 1)
            if not 1 <= steps <= bake_plan.MAX_STEPS:
                out.append(
                    f"{entry.family} ({entry.setting}): steps must be 1 to {bake_plan.MAX_STEPS}; "
                    f"{bake_plan.STEP_CAP_REASON}"
                )
        return out


def sheet_title(entry: PlanEntry) -> str:
    """A sheet's first panel title: the method as the README names it, and its setting."""
    return f"{entry.family} ({entry.setting})"


def _buffers(result: offscreen.RenderResult) -> Buffers:
    return Buffers(
        mask=result.mask,
        uv=result.uv,
        height=result.height,
        view_depth=result.view_depth,
        normal=result.normal,
        color=result.color,
        map_id=result.map_id,
    )


class BakeJob:
    def __init__(self, scene: bpy.types.Scene, options: BakeOptions, *, depsgraph=None):
        self.scene = scene
        self.options = options
        self.depsgraph = depsgraph
        self.results = Results()
        self.log = Log()  # results.json's warnings are its texts
        self.out_dir = Path(options.out_dir)
        self.cycles_passes: Buffers | None = None  # Cycles' centre-ray passes, when it rendered

    # ---- set-up ----------------------------------------------------------------------------

    def _camera(self) -> bpy.types.Object:
        name = self.options.camera
        if name:
            cam = bpy.data.objects.get(name)
            cameras = ", ".join(sorted(o.name for o in bpy.data.objects if o.type == "CAMERA")) or "none"
            if cam is None:
                raise BakeError(f"no object named {name!r} in this file; cameras: {cameras}")
            if cam.type != "CAMERA":
                raise BakeError(f"{name!r} is a {cam.type.title()} object, not a camera; cameras: {cameras}")
            return cam
        if self.scene.camera is None:
            raise BakeError(f"scene {self.scene.name!r} has no camera; add one or pass --camera NAME")
        return self.scene.camera

    def resolution(self) -> tuple[int, int]:
        """The bake's size: the option, else the scene's render resolution at its percentage, as F12 renders."""
        if self.options.resolution is not None:
            return self.options.resolution
        r = self.scene.render
        return (
            max(round(r.resolution_x * r.resolution_percentage / 100), 8),
            max(round(r.resolution_y * r.resolution_percentage / 100), 8),
        )

    def _chosen_objects(self, view_layer) -> list[bpy.types.Object]:
        visible = [o for o in self.scene.objects if o.visible_get(view_layer=view_layer)]
        names = self.options.objects
        if not names:
            return visible
        missing = [n for n in names if n not in {o.name for o in visible}]
        if missing:
            known = ", ".join(sorted(o.name for o in visible if o.type == "MESH")) or "none"
            raise BakeError(
                f"no visible object named {', '.join(map(repr, missing))} in scene "
                f"{self.scene.name!r}; visible meshes: {known}"
            )
        return [o for o in visible if o.name in set(names)]

    def _enable_for_run(self) -> None:
        """Choose the materials for this run only, through scene_reading's run choice (no data edited)."""
        names = set(self.options.materials)
        used = {s.material for o in self.objects for s in o.material_slots if s.material is not None}
        missing = sorted(names - {m.name for m in used})
        if missing:
            known = ", ".join(sorted(m.name for m in used)) or "none"
            raise BakeError(
                f"no material named {', '.join(map(repr, missing))} on the chosen objects; "
                f"their materials: {known}"
            )
        choice = {}
        for mat in used:
            chosen = mat.name in names if names else True
            choice[mat.name] = chosen and (
                mat.pixel_displacement.enabled
                or (self.options.enable_preview and scene_reading.read_height_source(mat).image is not None)
            )
        scene_reading.set_run_choice(choice)

    def _prepare(self) -> None:
        problems = self.options.problems()
        if problems:
            raise BakeError("; ".join(problems))
        try:  # before any expensive step: every sheet and buffer is written through OpenImageIO
            images.require_openimageio()
        except ImportError as error:
            raise BakeError(str(error)) from error
        try:
            gpu_context.ensure_gpu_context()
        except gpu_context.GPUUnavailableError as error:
            raise BakeError(f"no GPU context: {error}") from error
        self.out_dir.mkdir(parents=True, exist_ok=True)
        # The scene need not be the window's (the demo builds its own): use its view layer.
        if self.scene == bpy.context.scene:
            view_layer = bpy.context.view_layer
        else:
            view_layer = self.scene.view_layers[0]
        if self.depsgraph is None:
            with bpy.context.temp_override(scene=self.scene, view_layer=view_layer):
                self.depsgraph = bpy.context.evaluated_depsgraph_get()
        self.objects = self._chosen_objects(view_layer)
        self._enable_for_run()
        self.view_layer = view_layer
        self.camera = self._camera()
        width, height = self.resolution()
        self.view: View = scene_reading.camera_view(self.depsgraph, self.camera, width, height)
        read = scene_reading.read_surfaces(self.depsgraph, self.objects)
        # The bake goes on without a surface it cannot read: for the bake, each problem is a warning.
        self.log.extend(Entry(WARNING, e.message, e.where) for e in read.log())
        if not read.surfaces:
            detail = (
                "; ".join(read.errors()) or "enable Pixel Displacement on a material with a Displacement node"
            )
            raise BakeError(f"nothing to compare: no visible object has a previewable material ({detail})")
        self.surfaces = read.surfaces
        self.infos = [
            SurfaceInfo(
                s.field.width,
                s.field.height,
                s.field.wrap,
                s.shell.id_offset,
                s.shell.map_count,
                float(np.median(np.linalg.norm(s.shell.map_world_from_tex[:, :, 2], axis=1))),
            )
            for s in self.surfaces
        ]
        self.world_from_tex = np.concatenate([s.shell.map_world_from_tex for s in self.surfaces])
        self.sources = ground_truth.ground_truth_sources(self.surfaces)

    def _build_ground_truth(self, share: float) -> Iterator[tuple[float, str]]:
        """The subdivided mesh in chunks: a step per chunk, so Esc and Ctrl-C stop it part way."""
        build = ground_truth.build_ground_truth_steps(
            self.sources,
            self.view,
            max_triangles=self.options.max_triangles,
            texels_per_segment=self.options.texels_per_segment,
        )
        try:
            while True:
                fraction = next(build)
                yield share * fraction, f"building the ground truth mesh: {fraction * 100:.0f}%"
        except StopIteration as done:
            self.gt = done.value
        except displaced_mesh.TooManyTriangles as error:
            raise BakeError(str(error)) from error
        for name, c in self.gt.coarser_than_asked().items():
            self.log.warning(
                f"the ground truth mesh is coarser than asked: level {c['level']} where {c['needed_level']} "
                f"would give micro-edges of at most {self.options.texels_per_segment:g} texel and "
                f"{displaced_mesh.MAX_PIXELS_PER_SEGMENT:g} px ({c['needed_triangles']:,} triangles against the "
                f"budget of {c['max_triangles']:,}: raise --max-triangles); its micro-edges are up to "
                f"{c['texels_per_segment']:.3g} texels and {c['pixels_per_segment']:.3g} px, "
                + (
                    "on the texel lattice (the bilinear surface but for the saddles at the cells' corners)"
                    if self.gt.is_aligned(name)
                    else f"so errors 'vs mesh' below about {c['texels_per_segment']:.3g} texels are the mesh's, "
                    "not the method's"
                ),
                where=name,
            )

    # ---- the exact reference ---------------------------------------------------------------

    def _reference(self, ids: np.ndarray) -> evaluate.ReferenceView:
        maps = accuracy.surface_maps(self.surfaces, MethodSettings())
        v = self.view
        return evaluate.reference_view(maps, v.view_matrix, v.projection, v.width, v.height, ids)

    def _reference_for(self, result: offscreen.RenderResult) -> Buffers:
        """The reference traced in the map each pixel's method hit in (shell entry elsewhere)."""
        # Pixels the method hit on a curved surface take the curved reference; their map id names no
        # texture-space map, so the flat part of the reference keeps the shell's own id there.
        on_curved = accuracy.on_curved(self.surfaces, result.map_id)
        ids = np.where(result.mask & ~on_curved, result.map_id, self.shell_ids)
        differ = ids != self.shell_ids
        ref = self.ref
        if differ.any():
            extra = self._reference(np.where(differ, ids, -1))
            ref = evaluate.ReferenceView(
                np.where(differ, extra.mask, ref.mask),
                np.where(differ[..., None], extra.uv, ref.uv),
                np.where(differ, extra.z, ref.z),
                ref.surface_index,
            )
        flat = comparison.reference_buffers(
            ref.mask, ref.uv, ref.z, np.where(ref.mask, ids, -1), self.world_from_tex, self.view.view_matrix
        )
        return self._with_curved(flat)

    def _curved_reference(self) -> curved_reference.CurvedView | None:
        """The exact reference of the curved surfaces (core/curved_reference.py), once per view: it traces
        Blender's surface face by face whatever the method, so every method shares it."""
        curved = accuracy.curved_view(self.surfaces, self.view)
        if curved is None:
            return None
        view, index = curved
        offsets = np.array([s.shell.id_offset for s in self.surfaces])
        self.curved_ids = np.where(index >= 0, offsets[np.maximum(index, 0)], -1)
        return view

    def _with_curved(self, flat: Buffers) -> Buffers:
        """The nearest of the flat surfaces' and the curved surfaces' exact hits, per pixel."""
        cv = self.curved_ref
        if cv is None:
            return flat
        take = accuracy.curved_is_nearer(
            cv, flat.mask, flat.view_depth
        )  # the rule accuracy.reference merges by
        return Buffers(
            mask=flat.mask | cv.mask,
            uv=np.where(take[..., None], np.nan_to_num(cv.uv), flat.uv),
            height=np.where(take, np.nan_to_num(cv.z), flat.height),
            view_depth=np.where(take, np.nan_to_num(cv.depth), flat.view_depth),
            map_id=np.where(take, self.curved_ids, flat.map_id),
        )

    # ---- steps -------------------------------------------------------------------------------

    def steps(self) -> Iterator[tuple[float, str]]:
        """Do the bake one unit at a time; yields (fraction done, what was just done).

        Stopped part way (close(), Ctrl-C, an error), the folder's report says it is incomplete,
        so partial files are never read as a finished bake.
        """
        self.last_step = "nothing"
        complete = False
        try:
            for fraction, message in self._steps():
                self.last_step = message
                yield fraction, message
            complete = True
        finally:
            scene_reading.clear_run_choice()
            if not complete:
                self._write_incomplete()

    def _write_incomplete(self) -> None:
        stale = any((self.out_dir / name).exists() for name in ("report.html", JSON_NAME))
        if not self.out_dir.is_dir() or (self.last_step == "nothing" and not stale):
            return  # refused before any work, and no earlier report to mistake for this one
        results = dataclasses.replace(
            self.results, complete=False, stopped_after=self.last_step, warnings=self.log.texts()
        )
        try:
            report.write_results(self.out_dir, results)
            (self.out_dir / "report.html").write_text(report.incomplete_html(results), encoding="utf-8")
        except OSError:
            pass  # already failing: the original error is the one to show

    def _steps(self) -> Iterator[tuple[float, str]]:
        start = time.perf_counter()
        self._prepare()
        plan = self.options.plan
        total = len(plan) + 3 + (1 if self.options.cycles else 0)
        yield from self._build_ground_truth(1 / total)
        capped = self.gt.coarser_than_asked()
        note = "".join(
            f"; {name}: level {c['level']} within the triangle budget, {c['needed_level']} asked (see warnings)"
            for name, c in capped.items()
        )
        yield 1 / total, f"ground truth mesh: {self.gt.describe()}{note}"

        gt_result = yield from self._judge_ground_truth(total)
        if self.options.cycles:
            yield from self._cycles_step(total, gt_result)
        yield from self._method_steps(total, plan)
        self.results.seconds = time.perf_counter() - start
        self.results.complete = True
        self.results.warnings = self.log.texts()
        self._write_report()
        report.write_results(self.out_dir, self.results)
        yield 1.0, f"report written: {self.out_dir / 'report.html'}"

    def _judge_ground_truth(self, total: int) -> Iterator[tuple[float, str]]:
        """Render the mesh (shaded as the preview shades), the exact references, the mesh against them;
        returns the mesh's buffers."""
        gt_result = ground_truth.render_ground_truth(self.gt, self.view)
        # The image test compares like with like: the mesh's hits in the preview's own shading.
        gt_result.color = ground_truth.preview_shading(self.gt, gt_result, self.view)
        self.gt_result = gt_result
        self.shell_ids = offscreen.render_shell_ids(self.surfaces, self.view, MethodSettings())
        self.ref = self._reference(self.shell_ids)
        started = time.perf_counter()
        self.curved_ref = self._curved_reference()
        if self.curved_ref is not None:
            yield 1 / total, f"exact reference of the curved surfaces: {time.perf_counter() - started:.1f} s"
        gt_ref, _ = comparison.compare_buffers(
            _buffers(gt_result), self._reference_for(gt_result), self.infos
        )
        gt_times = ground_truth.time_ground_truth(
            self.gt, self.view, repeats=max(self.options.repeats // 2, 1)
        )
        images.write_png(self.out_dir / "ground_truth.png", gt_result.color)
        images.write_exr(
            self.out_dir / "ground_truth_depth.exr", np.where(gt_result.mask, gt_result.view_depth, np.nan)
        )
        self.results = self._new_results(gt_ref, gt_times)
        yield (
            2 / total,
            (
                f"ground truth rendered; against the exact reference: p99 uv error "
                f"{gt_ref['uv_error_texels']['p99']:.3g} texels"
            ),
        )

        return gt_result

    def _new_results(self, gt_ref: dict, gt_times: list[float]) -> Results:
        """The results as far as the ground truth: the scene, the backend, each surface's model, the mesh."""
        return Results(
            scene=self.scene.name,
            camera=self.camera.name,
            width=self.view.width,
            height=self.view.height,
            backend=gpu.platform.backend_type_get(),
            renderer=gpu.platform.renderer_get(),
            blender=bpy.app.version_string,
            fail_threshold=comparison.FAIL_THRESHOLD,
            fail_percent=comparison.FAIL_PERCENT,
            automatic_costs={"source": cost_calibration.apply_saved(), "costs": method_choice.sample_costs()},
            surfaces=[s.name for s in self.surfaces],
            # How each surface is drawn: the flat march (every face affine) or Blender's curved surface
            # face by face, with how many of its faces are curved (core/curved_shell.py).
            surface_models={
                s.name: (
                    {"model": "curved", **s.curved.stats()}
                    if s.curved is not None
                    else {"model": "flat", "faces": s.shell.triangle_count}
                )
                for s in self.surfaces
            },
            ground_truth=GroundTruthResult(
                triangles=self.gt.triangles,
                levels=self.gt.levels,
                build_seconds=self.gt.build_seconds,
                time_ms=1000 * statistics.median(gt_times),
                texels_per_segment=self.options.texels_per_segment,
                needed_levels=self.gt.needed_levels,
                coarser_than_asked=self.gt.coarser_than_asked(),
                texel_lattice=[name for name in self.gt.levels if self.gt.is_aligned(name)],
                vs_reference=gt_ref,
                image="ground_truth.png",
                depth="ground_truth_depth.exr",
            ),
            methods=[],
            cycles={},
            warnings=self.log.texts(),
        )

    def _cycles_step(self, total: int, gt_result) -> Iterator[tuple[float, str]]:
        """Cycles' own render of the surfaces as a per-pixel judge, and the mesh against it."""
        from . import cycles_reference

        width, height = self.view.width, self.view.height
        size = (
            max(int(width * self.options.cycles_scale), 16),
            max(int(height * self.options.cycles_scale), 16),
        )
        # Said before the render: it blocks, and Esc in the UI is not seen until it ends.
        yield (
            2 / total,
            (
                f"Cycles reference: rendering {size[0]}x{size[1]} at {self.options.cycles_samples} "
                "samples (Ctrl-C stops it)"
            ),
        )
        try:
            info, self.cycles_passes = cycles_reference.render(
                self.scene,
                self.camera,
                self.out_dir / "cycles.png",
                size,
                self.options.cycles_samples,
                objects=self.objects,
                view_layer=self.view_layer,
                # The surfaces' pixels at Cycles' size bound how finely it may dice.
                pixel_size=cycles_reference.pixel_size_for(
                    int(np.count_nonzero(gt_result.mask) * size[0] * size[1] / (width * height))
                ),
            )
            self.cycles_view = (
                self.view
                if size == (width, height)
                else scene_reading.camera_view(self.depsgraph, self.camera, *size)
            )
            gt_cycles = (
                gt_result
                if self.cycles_view is self.view
                else ground_truth.render_ground_truth(self.gt, self.cycles_view)
            )
            # Occlusion edges: a depth break larger than the thinnest surface's displacement range.
            jump = min(surface.thickness for surface in self.infos)
            self.cycles_edges = cycles_compare.occlusion_edges(
                self.cycles_passes.view_depth, self.cycles_passes.mask, jump
            )
            self.results.ground_truth.vs_cycles, _ = self._vs_cycles(gt_cycles)
            self.results.cycles = info
            message = (
                f"Cycles reference: {info['seconds']:.1f} s at {size[0]}x{size[1]}; the ground truth mesh "
                f"against it: depth p99 {self.results.ground_truth.vs_cycles['depth_p99_pct']:.3g}% of the "
                "displacement range"
            )
        except cycles_reference.CyclesUnavailable as error:
            self.results.cycles = {"skipped": str(error)}
            self.log.warning(f"Cycles reference skipped: {error}")
            message = f"Cycles reference skipped: {error}"
        yield 3 / total, message

    def _method_steps(self, total: int, plan) -> Iterator[tuple[float, str]]:
        """Render and judge every method of the plan, a step each."""
        done = total - len(plan) - 1
        for entry in plan:
            row = self._run_method(entry)
            self.results.methods.append(row)
            done += 1
            yield (
                done / total,
                (
                    f"{entry.family} ({entry.setting}): {row.time_ms:.3g} ms, p99 "
                    f"{row.p99_vs_reference:.3g} texels vs exact, "
                    f"{row.vs_ground_truth['uv_error_texels']['p99']:.3g} vs mesh"
                ),
            )

    def _settings(self, entry: PlanEntry) -> MethodSettings:
        if entry.method_id != methods.AUTOMATIC:
            return MethodSettings(method_id=entry.method_id, **entry.params)
        # The Automatic method: what it picks for the camera's view of these surfaces, as the viewport does.
        return method_choice.automatic_settings(self.surfaces, self.view, entry.params)

    def _vs_cycles(self, result: offscreen.RenderResult) -> tuple[dict, np.ndarray]:
        """A render at Cycles' view judged against Cycles' passes (results.json's vs_cycles: Cycles' occlusion
        edges left out of the error statistics, and the p99s on every pixel too), and its depth error map
        (fraction of the displacement range).  Cycles' Normal pass faces the viewer: the render's normals are
        turned so too."""
        eye = np.linalg.inv(np.asarray(self.cycles_view.view_matrix, np.float64))[:3, 3]
        n = np.asarray(result.normal, np.float64)
        away = np.sum(n * (eye - np.asarray(result.position, np.float64)), axis=-1) < 0
        ours = dataclasses.replace(_buffers(result), normal=np.where(away[..., None], -n, n))
        every, _ = comparison.compare_buffers(ours, self.cycles_passes, self.infos)
        fig, err = comparison.compare_buffers(
            ours, self.cycles_passes, self.infos, exclude=self.cycles_edges, error_map="depth"
        )
        return comparison.cycles_row(fig, every, int(np.count_nonzero(self.cycles_edges))), err

    def _run_method(self, entry: PlanEntry) -> MethodResult:
        settings = self._settings(entry)
        result = offscreen.render(self.surfaces, self.view, settings)
        times = offscreen.time_frames(
            self.surfaces, self.view, settings, repeats=self.options.repeats, warmup=1
        )
        vs_gt, err_gt = comparison.compare_buffers(_buffers(result), _buffers(self.gt_result), self.infos)
        vs_ref, _ = comparison.compare_buffers(_buffers(result), self._reference_for(result), self.infos)
        vs_cycles, err_cycles = {}, None
        if self.cycles_passes is not None:
            at_cycles = (
                result
                if self.cycles_view is self.view
                else offscreen.render(self.surfaces, self.cycles_view, settings)
            )
            vs_cycles, err_cycles = self._vs_cycles(at_cycles)
            cycles_mismatch = at_cycles.mask ^ self.cycles_passes.mask
            cycles_shown = at_cycles.mask | self.cycles_passes.mask
        slug = entry.slug
        out = self.out_dir
        files = {
            "color": f"{slug}.png",
            "depth": f"{slug}_depth.exr",
            "error": f"{slug}_error.exr",
            "fetches": f"{slug}_fetches.exr",
            "iterations": f"{slug}_iterations.exr",
            "diff": f"{slug}_diff.png",
            "sheet": f"{slug}_sheet.png",
        }
        if err_cycles is not None:
            files["cycles_error"] = f"{slug}_cycles_error.exr"
        images.write_png(out / files["color"], result.color)
        images.write_exr(out / files["depth"], np.where(result.mask, result.view_depth, np.nan))
        images.write_exr(out / files["error"], err_gt)
        images.write_exr(out / files["fetches"], result.fetches)
        images.write_exr(out / files["iterations"], result.iterations)
        if err_cycles is not None:
            images.write_exr(out / files["cycles_error"], err_cycles)
        test = images.image_test(result.color, self.gt_result.color, out / files["diff"])
        test["shading"] = IMAGE_TEST_SHADING
        mismatch = result.mask ^ self.gt_result.mask
        fetch_max = max(
            float(np.percentile(result.fetches[result.mask], 99)) if result.mask.any() else 1.0, 1.0
        )
        scale = self.options.error_scale
        panels = [
            (sheet_title(entry), result.color),
            ("subdivided mesh (truth)", self.gt_result.color),
            (
                "uv error vs mesh",
                images.colormap(err_gt, scale, result.mask | self.gt_result.mask, mismatch),
            ),
            ("height fetches per pixel", images.colormap(result.fetches, fetch_max, result.mask)),
        ]
        bars = {2: (scale, "texels"), 3: (round(fetch_max), STEP_HEATMAP_UNIT)}
        if err_cycles is not None:
            panels.append(
                (
                    "depth error vs Cycles",
                    images.colormap(
                        100.0 * err_cycles, CYCLES_DEPTH_SCALE_PCT, cycles_shown, cycles_mismatch
                    ),
                )
            )
            bars[4] = (CYCLES_DEPTH_SCALE_PCT, "% of range")
        drawn = images.sheet(out / files["sheet"], panels, bars=bars)
        if not drawn["labels"]:
            self.log.add(WARNING, "no font for sheet labels", once=True)
        return MethodResult(
            method=entry.family,
            method_id=entry.method_id,
            setting=entry.setting,
            params=entry.params,
            label=settings.label(),
            time_ms=1000 * statistics.median(times),
            times_ms=[1000 * t for t in times],
            backend=gpu.platform.backend_type_get(),
            fetches_per_pixel=result.fetches_per_pixel(),
            iterations_per_pixel=float(result.iterations[result.mask].mean()) if result.mask.any() else 0.0,
            vs_ground_truth=vs_gt,
            vs_reference=vs_ref,
            vs_cycles=vs_cycles,
            image_test=test,
            files=files,
            chosen_by=settings.chosen_by,
        )

    def _write_report(self) -> None:
        points = [
            {"method": r.method, "setting": r.setting, "time_ms": r.time_ms, "error": r.p99_vs_reference}
            for r in self.results.rows
        ]
        svg = report.speed_error_svg(
            points, title=f"Speed vs error · {self.view.width}x{self.view.height} · {self.results.backend}"
        )
        (self.out_dir / "speed_error.svg").write_text(svg, encoding="utf-8")
        (self.out_dir / "report.html").write_text(report.report_html(self.results), encoding="utf-8")

    def run(self, progress=print) -> Results:
        """Run every step (background mode and the command line), reporting each with `progress(text)`."""
        for fraction, message in self.steps():
            progress(f"[{fraction * 100:5.1f}%] {message}")
        return self.results


def run_all(scene: bpy.types.Scene, options: BakeOptions, progress=print) -> Results:
    """BakeJob(scene, options).run(progress): the results of a whole bake."""
    return BakeJob(scene, options).run(progress)
