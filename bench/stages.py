# SPDX-License-Identifier: GPL-3.0-or-later
"""Where the time goes, against a true floor, and the classic loops against their textbook form.

    .venv-5.2/bin/python bench/stages.py            # 9 scenes at 960x540 (a few minutes on 2 cores)
    .venv-5.2/bin/python bench/stages.py --small    # 3 scenes at 480x270 (about a minute)

Every draw below is timed in the same interleaved rounds (each round draws
every setting of a scene once, after one warm-up frame each; medians kept),
into the same targets as the lean passes (colour and depth, fresh each frame,
cleared, synchronised by a one-pixel read-back):

- ``target+clear``: the targets allocated and cleared, nothing drawn.
- ``floor``: the base mesh drawn with one hardware-filtered fetch per pixel,
  as a plain textured material costs.  Every ratio is against it.
- ``shell raster``: the shell (cap, walls, and the floor where drawn) with a
  one-line fragment shader (the map-id pass): rasterisation and overdraw.
- ``PLAIN``: the shell with bump shading, shadow off: ray set-up, one
  bilinear height sample, the normal and shading (the fixed per-pixel cost).
- ``pass 1``: the interval grid's coarse pass alone.
- ``default``: pass 1 + the inner walk (cell walk, then max-mip) + shading (the exact default).
- ``interval + cell walk``: the same with the cell walk alone inside each interval.
- ``POM`` / ``RELIEF`` (the project's, fixed layers) and ``textbook POM`` /
  ``textbook relief``: one ``texture()`` fetch per layer, hardware filtered,
  on the base mesh in tangent space (LearnOpenGL's steep-parallax loop with
  its occlusion interpolation; relief adds a 5-step binary refinement), at
  the same layer counts.  Game settings: layers = mix(30, 8, cos(view angle
  to the normal)) for POM, mix(256, 64, ...) for relief, per scene from the
  camera's elevation (the textbook loop takes it per pixel).

Writes bench/results/stages.json and prints the tables the README quotes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

FLOOR_VERT = """
void main()
{
  v_uv = uv;
  v_world = pos;
  gl_Position = u_view_proj * vec4(pos, 1.0);
}
"""
FLOOR_FRAG = """
void main()
{
  out_color = vec4(texture(u_tex, v_uv).rrr, 1.0);
}
"""
# The textbook loop (LearnOpenGL, "Parallax Occlusion Mapping"), on a plane whose tangent frame is the world's
# (u along x, v along y, normal +z): depth = 1 - height, u_depth_scale in uv units per unit of depth.
TEXTBOOK_FRAG = """
void main()
{
  vec3 v = normalize(u_eye.xyz - v_world); /* towards the eye, tangent space = world here */
  float layers = mix(u_layers.y, u_layers.x, abs(v.z));
  float layer_depth = 1.0 / layers;
  vec2 delta = v.xy / v.z * u_depth_scale / layers;
  vec2 uv = v_uv;
  float depth = 0.0;
  float map_depth = 1.0 - texture(u_tex, uv).r;
  for (int i = 0; i < 1024 && depth < map_depth; ++i) {
    uv -= delta;
    map_depth = 1.0 - texture(u_tex, uv).r;
    depth += layer_depth;
  }
  if (u_layers.z > 0.5) {
    /* Relief: binary refinement between the last two layers. */
    vec2 step_uv = delta;
    float step_depth = layer_depth;
    for (int i = 0; i < 5; ++i) {
      step_uv *= 0.5;
      step_depth *= 0.5;
      if (depth < 1.0 - texture(u_tex, uv).r) {
        uv -= step_uv;
        depth += step_depth;
      }
      else {
        uv += step_uv;
        depth -= step_depth;
      }
    }
  }
  else {
    /* Occlusion mapping: interpolate between the last two layers. */
    vec2 prev = uv + delta;
    float after = map_depth - depth;
    float before = (1.0 - texture(u_tex, prev).r) - depth + layer_depth;
    uv = mix(uv, prev, after / (after - before));
  }
  out_color = vec4(texture(u_tex, uv).rrr, 1.0);
}
"""


# Each saving undone alone, to measure it (--undo): the code as it was before issue 15.
OLD_HEIGHT_CELL = """vec4 height_cell(ivec2 c, ivec2 size)
{
  return vec4(height_texel(c, size),
              height_texel(c + ivec2(1, 0), size),
              height_texel(c + ivec2(0, 1), size),
              height_texel(c + ivec2(1, 1), size));
}
"""
OLD_WRAP_INDEX = """int wrap_index(int i, int n)
{
  if (u_wrap == WRAP_REPEAT) {
    return i >= 0 ? i % n : (n - 1) - ((-1 - i) % n);
  }
  return clamp(i, 0, n - 1);
}
"""


def _replace_glsl_function(name: str, signature: str, old: str) -> None:
    from pixel_displacement.gpu_shaders import assemble

    original = assemble.read.__wrapped__

    def read(file: str) -> str:
        text = original(file)
        if file == name:
            start = text.index(signature)
            end = text.index("\n}\n", start) + 3
            text = text[:start] + old + text[end:]
        return text

    assemble.read = read


def _undo_floor() -> None:
    from pixel_displacement.render import passes

    set_culling = passes._set_culling
    passes._set_culling = lambda surface, frame: set_culling(surface, frame) or True  # always draw the floor


def _undo_constants() -> None:
    from pixel_displacement.render import passes

    passes.SPECIALISE_CONSTANTS = False


def _undo_lean_format() -> None:
    from pixel_displacement.render import offscreen

    offscreen.LEAN_FORMAT = offscreen.OUTPUT_FORMAT


UNDO = {
    "gather": lambda: _replace_glsl_function("lib_height.glsl", "vec4 height_cell(", OLD_HEIGHT_CELL),
    "modulo": lambda: _replace_glsl_function("lib_height.glsl", "int wrap_index(", OLD_WRAP_INDEX),
    "floor": _undo_floor,
    "constants": _undo_constants,
    "lean_format": _undo_lean_format,
}


def _import_package():
    sys.path.insert(0, os.fspath(ROOT / "tools"))
    import pkgroot

    pkgroot.ensure()
    import tempfile

    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="pixel_displacement_bench_"))
    import bpy  # noqa: F401  (gpu needs bpy loaded)


def game_layers(elevation_deg: float, lo: int, hi: int) -> int:
    """mix(hi, lo, cos(angle to the normal)) for a camera `elevation_deg` above a plane."""
    import math

    return int(round(hi + (lo - hi) * math.sin(math.radians(elevation_deg))))


def _arguments(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="3 scenes at 480x270 (a smoke run)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "stages.json")
    parser.add_argument(
        "--elevations", type=float, nargs="*", default=None, help="camera elevations (default 60 30 10)"
    )
    parser.add_argument("--readme", action="store_true", help="regenerate the README's stage table")
    parser.add_argument(
        "--against",
        metavar="COMMIT",
        default=None,
        help="also run this script as it was at COMMIT (a scratch worktree, same machine, same hour) and "
        "report what moved against that run; 'committed': the commit of the committed results",
    )
    parser.add_argument(
        "--undo",
        choices=sorted(UNDO),
        default=None,
        help="undo one saving of issue 15 (each is measured by undoing it alone)",
    )
    return parser.parse_args(argv)


class _Rig:
    """What every stage draws with: the target size, the floor's and the textbook shaders, the 2 x 2 plane
    at displacement 0 (z = 0, UV 0..1: two triangles) and a framebuffer draw read back in sync."""

    DEPTH_SCALE = 0.1  # Displace strength on the 2 x 2 plane: 0.05 uv per unit of (1 - height)

    def __init__(self, res: tuple[int, int], size: int) -> None:
        import numpy as np

        self.res, self.size = res, size
        self.floor_shader = self._shader(FLOOR_FRAG, [("MAT4", "u_view_proj")])
        self.textbook_shader = self._shader(
            TEXTBOOK_FRAG,
            [("MAT4", "u_view_proj"), ("VEC4", "u_eye"), ("VEC4", "u_layers"), ("FLOAT", "u_depth_scale")],
        )
        self.quad = np.array(
            [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float32
        )
        self.quad_uv = (self.quad[:, :2] + 1.0) / 2.0

    @staticmethod
    def _shader(frag: str, pushes: list[tuple[str, str]]):
        import gpu

        iface = gpu.types.GPUStageInterfaceInfo(f"pd_bench_iface_{len(frag)}")
        iface.smooth("VEC2", "v_uv")
        iface.smooth("VEC3", "v_world")
        info = gpu.types.GPUShaderCreateInfo()
        info.vertex_in(0, "VEC3", "pos")
        info.vertex_in(1, "VEC2", "uv")
        info.vertex_out(iface)
        for kind, name in pushes:
            info.push_constant(kind, name)
        info.sampler(0, "FLOAT_2D", "u_tex")
        info.fragment_out(0, "VEC4", "out_color")
        info.vertex_source(FLOOR_VERT)
        info.fragment_source(frag)
        return gpu.shader.create_from_info(info)

    def surface_of(self, map_name: str):
        """(the map's Surface on the plane, its height image as a hardware-filtered texture)."""
        import numpy as np
        from pixel_displacement.core import height_maps, heightfield
        from pixel_displacement.core import shell as shell_mod
        from pixel_displacement.core.surfaces import build_surface
        from pixel_displacement.render import gpu_resources

        raw = height_maps.make(map_name, self.size)
        field = heightfield.from_raw(raw, "REPEAT")
        surf, _ = build_surface(
            map_name,
            shell_mod.grid_mesh(1, 1),
            np.eye(4),
            field,
            midlevel=0.5,
            scale=self.DEPTH_SCALE,
            model="FACETED",
        )
        tex = gpu_resources.float_texture(field.normalized, "R32F")  # hardware filtered (linear, repeat)
        tex.filter_mode(True)
        tex.extend_mode("REPEAT")
        return surf, tex

    def frame(self, draw) -> None:
        from pixel_displacement.render import offscreen, passes

        colors, _depth, fb = offscreen._targets(self.res, 1, offscreen.LEAN_FORMAT)
        with fb.bind():
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            with passes.GPUState():
                draw()
        offscreen._sync_read(colors[0])

    def base_mesh_draw(self, shader, view, tex, pushes: dict):
        import numpy as np
        from gpu_extras.batch import batch_for_shader

        batch = batch_for_shader(shader, "TRIS", {"pos": self.quad, "uv": self.quad_uv})

        def draw():
            shader.bind()
            matrix = np.asarray(view.view_projection, dtype=np.float32).T.reshape(-1).tolist()
            shader.uniform_float("u_view_proj", matrix)
            for name, value in pushes.items():
                shader.uniform_float(name, value)
            shader.uniform_sampler("u_tex", tex)
            batch.draw(shader)

        return draw

    def textbook(self, view, tex, eye4, lo: int, hi: int, relief: bool):
        return lambda: self.frame(
            self.base_mesh_draw(
                self.textbook_shader,
                view,
                tex,
                {
                    "u_eye": eye4,
                    "u_layers": (float(lo), float(hi), 1.0 if relief else 0.0, 0.0),
                    "u_depth_scale": self.DEPTH_SCALE / 2.0,
                },
            )
        )


def _stage_draws(rig: _Rig, surf, tex, view, eye, pom_layers: int, relief_layers: int) -> dict:
    """Every stage of one scene as a draw to time, by name."""
    from pixel_displacement.core.records import MethodSettings
    from pixel_displacement.render import offscreen, passes

    eye4 = (*map(float, eye), 1.0)

    def method(settings: MethodSettings):
        return lambda: offscreen.time_frames([surf], view, settings, repeats=1, warmup=0)

    return {
        "target+clear": lambda: rig.frame(lambda: None),
        "floor": lambda: rig.frame(rig.base_mesh_draw(rig.floor_shader, view, tex, {})),
        "shell raster": lambda: rig.frame(lambda: passes.draw_ids_pass([surf], view, MethodSettings())),
        "PLAIN": method(MethodSettings(method_id="BUMP", shadow=False)),
        "pass 1": lambda: offscreen._sync_read(
            offscreen._run_interval_pass([surf], view, MethodSettings())[0]
        ),
        "default": method(MethodSettings()),
        "interval + cell walk": method(MethodSettings(inner="CELLS")),
        "MAXMIP": method(MethodSettings(method_id="MAXMIP")),
        "POM game": method(MethodSettings(method_id="POM", steps=pom_layers)),
        "textbook POM game": rig.textbook(view, tex, eye4, 8, 30, False),
        "POM 8": method(MethodSettings(method_id="POM", steps=8)),
        "POM 32": method(MethodSettings(method_id="POM", steps=32)),
        "textbook POM 8": rig.textbook(view, tex, eye4, 8, 8, False),
        "textbook POM 32": rig.textbook(view, tex, eye4, 32, 32, False),
        "RELIEF game": method(MethodSettings(method_id="RELIEF", steps=relief_layers, refine=5)),
        "textbook relief game": rig.textbook(view, tex, eye4, 64, 256, True),
    }


def _timed(draws: dict, repeats: int) -> dict[str, float]:
    """Median milliseconds of each draw, the draws interleaved in every round after one warm-up each."""
    for d in draws.values():
        d()  # warm-up (compiles, uploads, batches)
    times = {k: [] for k in draws}
    for _ in range(repeats):
        for k, d in draws.items():
            start = time.perf_counter()
            d()
            times[k].append(time.perf_counter() - start)
    return {k: statistics.median(v) * 1e3 for k, v in times.items()}


def _digests(surf, view, pom_layers: int) -> dict[str, str]:
    """What each drawn setting computed (hit buffers, full outputs), hashed: undoing a saving must leave
    these bit-identical (compare the digests of two runs)."""
    import numpy as np
    from pixel_displacement.core.records import MethodSettings
    from pixel_displacement.render import offscreen

    digests = {}
    for name, settings in (
        ("PLAIN", MethodSettings(method_id="BUMP", shadow=False)),
        ("default", MethodSettings()),
        ("MAXMIP", MethodSettings(method_id="MAXMIP")),
        ("POM game", MethodSettings(method_id="POM", steps=pom_layers)),
    ):
        r = offscreen.render([surf], view, settings)
        digests[name] = hashlib.sha256(
            b"".join(np.ascontiguousarray(a).tobytes() for a in (r.mask, r.uv, r.height, r.color, r.normal))
        ).hexdigest()[:16]
    return digests


def _measure_scenes(rig: _Rig, maps, elevations, repeats: int) -> list[dict]:
    from pixel_displacement.core import camera
    from pixel_displacement.core.records import View

    res = rig.res
    scenes = []
    for map_name in maps:
        surf, tex = rig.surface_of(map_name)
        for elevation in elevations:
            eye = camera.orbit_eye((0.0, 0.0, 0.0), 2.2, elevation, -80.0)
            projection = camera.perspective(45.0, res[0] / res[1], 0.1, 100.0)
            view = View(camera.look_at(eye, (0.0, 0.0, 0.0)), projection, res[0], res[1])
            pom_layers = game_layers(elevation, 8, 30)
            relief_layers = game_layers(elevation, 64, 256)
            ms = _timed(_stage_draws(rig, surf, tex, view, eye, pom_layers, relief_layers), repeats)
            floor_ms = ms["floor"]
            row = {
                "map": map_name,
                "map_size": rig.size,
                "elevation_deg": elevation,
                "pom_layers": pom_layers,
                "relief_layers": relief_layers,
                "digests": _digests(surf, view, pom_layers),
                "ms": ms,
                "per_floor": {k: v / floor_ms for k, v in ms.items()},
            }
            scenes.append(row)
            print(
                f"{map_name} {elevation:g}deg: "
                + ", ".join(f"{k} {v:.2f}" for k, v in row["per_floor"].items()),
                file=sys.stderr,
                flush=True,
            )
    return scenes


def _report(args: argparse.Namespace, doc: dict) -> None:
    """Write the results, print the table and what moved against the committed results (read before this
    run's file replaces them) or against a baseline run now at another commit; the README on --readme."""
    from pixel_displacement.bench import regressions

    committed, measured_at = regressions.committed_results(ROOT / "bench" / "results" / "stages.json")
    if args.against:
        measured_at = measured_at if args.against == "committed" else args.against
        extra = ["--small"] if args.small else []
        committed = regressions.results_at(
            measured_at, "bench/stages.py", extra + ["--repeats", str(args.repeats)]
        )
    same_kind = committed is not None and committed.get("resolution") == doc["resolution"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(table(doc))
    print(
        regressions.report(
            "stages",
            regressions.stage_medians(committed) if same_kind else {},
            regressions.stage_medians(doc),
            measured_at,
            doc["commit"],
            unit="median time / floor",
            rerun=bool(args.against),
        )
    )
    if args.readme:
        update_readme(ROOT / "README.md", doc, os.path.relpath(args.out, ROOT))


def main(argv: list[str] | None = None) -> int:
    args = _arguments(argv)
    _import_package()
    if args.undo:
        UNDO[args.undo]()
    import gpu
    from pixel_displacement.bench import regressions
    from pixel_displacement.render import gpu_context

    gpu_context.ensure_gpu_context()
    if args.small:
        res, maps, elevations, size = (480, 270), ("smooth_noise", "bricks", "checker"), (30.0,), 512
    else:
        res, maps, size = (960, 540), ("smooth_noise", "bricks", "checker"), 512
        elevations = (60.0, 30.0, 10.0)
    elevations = tuple(args.elevations) if args.elevations else elevations
    rig = _Rig(res, size)
    started = time.perf_counter()
    scenes = _measure_scenes(rig, maps, elevations, args.repeats)
    doc = {
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "commit": regressions.current_commit(),
        "resolution": list(res),
        "undo": args.undo,
        "repeats": args.repeats,
        "machine": {
            "backend": gpu.platform.backend_type_get(),
            "renderer": gpu.platform.renderer_get(),
            "version": gpu.platform.version_get(),
        },
        "scenes": scenes,
        "seconds": time.perf_counter() - started,
    }
    _report(args, doc)
    return 0


def update_readme(path: Path, doc: dict, source: str) -> None:
    """Replace the text between <!-- stages:begin --> and <!-- stages:end --> with this run's table."""
    from pixel_displacement.bench import readme_section

    note = readme_section.generated_note("bench/stages.py --readme", source, doc["created"], doc["machine"])
    body = note + "\n\n" + table(doc)
    readme_section.write_section(path, "stages", body)


def table(doc: dict) -> str:
    """Markdown: each stage's median over the scenes of time / floor, and the per-layer ratio."""
    import statistics as st

    keys = list(doc["scenes"][0]["per_floor"])
    floor_ms = st.median(s["ms"]["floor"] for s in doc["scenes"])
    lines = [
        f"Medians over {len(doc['scenes'])} scenes (time / floor; floor = {floor_ms:.2f} ms at "
        f"{doc['resolution'][0]}x{doc['resolution'][1]}), {doc['machine']['renderer']}:",
        "",
        "| stage | time / floor | min | max |",
        "|---|---:|---:|---:|",
    ]
    derived = {
        "ray set-up + sample + normal + shading (PLAIN - shell raster)": ("PLAIN", "shell raster"),
        "the default's inner walk (default - pass 1 - PLAIN)": ("default", "pass 1", "PLAIN"),
    }
    for k in keys:
        vals = [s["per_floor"][k] for s in doc["scenes"]]
        lines.append(f"| {k} | {st.median(vals):.2f} | {min(vals):.2f} | {max(vals):.2f} |")
    for label, (first, *rest) in derived.items():
        vals = [s["per_floor"][first] - sum(s["per_floor"][r] for r in rest) for s in doc["scenes"]]
        lines.append(f"| *{label}* | {st.median(vals):.2f} | {min(vals):.2f} | {max(vals):.2f} |")
    lines += [
        "",
        f"Per-layer cost, project POM / textbook loop: {per_layer_ratio(doc):.2f} (the time 24 more "
        "layers add, 8 -> 32, summed over the scenes: both loops stop at the crossing, so this is the cost "
        "of the layers they take, as a game pays it)",
    ]
    return "\n".join(lines)


def per_layer_ratio(doc: dict) -> float:
    """Project POM's added time from 8 to 32 layers over the textbook loop's, summed over the scenes (a
    per-scene ratio is unstable where the textbook loop's slope is within the timing noise)."""
    project = sum(s["ms"]["POM 32"] - s["ms"]["POM 8"] for s in doc["scenes"])
    textbook = sum(s["ms"]["textbook POM 32"] - s["ms"]["textbook POM 8"] for s in doc["scenes"])
    return project / max(textbook, 1e-9)


if __name__ == "__main__":
    sys.exit(main())
