# SPDX-License-Identifier: GPL-3.0-or-later
"""Python work per viewport frame while the artist works: still and orbiting views, edits, many objects.

    .venv-5.2/bin/python bench/viewport_python_cost.py [--out bench/results/viewport_cost.json] [--readme]

Every object carries one height-mapped material set as an artist would: Displacement Only (a new
material's Bump Only previews as bump, no search and no pick) with the panel's default method,
Automatic, over a 256^2 map.  Meshes: flat planes (the per-triangle march) and smooth UV spheres 32x16
(the curved march); 1, 10 and 100 objects, each with its own mesh data or all sharing one; laid out in
a grid the camera sees whole.

``draw_view`` is called into an 8 x 8 offscreen target, so GPU time is negligible and what is measured
is the Python side: syncing the caches with the scene, the Automatic method's pick, grouping and
issuing the passes.  Per case:

* the first frame (building shells, uploading textures, compiling shaders) is reported apart, and so is
  the frame that takes the pick once the map's profile is ready (the worker thread's seconds are waited
  out, not timed: the viewport draws the exact fallback meanwhile);
* still: the same view drawn again and again; orbiting: the camera turns one degree per frame about
  the scene's centre, so every frame is a view change; medians, the slowest frame, and the part of
  each frame spent in the Automatic pick (``viewport.pick_seconds``);
* the edit case: a smooth 32k-face sphere whose vertices move (one row of them, 1% outwards) between
  frames: the frame after the edit and the time until its preview is the edited mesh's (the scene
  cache says when no build is pending), whatever the curved shell builder does today.

``--readme`` rewrites README.md between <!-- viewport:begin --> and <!-- viewport:end --> from the
results file (``--readme-only`` does so without measuring).  The README's table is joined from cases run
one at a time, each just after the same case on the code before issue 20 (this file and
bake/height_materials.py, which builds its scenes, copied into a worktree of that commit), so both see the
same load on the shared cores:

    --readme-only --join after_*.json edit.json --join-before before_*.json --before-label "..."
"""

from __future__ import annotations

import argparse
import inspect
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import pkgroot  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SIZE = 8
MAP_SIZE = 256
# The targets (Python per frame, medians): orbiting and still views, ms.
TARGETS = {
    ("orbit", "plane", 10): 1.0,
    ("orbit", "sphere", 10): 2.0,
    ("orbit", "plane", 100): 10.0,
    ("orbit", "sphere", 100): 10.0,
    ("still", "plane", 10): 0.5,
    ("still", "sphere", 10): 0.5,
}
SLOW_CALL_MS = 50.0  # no draw-callback call over this after the first frame


def _setup():
    pkgroot.ensure()
    import bpy
    import gpu
    import numpy as np
    import pixel_displacement
    from pixel_displacement.bake import height_materials
    from pixel_displacement.core import camera, height_maps
    from pixel_displacement.render import choice_profiles, gpu_context, gpu_resources, scene_cache, viewport

    return {
        "bpy": bpy,
        "gpu": gpu,
        "np": np,
        "addon": pixel_displacement,
        "camera": camera,
        "height_maps": height_maps,
        "height_materials": height_materials,
        "choice_profiles": choice_profiles,
        "gpu_context": gpu_context,
        "gpu_resources": gpu_resources,
        "scene_cache": scene_cache,
        "viewport": viewport,
    }


def _material(m):
    image = m["height_materials"].height_image(
        "height", m["height_maps"].make("rock_noise", MAP_SIZE), pack=False
    )
    mat = m["height_materials"].displacement_material(
        "mat", image, 0.05
    )  # Displacement Only: relief, no bump
    assert mat.pixel_displacement.method == "AUTO", "the panel's default method is Automatic"
    return mat


def _mesh(m, kind: str, name: str, segments: int = 32, rings: int = 16):
    bpy = m["bpy"]
    if kind == "plane":
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata([(-0.4, -0.4, 0), (0.4, -0.4, 0), (0.4, 0.4, 0), (-0.4, 0.4, 0)], [], [(0, 1, 2, 3)])
        uv = mesh.uv_layers.new(name="UVMap")
        for loop, coord in zip(mesh.loops, [(0, 0), (1, 0), (1, 1), (0, 1)]):
            uv.data[loop.index].uv = coord
        return mesh
    bpy.ops.mesh.primitive_uv_sphere_add(segments=segments, ring_count=rings, radius=0.4)
    obj = bpy.context.active_object
    mesh = obj.data
    mesh.name = name
    mesh.shade_smooth()
    bpy.data.objects.remove(obj)
    return mesh


def build_scene(m, kind: str, count: int, shared: bool) -> int:
    """``count`` objects of ``kind`` in a grid; returns the grid's side."""
    bpy, np = m["bpy"], m["np"]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mat = _material(m)
    side = int(np.ceil(np.sqrt(count)))
    first = None
    for i in range(count):
        if shared and first is not None:
            mesh = first
        else:
            mesh = _mesh(m, kind, f"{kind}{i}")
            mesh.materials.append(mat)
        first = first or mesh
        obj = bpy.data.objects.new(f"{kind}{i}", mesh)
        obj.location = (i % side - (side - 1) / 2, i // side - (side - 1) / 2, 0.0)
        bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.update()
    return side


class _TimedBatch:
    """A GPUBatch whose draw is timed: on llvmpipe a draw call runs the vertex stage and binning on the
    calling thread, the driver's CPU work (a GPU takes the same call in microseconds)."""

    seconds = 0.0

    def __init__(self, batch) -> None:
        self.batch = batch

    def draw(self, shader) -> None:
        start = time.perf_counter()
        self.batch.draw(shader)
        _TimedBatch.seconds += time.perf_counter() - start


def _time_draw_calls(gpu_resources) -> None:
    for name in ("shell_batch", "curved_batch"):
        real = getattr(gpu_resources, name)
        if getattr(real, "_timed", False):
            continue

        def timed(*args, _real=real, **kwargs):
            return _TimedBatch(_real(*args, **kwargs))

        timed._timed = True
        setattr(gpu_resources, name, timed)


class _PickClock:
    """Seconds spent in the viewport's Automatic pick and in draw calls, read around each frame."""

    def __init__(self, viewport) -> None:
        self.viewport = viewport

    def read(self) -> tuple[float, float]:
        return float(self.viewport.stats().get("pick_seconds", 0.0)), _TimedBatch.seconds


def _frames(draw, views, clock: _PickClock, interval: float) -> tuple[list[float], list[tuple[float, float]]]:
    frames, parts = [], []
    for view_matrix in views:
        pick, calls = clock.read()
        start = time.perf_counter()
        draw(view_matrix, interval)
        frames.append((time.perf_counter() - start) * 1e3)
        pick_after, calls_after = clock.read()
        parts.append(((pick_after - pick) * 1e3, (calls_after - calls) * 1e3))
    return frames, parts


def _summary(frames: list[float], parts: list[tuple[float, float]]) -> dict:
    picks = [p for p, _ in parts]
    python = [f - c for f, (_, c) in zip(frames, parts)]
    return {
        "frame_ms_median": statistics.median(frames),
        "frame_ms_max": max(frames),
        "python_ms_median": statistics.median(python),  # the frame less its draw calls (driver work)
        "python_ms_max": max(python),
        "draw_calls_ms_median": statistics.median(c for _, c in parts),
        "pick_ms_median": statistics.median(picks),
        "pick_ms_mean": statistics.fmean(picks),  # amortised: a held-back pick costs nothing that frame
        "pick_ms_max": max(picks),
        "frames": len(frames),
    }


def measure(m, kind: str, count: int, shared: bool, repeats: int) -> dict:
    bpy, camera, viewport = m["bpy"], m["camera"], m["viewport"]
    side = build_scene(m, kind, count, shared)
    viewport.free_all()
    m["gpu_resources"].free_all()
    distance = 1.2 * side + 2.0
    projection = camera.perspective(60, 1.0, 0.1, 1000.0)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    target = m["gpu"].types.GPUOffScreen(SIZE, SIZE)
    navigation = getattr(viewport, "NAVIGATION_PICK_INTERVAL", 0.0)
    # The code before issue 20 (a baseline run from an older tree) took no pick_interval.
    takes_interval = "pick_interval" in inspect.signature(viewport.draw_view).parameters

    def view_at(azimuth: float):
        return camera.look_at(camera.orbit_eye((0, 0, 0), distance, 55, azimuth), (0, 0, 0))

    drawn = [0]

    def draw(view_matrix, interval: float) -> None:
        extra = {"pick_interval": interval} if takes_interval else {}
        drawn[0] = viewport.draw_view(
            view_matrix, projection, (SIZE, SIZE), depsgraph, target=target, **extra
        )

    clock = _PickClock(viewport)
    still = view_at(-90.0)
    start = time.perf_counter()
    draw(still, navigation)
    target.texture_color.read()
    first = (time.perf_counter() - start) * 1e3
    m["choice_profiles"].wait()  # the worker's seconds: the fallback was drawn meanwhile
    (profiled_ms,), _ = _frames(draw, [still], clock, navigation)
    rebuilds = viewport.stats()["rebuilds"]
    # Interleaved rounds: still, orbiting as the draw callback picks (NAVIGATION_PICK_INTERVAL) and
    # orbiting with a pick for every view, so a noisy neighbour hits all three alike.
    runs = {"still": ([], []), "orbit": ([], []), "orbit_every_view": ([], [])}
    azimuth = -90.0
    rounds = 3
    per_round = max(repeats // rounds, 1)
    for _ in range(rounds):
        for name, interval in (("still", navigation), ("orbit", navigation), ("orbit_every_view", 0.0)):
            if name == "still":
                views = [still] * per_round
            else:
                views = [view_at(azimuth + 1.0 + i) for i in range(per_round)]
                azimuth += per_round
            f, p = _frames(draw, views, clock, interval)
            runs[name][0].extend(f)
            runs[name][1].extend(p)
            draw(still, 0.0)  # back to the still view, picked for it
    target.texture_color.read()
    assert viewport.stats()["rebuilds"] == rebuilds, "an unchanged scene rebuilt something"
    target.free()
    row = {
        "mesh": kind,
        "objects": count,
        "shared_mesh": shared,
        "drawn": drawn[0],
        "first_frame_ms": first,
        "profiled_frame_ms": profiled_ms,
        **{name: _summary(*values) for name, values in runs.items()},
    }
    row["pick_us_per_object_per_view"] = 1e3 * row["orbit_every_view"]["pick_ms_mean"] / count
    row["pick_us_per_object_amortised"] = 1e3 * row["orbit"]["pick_ms_mean"] / count
    return row


def measure_edit(m, faces: int, edits: int, timeout_s: float = 300.0) -> dict:
    """Move vertices of a smooth ``faces``-face sphere; the frame after each edit and the time to its preview."""
    bpy, np, camera, viewport, scene_cache = m["bpy"], m["np"], m["camera"], m["viewport"], m["scene_cache"]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mat = _material(m)
    rings = int(round((faces / 2) ** 0.5))
    mesh = _mesh(m, "sphere", "edit", segments=2 * rings, rings=rings)
    mesh.materials.append(mat)
    obj = bpy.data.objects.new("edit", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.update()
    viewport.free_all()
    m["gpu_resources"].free_all()
    view_matrix = camera.look_at(camera.orbit_eye((0, 0, 0), 2.0, 55, -90), (0, 0, 0))
    projection = camera.perspective(60, 1.0, 0.1, 1000.0)
    target = m["gpu"].types.GPUOffScreen(SIZE, SIZE)

    # As the draw callback draws: re-picks at most every NAVIGATION_PICK_INTERVAL, big meshes built on the
    # worker (each where this tree has it).
    parameters = inspect.signature(viewport.draw_view).parameters
    extra = {}
    if "pick_interval" in parameters:
        extra["pick_interval"] = viewport.NAVIGATION_PICK_INTERVAL
    if "build_in_background" in parameters:
        extra["build_in_background"] = True

    def draw() -> None:
        viewport.draw_view(
            view_matrix,
            projection,
            (SIZE, SIZE),
            bpy.context.evaluated_depsgraph_get(),
            target=target,
            **extra,
        )

    def pending() -> int:
        return int(scene_cache.stats().get("pending_builds", 0))

    start = time.perf_counter()
    draw()
    first = (time.perf_counter() - start) * 1e3
    first_calls = []
    while pending():
        time.sleep(0.01)
        t = time.perf_counter()
        draw()
        first_calls.append((time.perf_counter() - t) * 1e3)
    first_ready = (time.perf_counter() - start) * 1e3
    m["choice_profiles"].wait()
    draw()
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    row = np.flatnonzero(np.abs(co[:, 2] - np.median(np.unique(np.round(co[:, 2], 6)))) < 1e-4)
    after, after_python, ready, calls, calls_python, depsgraph_ms = [], [], [], [], [], []
    for i in range(edits):
        co[row] *= 1.01 if i % 2 == 0 else 1 / 1.01
        mesh.vertices.foreach_set("co", co.reshape(-1))
        mesh.update()
        rebuilds = viewport.stats()["rebuilds"]
        start = time.perf_counter()
        bpy.context.evaluated_depsgraph_get()  # Blender's own evaluation of the edited mesh, timed apart
        drawn_at = time.perf_counter()
        depsgraph_ms.append((drawn_at - start) * 1e3)
        in_draw_calls = _TimedBatch.seconds
        draw()
        after.append((time.perf_counter() - drawn_at) * 1e3)
        after_python.append(after[-1] - (_TimedBatch.seconds - in_draw_calls) * 1e3)
        assert viewport.stats()["rebuilds"] > rebuilds, "the edit was not seen"
        while pending() and time.perf_counter() - start < timeout_s:
            time.sleep(0.01)
            t, in_draw_calls = time.perf_counter(), _TimedBatch.seconds
            draw()
            calls.append((time.perf_counter() - t) * 1e3)
            calls_python.append(calls[-1] - (_TimedBatch.seconds - in_draw_calls) * 1e3)
        ready.append((time.perf_counter() - start) * 1e3)
    target.free()
    return {
        "faces": len(mesh.polygons),
        "first_frame_ms": first,
        "first_ready_ms": first_ready,
        "edit_frame_ms_median": statistics.median(after),  # the draw call after the edit
        "edit_depsgraph_ms_median": statistics.median(depsgraph_ms),
        "edit_frame_python_ms_median": statistics.median(after_python),  # less the draw calls
        "edit_ready_ms_median": statistics.median(ready),
        "slowest_pending_call_ms": max(calls, default=0.0),  # after an edit, until its preview landed
        "slowest_pending_call_python_ms": max(calls_python, default=0.0),  # less its draw calls
        "slowest_first_pending_call_ms": max(first_calls, default=0.0),
        "inline_build_triangles": getattr(scene_cache, "INLINE_BUILD_TRIANGLES", 0) if extra else 0,
        "edits": edits,
    }


# ---- Report ------------------------------------------------------------------------------------------------


def _verdict(value: float, limit: float) -> str:
    return f"{value:.2f} ms, {'met' if value <= limit else 'missed'}"


def _target_line(doc: dict) -> list[str]:
    lines = []
    for (view, kind, count), limit in TARGETS.items():
        rows = [r for r in doc["rows"] if r["mesh"] == kind and r["objects"] == count]
        if not rows:
            continue
        frame = max(r[view]["frame_ms_median"] for r in rows)
        python = max(r[view]["python_ms_median"] for r in rows)
        was = [
            b[view]["frame_ms_median"]
            for b in doc.get("before", {}).get("rows", [])
            if b["mesh"] == kind and b["objects"] == count
        ]
        lines.append(
            f"- {view}, {count} {kind}s, <= {limit:g} ms: whole frame {_verdict(frame, limit)}; "
            f"less the draw calls {_verdict(python, limit)}"
            + (f" (whole frame before: {max(was):.2f} ms, {max(was) / frame:.1f}x this)" if was else "")
        )
    slow = [
        (
            r[v]["frame_ms_max"],
            f"{r['objects']} {r['mesh']}s, {'shared' if r['shared_mesh'] else 'unique'}, {v}",
        )
        for r in doc["rows"]
        for v in ("still", "orbit")
    ]
    if doc.get("edit"):
        slow.append((doc["edit"]["edit_frame_ms_median"], "the frame after an edit"))
        if "slowest_pending_call_ms" in doc["edit"]:
            slow.append((doc["edit"]["slowest_pending_call_ms"], "a frame while an edit's shell was built"))
    worst, where = max(slow)
    verdict = "met" if worst <= SLOW_CALL_MS else "missed"
    lines.append(
        f"- no call over {SLOW_CALL_MS:g} ms after the first frame: slowest {worst:.1f} ms ({where}), {verdict}"
    )
    picks = [r["pick_us_per_object_amortised"] for r in doc["rows"]]
    if picks:
        worst = max(picks)
        lines.append(
            f"- the pick, <= 100 us per object amortised while orbiting: worst {worst:.0f} us, "
            f"{'met' if worst <= 100 else 'missed'}"
        )
    return lines


def _before(doc: dict, r: dict) -> str:
    """The same case in the baseline run (the code before issue 20), still and orbiting frames."""
    for b in doc.get("before", {}).get("rows", []):
        if (b["mesh"], b["objects"], b["shared_mesh"]) == (r["mesh"], r["objects"], r["shared_mesh"]):
            return f" {b['still']['frame_ms_median']:.2f} / {b['orbit']['frame_ms_median']:.2f} ms |"
    return " - |"


def table(doc: dict) -> str:
    before = "before" in doc
    lines = [
        "| mesh | objects | mesh data | first frame | still: frame / less draw calls | "
        "orbiting: frame / less draw calls | orbiting: pick per frame | pick per object, every view | "
        "slowest frame |" + (" before: still / orbiting frame |" if before else ""),
        "|---|---:|---|---:|---:|---:|---:|---:|---:|" + ("---:|" if before else ""),
    ]
    for r in doc["rows"]:
        slowest = max(r[v]["frame_ms_max"] for v in ("still", "orbit"))
        lines.append(
            f"| {'plane' if r['mesh'] == 'plane' else 'smooth UV sphere 32x16'} | {r['objects']} | "
            f"{'shared' if r['shared_mesh'] else 'one each'} | {r['first_frame_ms']:.0f} ms | "
            f"{r['still']['frame_ms_median']:.2f} / {r['still']['python_ms_median']:.2f} ms | "
            f"{r['orbit']['frame_ms_median']:.2f} / {r['orbit']['python_ms_median']:.2f} ms | "
            f"{r['orbit']['pick_ms_mean']:.3f} ms | {r['pick_us_per_object_per_view']:.0f} us | {slowest:.1f} ms |"
            + (_before(doc, r) if before else "")
        )
    out = "\n".join(lines) + "\n"
    out += (
        "\nStill: one view drawn again. Orbiting: one degree per frame, the Automatic method re-picking at "
        f"most every {doc['pick_interval_s']:g} s while the view moves, as the draw callback does (pick per "
        "frame: the mean, amortised). Pick per object, every view: the same orbit with a pick for every "
        "view, divided by the objects. Less draw calls: the frame less the time inside GPUBatch.draw, which "
        "on llvmpipe runs the vertex stage and binning on the calling thread (a GPU driver queues the call). "
        "Slowest frame: still and orbiting, after the first."
        + (
            f" Before: the same benchmark run on {doc['before']['source']} (every view change re-picked every "
            "object; still frames drew one group per object).\n"
            if before
            else "\n"
        )
    )
    edit = doc.get("edit")
    if edit:
        out += (
            f"\nEdit: a smooth sphere of {edit['faces']} faces, one row of vertices moved between frames "
            f"({edit['edits']} edits, medians): the frame after the edit {edit['edit_frame_ms_median']:.0f} ms"
            + (
                f" ({edit['edit_frame_python_ms_median']:.0f} ms less its draw calls; Blender's own evaluation "
                f"of the edited mesh included: it runs when the draw reads the mesh, "
                f"{edit['edit_depsgraph_ms_median']:.1f} ms were spent in evaluated_depsgraph_get before it)"
                if "edit_depsgraph_ms_median" in edit
                else ""
            )
            + ", "
            f"the edited preview after {edit['edit_ready_ms_median']:.0f} ms (first frame "
            f"{edit['first_frame_ms']:.0f} ms, its preview after {edit['first_ready_ms']:.0f} ms)"
            + (
                f"; drawn as the draw callback draws (the shells of meshes over "
                f"{edit['inline_build_triangles']} triangles built on a worker thread, the surface built last "
                f"drawn meanwhile), the slowest frame while an edit's shell was built took "
                f"{edit['slowest_pending_call_ms']:.0f} ms (the one that installs it, uploading its batches; "
                f"{edit['slowest_pending_call_python_ms']:.0f} ms less its draw calls), "
                f"{edit['slowest_first_pending_call_ms']:.0f} ms while the first was"
                if edit.get("inline_build_triangles")
                else ""
            )
            + ".\n"
        )
    return out + "\nTargets (the issue's, medians):\n\n" + "\n".join(_target_line(doc)) + "\n"


def update_readme(path: Path, doc: dict, source: str) -> None:
    pkgroot.ensure()  # --readme-only measures nothing and has not set the package up
    from pixel_displacement.bench import readme_section

    body = (
        f"Generated by `bench/viewport_python_cost.py --readme` from `{source}`; do not edit by hand. "
        f"Python per frame of `viewport.draw_view` into an {doc['target'][0]}x{doc['target'][1]} target "
        f"(GPU time negligible), Displacement Only, method Automatic, a {doc['map_size']}^2 map, "
        f"{doc['repeats']} frames per view (medians); backend: {doc['gpu']} (llvmpipe shares the CPU with "
        "the Python it times).\n\n" + table(doc)
    )
    readme_section.write_section(path, "viewport", body)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default_out = ROOT / "bench" / "results" / "viewport_cost.json"
    parser.add_argument("--out", type=Path, default=default_out)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--counts", type=int, nargs="*", default=[1, 10, 100])
    parser.add_argument("--meshes", nargs="*", default=["plane", "sphere"])
    parser.add_argument("--sharing", nargs="*", default=["unique", "shared"])
    parser.add_argument("--edit-faces", type=int, default=32768, help="0: no edit case")
    parser.add_argument("--edits", type=int, default=3)
    parser.add_argument("--readme", action="store_true", help="rewrite README.md's table from --out")
    parser.add_argument(
        "--before", type=Path, help="a results file of this benchmark run on older code, kept as the baseline"
    )
    parser.add_argument("--before-label", default="the code before issue 20")
    parser.add_argument(
        "--join",
        type=Path,
        nargs="*",
        help="with --readme-only: results files (one case each, e.g. run alternately with --before's code) "
        "joined into --out, rows in order, the edit case from whichever has one; --before files likewise",
    )
    parser.add_argument("--join-before", type=Path, nargs="*", default=[])
    parser.add_argument("--readme-only", action="store_true", help="only rewrite the table, no measuring")
    args = parser.parse_args(argv)
    source = (
        str(args.out.resolve().relative_to(ROOT))
        if args.out.resolve().is_relative_to(ROOT)
        else str(args.out)
    )
    if args.readme_only:
        if args.join:
            docs = [json.loads(p.read_text()) for p in args.join]
            doc = {**docs[0], "rows": [r for d in docs for r in d["rows"]]}
            doc["edit"] = next((d["edit"] for d in docs if d.get("edit")), None)
            if args.join_before:
                rows = [r for p in args.join_before for r in json.loads(p.read_text())["rows"]]
                doc["before"] = {"source": args.before_label, "rows": rows}
            args.out.write_text(json.dumps(doc, indent=2) + "\n")
        doc = json.loads(args.out.read_text())
        if args.before:
            doc["before"] = {"source": args.before_label, "rows": json.loads(args.before.read_text())["rows"]}
            args.out.write_text(json.dumps(doc, indent=2) + "\n")
        update_readme(ROOT / "README.md", doc, source)
        print(table(doc))
        return 0
    m = _setup()
    info = m["gpu_context"].ensure_gpu_context()
    m["addon"].register()
    _time_draw_calls(m["gpu_resources"])
    rows, edit = [], None
    try:
        for kind in args.meshes:
            for count in args.counts:
                for sharing in args.sharing:
                    if count == 1 and sharing == "shared":
                        continue  # one object shares with no one
                    row = measure(m, kind, count, sharing == "shared", args.repeats)
                    rows.append(row)
                    print(
                        f"{kind:6s} x{count:3d} {sharing:6s}: still {row['still']['frame_ms_median']:7.3f} ms, "
                        f"({row['still']['python_ms_median']:.3f} less draw calls), "
                        f"orbit {row['orbit']['frame_ms_median']:7.3f} ms ({row['orbit']['python_ms_median']:.3f}, "
                        f"pick {row['orbit']['pick_ms_mean']:.3f}), "
                        f"every view {row['orbit_every_view']['frame_ms_median']:7.3f} ms "
                        f"(pick {row['orbit_every_view']['pick_ms_mean']:.3f}), "
                        f"slowest {max(row['still']['frame_ms_max'], row['orbit']['frame_ms_max']):.1f} ms, "
                        f"first {row['first_frame_ms']:.0f} ms, drawn {row['drawn']}",
                        flush=True,
                    )
        if args.edit_faces:
            edit = measure_edit(m, args.edit_faces, args.edits)
            print(f"edit: {edit}", flush=True)
    finally:
        m["addon"].unregister()
    doc = {
        "gpu": str(info),
        "target": [SIZE, SIZE],
        "map_size": MAP_SIZE,
        "repeats": args.repeats,
        "pick_interval_s": getattr(m["viewport"], "NAVIGATION_PICK_INTERVAL", 0.0),
        "rows": rows,
        "edit": edit,
    }
    if args.before:
        doc["before"] = {"source": args.before_label, "rows": json.loads(args.before.read_text())["rows"]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(table(doc))
    if args.readme:
        update_readme(ROOT / "README.md", doc, source)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
