# SPDX-License-Identifier: GPL-3.0-or-later
"""The benchmark sweep (bpy + gpu): scenes x methods x quality settings, timed and judged.

Per scene, every method family walks its quality ladders from cheap to
expensive, each setting judged against the exact reference at the accuracy
resolution; a ladder stops at its first setting that reaches the strict
accuracy (the cheaper ones are all kept, for the speed-vs-error plot).  Then
every judged setting and the baselines are timed at the timing resolution in
interleaved rounds (each round times every setting once), so a load change on
the machine hits all of them alike and the ratios stay meaningful.

Run through ``bench/run.py``; the JSON schema is documented in bench/README.md.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

from ..core import camera, height_maps, heightfield, method_choice, pyramids
from ..core import shell as shell_mod
from ..render import accuracy, gpu_context, gpu_resources, offscreen
from ..render.passes import MethodSettings, Surface, View
from . import analysis

# Baseline: the same shells drawn with one height fetch per pixel (bump
# shading, no shadow): the practical lower limit of any per-pixel method.
PLAIN = MethodSettings(method_id="BUMP", shadow=False)

# The Automatic method (the panel's default) has no ladder of its own: per scene it is asked for the
# strict and the loose target and draws what it picks for that view (automatic_ladder).
AUTOMATIC_FAMILY = "AUTO"
AUTOMATIC_TARGETS = (0.5, 0.05)  # loose first: a ladder runs from cheap to expensive

FAMILIES: dict[str, MethodSettings] = {
    AUTOMATIC_FAMILY: MethodSettings(automatic=True),
    "POM": MethodSettings(method_id="POM"),
    "RELIEF": MethodSettings(method_id="RELIEF", refine=6),
    "SECANT": MethodSettings(method_id="SECANT", refine=4),
    "MAXMIP": MethodSettings(method_id="MAXMIP"),
    "CELLS": MethodSettings(method_id="CELLS"),
    "INTERVAL+CELLS": MethodSettings(method_id="INTERVAL", inner="CELLS"),
    "INTERVAL+SECANT": MethodSettings(method_id="INTERVAL", inner="SECANT", refine=4),
    "INTERVAL+POM": MethodSettings(method_id="INTERVAL", inner="POM"),
    "INTERVAL+RELIEF": MethodSettings(method_id="INTERVAL", inner="RELIEF", refine=6),
    "INTERVAL+MAXMIP": MethodSettings(method_id="INTERVAL", inner="MAXMIP"),
    "INTERVAL+CELLS_MAXMIP": MethodSettings(method_id="INTERVAL", inner="CELLS_MAXMIP"),
    "INTERVAL(NONE)+SECANT": MethodSettings(method_id="INTERVAL", inner="SECANT", bounds="NONE", refine=4),
}

# Interval tolerance of the violation check, in shell heights: float rounding
# of the pass-1 bounds (z is in [0, 1]; 1e-4 is far above float32 rounding of
# the affine ray set-up and far below any height step a method can resolve).
INTERVAL_TOLERANCE = 1e-4


@dataclass(frozen=True)
class Scene:
    map_name: str
    map_size: int = 256
    mesh: str = "plane"  # plane or curved (a bent grid)
    elevation: float = 30.0  # camera degrees above the surface
    depth: float = 0.1  # Displace strength (object units; the plane is 2 x 2)
    group: str = "issue4"  # issue4: the equal-error comparison; sweep: extra cases
    map_arg: int = 0  # generator argument (checker squares); 0: the generator's default

    @property
    def name(self) -> str:
        size = f"@{self.map_size}" if self.map_size != 256 else ""
        arg = f"x{self.map_arg}" if self.map_arg else ""
        depth = f"/d{self.depth:g}" if self.depth != 0.1 else ""
        return f"{self.map_name}{arg}{size}/{self.mesh}/{self.elevation:g}deg{depth}"


@dataclass(frozen=True)
class Config:
    mode: str
    resolution: tuple[int, int]
    accuracy_divisor: int  # accuracy view = resolution / divisor per axis
    repeats: int
    warmup: int
    scenes: tuple[Scene, ...]
    scaling_resolutions: tuple[tuple[int, int], ...]
    scaling_sizes: tuple[int, ...]
    scaling_depths: tuple[float, ...]
    scaling_elevations: tuple[float, ...]
    full_ladders: bool
    time_all: bool  # time every judged setting, or only each ladder's first rungs reaching an accuracy class

    @property
    def accuracy_resolution(self) -> tuple[int, int]:
        return (self.resolution[0] // self.accuracy_divisor, self.resolution[1] // self.accuracy_divisor)


# Height maps of the equal-error comparison: 1024 texels, an artist's usual size (the relief then spans
# tens to hundreds of texels of ray travel, the regime per-pixel methods are for; 256 is in the scaling).
ISSUE4_MAP_SIZE = 1024


def issue4_scenes(elevations, meshes) -> tuple[Scene, ...]:
    return tuple(
        Scene(m, ISSUE4_MAP_SIZE, mesh=mesh, elevation=e)
        for m in ("smooth_noise", "bricks", "spikes")
        for mesh in meshes
        for e in elevations
    )


def quick_config() -> Config:
    # Timed at 960 x 540, not 1080p: on 2 cores with llvmpipe a 1080p quick sweep takes well over ten minutes.
    scenes = (
        issue4_scenes((60.0, 30.0, 10.0), ("plane",))
        + tuple(
            Scene(m, ISSUE4_MAP_SIZE, mesh="curved", elevation=30.0)
            for m in ("smooth_noise", "bricks", "spikes")
        )
        + (
            Scene("checker", 256, group="sweep", map_arg=64),
            Scene("rock_noise", 256, elevation=5.0, group="sweep"),
        )
    )
    return Config(
        "quick",
        (960, 540),
        2,
        repeats=3,
        warmup=1,
        scenes=scenes,
        scaling_resolutions=(),
        scaling_sizes=(256, 1024),
        scaling_depths=(),
        scaling_elevations=(),
        full_ladders=False,
        time_all=False,
    )


def full_config() -> Config:
    scenes = issue4_scenes((60.0, 30.0, 10.0), ("plane", "curved")) + (
        Scene("rock_noise", 256, group="sweep"),
        Scene("steps", 256, group="sweep"),
        Scene("rock_noise", 1024, group="sweep"),
        Scene("checker", 256, group="sweep", map_arg=64),
        Scene("rock_noise", 256, elevation=5.0, group="sweep"),
    )
    return Config(
        "full",
        (1920, 1080),
        2,
        repeats=5,
        warmup=1,
        scenes=scenes,
        scaling_resolutions=((1280, 720), (1920, 1080), (3840, 2160)),
        scaling_sizes=(256, 512, 1024, 2048, 4096),
        scaling_depths=(0.05, 0.1, 0.2),
        scaling_elevations=(60.0, 30.0, 10.0, 5.0),
        full_ladders=True,
        time_all=True,
    )


def automatic_ladder(surfs: list[Surface], view_: View) -> list[tuple[str, MethodSettings]]:
    """The Automatic method at the loose and the strict target: its pick for this view, as the viewport does."""
    out = []
    for target in AUTOMATIC_TARGETS:
        picked = method_choice.automatic_settings(surfs, view_, {"error_target": target})
        out.append((f"target={target:g}: {picked.chosen_by.partition(': ')[0]}", picked))
    return out


def ladders(family: str, full: bool) -> list[list[tuple[str, MethodSettings]]]:
    """The family's quality settings as ladders ordered from cheap to expensive."""
    base = FAMILIES[family]
    search = base.search_method
    out = []
    if search in ("MAXMIP", "CELLS", "CELLS_MAXMIP"):
        # Exact walks size their budget per ray: one setting, the product's default block size (a
        # ladder stops at its first rung reaching strict, and every block size is exact).
        return [[(f"block={base.block}" if base.uses_interval else "exact", base)]]
    refines = (base.refine,) if search == "POM" or not full else (0, 2, base.refine, 8)
    for refine in refines:
        r = "" if search == "POM" else f" refine={refine}"
        steps = (1, 2, 4, 8, 16, 32, 64, 128, 256)
        out.append([(f"steps={s}{r}", base.with_(steps=s, refine=refine)) for s in steps])
        densities = (0.25, 0.5, 1.0, 2.0)
        out.append(
            [
                (f"auto={d:g}{r}", base.with_(auto_steps=True, step_density=d, steps=1024, refine=refine))
                for d in densities
            ]
        )
    return out


_fields: dict[tuple, tuple] = {}


def _field(scene: Scene) -> heightfield.HeightField:
    key = (scene.map_name, scene.map_size, scene.map_arg)
    if key not in _fields:
        if scene.map_arg:
            raw = height_maps.GENERATORS[scene.map_name](scene.map_size, scene.map_arg)
        else:
            raw = height_maps.make(scene.map_name, scene.map_size)
        _fields[key] = heightfield.from_raw(raw, "REPEAT")
    return _fields[key]


def _bend(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    # A gentle saddle-and-bump: curvature in both directions, normals up to ~35 degrees off +Z.
    return 0.35 * np.sin(1.3 * x) * np.cos(0.9 * y)


def surfaces(scene: Scene) -> list[Surface]:
    field = _field(scene)
    if scene.mesh == "plane":
        mesh = shell_mod.grid_mesh(1, 1)
    else:
        mesh = shell_mod.grid_mesh(24, 24, height_fn=_bend)
    midlevel = 0.5
    shell = shell_mod.build_shell(mesh, np.eye(4), field.displacement_range(midlevel, scene.depth))
    return [
        Surface(
            scene.name,
            shell,
            field,
            field.z_of_displacement(0.0, midlevel, scene.depth),
            gpu_resources.shell_key(shell),
            gpu_resources.height_key(field),
            wrap_domain=shell.has_boundary,
        )
    ]


def view(scene: Scene, width: int, height: int) -> View:
    eye = camera.orbit_eye((0.0, 0.0, 0.0), 2.2, scene.elevation, -80.0)
    return View(
        camera.look_at(eye, (0.0, 0.0, 0.0)),
        camera.perspective(45.0, width / height, 0.1, 100.0),
        width,
        height,
    )


def machine() -> dict:
    import bpy
    import gpu

    return {
        "backend": gpu.platform.backend_type_get(),
        "renderer": gpu.platform.renderer_get(),
        "version": gpu.platform.version_get(),
        "vendor": gpu.platform.vendor_get(),
        "blender": bpy.app.version_string,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
    }


def interval_violation_rate(ev: accuracy.Evaluation, block: int) -> float | None:
    """Fraction of pixels that searched inside an interval whose block does not contain their exact hit.

    As the conservativeness check counts it: the reference hit height must
    lie in [z_far, z_near] of the pixel's block (within INTERVAL_TOLERANCE).
    """
    res, ref = ev.result, ev.reference
    if res.intervals is None:
        return None
    used = res.used_interval & ref.mask
    n = int(used.sum())
    if n == 0:
        return 0.0
    ys, xs = np.nonzero(used)
    blk = res.intervals[ys // block, xs // block]
    z = ref.z[ys, xs]
    bad = (z > blk[:, 0] + INTERVAL_TOLERANCE) | (z < blk[:, 1] - INTERVAL_TOLERANCE)
    return float(bad.sum()) / n


def _metrics(ev: accuracy.Evaluation, settings: MethodSettings) -> dict:
    m = ev.metrics
    res = ev.result
    out = {
        "fetches_per_pixel": float(m["fetches_per_pixel"]),
        "iterations_per_pixel": float(m["iterations_per_pixel"]),
        "uv_error_mean": m["uv_error_texels"]["mean"],
        "uv_error_p99": m["uv_error_texels"]["p99"],
        "uv_error_max": m["uv_error_texels"]["max"],
        "height_error_mean": m["height_error"]["mean"],
        "height_error_p99": m["height_error"]["p99"],
        "hole_rate": float(m["hole_rate"]),
        "extra_rate": float(m["extra_rate"]),
        "wrong_hit_rate": float(m["wrong_hit_rate"]),
        "budget_ends": int(m.get("budget_ends", 0)),  # pixels where a walk ran out of iterations (misses)
        "reference_hits": int(m["reference_hits"]),
        "finite": bool(m["finite"]),
        "interval_violation_rate": None,
        "pass1_fetch_share": None,
        "interval_use_rate": None,
    }
    # Pass 2's counters only: pass 1 runs once per block, all of a block's lanes alike.
    out.update(analysis.divergence_metrics(res.fetches, res.iterations, res.mask))
    if settings.uses_interval:
        out["interval_violation_rate"] = interval_violation_rate(ev, settings.block)
        total = float(res.fetches[res.mask].sum()) + float(res.block_fetches.sum())
        out["pass1_fetch_share"] = float(res.block_fetches.sum()) / total if total > 0 else 0.0
        out["interval_use_rate"] = float(res.used_interval[res.mask].mean()) if res.mask.any() else 0.0
    return out


def _settings_dict(s: MethodSettings) -> dict:
    d = asdict(s)
    d["light_dir"] = list(d["light_dir"])
    return d


def time_interleaved(
    surfs: list[Surface], v: View, settings: list[MethodSettings], repeats: int, warmup: int
) -> list[list[float]]:
    """Seconds per frame of each setting, measured in rounds that visit every setting once."""
    for s in settings:
        offscreen.time_frames(surfs, v, s, repeats=0, warmup=warmup)
    times: list[list[float]] = [[] for _ in settings]
    for _ in range(repeats):
        for i, s in enumerate(settings):
            times[i].extend(offscreen.time_frames(surfs, v, s, repeats=1, warmup=0))
    return times


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_scene(scene: Scene, cfg: Config, families: list[str], info: dict) -> list[dict]:
    surfs = surfaces(scene)
    w, h = cfg.resolution
    v_time = view(scene, w, h)
    aw, ah = cfg.accuracy_resolution
    v_acc = view(scene, aw, ah)
    start = time.perf_counter()
    ref = accuracy.reference(surfs, v_acc, MethodSettings())
    ref_s = time.perf_counter() - start
    judged: list[tuple[str, str, MethodSettings, dict]] = []
    plain_ev = accuracy.evaluate_view(surfs, v_acc, PLAIN, ref=ref)
    judged.append((analysis.PLAIN_FAMILY, "shadow=off", PLAIN, _metrics(plain_ev, PLAIN)))
    timed = [0]
    for family in families:
        family_ladders = (
            [automatic_ladder(surfs, v_acc)]
            if family == AUTOMATIC_FAMILY
            else ladders(family, cfg.full_ladders)
        )
        for ladder in family_ladders:
            rungs = []
            for label, s in ladder:
                m = _metrics(accuracy.evaluate_view(surfs, v_acc, s, ref=ref), s)
                rungs.append(len(judged))
                judged.append((family, label, s, m))
                if analysis.meets(m, "strict") and family != AUTOMATIC_FAMILY:
                    break  # (the Automatic method is judged at each target it is asked for)
            timed.extend(rungs if cfg.time_all else _candidates(rungs, [judged[i][3] for i in rungs]))
    eval_s = time.perf_counter() - start
    timed = sorted(set(timed))
    times = time_interleaved(surfs, v_time, [judged[i][2] for i in timed], cfg.repeats, cfg.warmup)
    plain_ms = statistics.median(times[0]) * 1000.0
    records = []
    for (family, label, s, m), t in zip([judged[i] for i in timed], times):
        ms = statistics.median(t) * 1000.0
        records.append(
            {
                "scene": scene.name,
                "group": scene.group,
                "map": scene.map_name,
                "map_size": scene.map_size,
                "mesh": scene.mesh,
                "elevation_deg": scene.elevation,
                "depth": scene.depth,
                "family": family,
                "method": s.label(),
                "setting": label,
                "settings": _settings_dict(s),
                "frame_ms": ms,
                "frame_ms_all": [x * 1000.0 for x in t],
                "plain_ms": plain_ms,
                "ratio_to_plain": ms / plain_ms,
                **m,
                "meets_loose": analysis.meets(m, "loose"),
                "meets_strict": analysis.meets(m, "strict"),
                "backend": info["backend"],
                "renderer": info["renderer"],
            }
        )
    untimed = [
        {"scene": scene.name, "family": f, "method": s.label(), "setting": label, **m}
        for i, (f, label, s, m) in enumerate(judged)
        if i not in set(timed)
    ]
    log(
        f"  {scene.name}: {len(judged)} settings judged, {len(timed)} timed, reference {ref_s:.1f} s, "
        f"judging {eval_s:.1f} s, "
        f"timing {time.perf_counter() - start - eval_s:.1f} s"
    )
    return records, untimed


def _candidates(rungs: list[int], metrics: list[dict]) -> list[int]:
    """The rungs worth timing when not all are: per accuracy class the first rung reaching it (the ladder
    is ordered by cost, so it is the ladder's cheapest there), else the last rung."""
    keep = set()
    for target in analysis.TARGETS:
        first = next((k for k, m in enumerate(metrics) if analysis.meets(m, target)), None)
        if first is None:
            keep.add(len(rungs) - 1)
        else:
            keep.add(first)
    return [rungs[k] for k in sorted(keep)]


def preprocessing(cfg: Config) -> list[dict]:
    """Build time (numpy, median of 3) and size of the min/max pyramid per height map used."""
    out = []
    sizes = sorted(set(cfg.scaling_sizes) | {s.map_size for s in cfg.scenes})
    for size in sizes:
        field = heightfield.from_raw(height_maps.make("rock_noise", size), "REPEAT")
        runs = []
        for _ in range(3):
            start = time.perf_counter()
            pyr = pyramids.build_minmax_pyramid(field)
            runs.append(time.perf_counter() - start)
        out.append(
            {
                "map": "rock_noise",
                "map_size": size,
                "map_kind": "minmax_pyramid",
                "used_by": ["MAXMIP", "INTERVAL (bounds PYRAMID)"],
                "build_ms": statistics.median(runs) * 1e3,
                "nbytes": int(pyr.atlas.nbytes),
                "height_texture_nbytes": int(field.normalized.nbytes),
                "where": "numpy on the CPU, then one upload (render.gpu_resources)",
            }
        )
    for key, res in gpu_resources._heights.items():  # what the run actually built and uploaded
        for name in res.maps:
            out.append(
                {
                    "height_key": key,
                    "map_kind": name,
                    "build_ms": res.build_seconds[name] * 1e3,
                    "nbytes": res.nbytes[name],
                    "where": "render.gpu_resources.height_resources",
                }
            )
    return out


def scaling(cfg: Config, chosen: dict[str, MethodSettings], info: dict) -> list[dict]:
    """Frame time and fetches per family against one variable at a time (30-degree plane, rock noise)."""
    base = Scene("rock_noise", 256, group="scaling")
    cases = [("resolution", r, base, r) for r in cfg.scaling_resolutions]
    # Each axis through the base scene; in the quick sweep map size alone.
    cases += [
        ("map_size", n, Scene("rock_noise", n, group="scaling"), cfg.resolution) for n in cfg.scaling_sizes
    ]
    cases += [
        ("depth", d, Scene("rock_noise", 256, depth=d, group="scaling"), cfg.resolution)
        for d in cfg.scaling_depths
    ]
    cases += [
        ("elevation", e, Scene("rock_noise", 256, elevation=e, group="scaling"), cfg.resolution)
        for e in cfg.scaling_elevations
    ]
    out = []
    names = [analysis.PLAIN_FAMILY] + list(chosen)
    settings = [PLAIN] + list(chosen.values())
    for variable, value, scene, (w, h) in cases:
        surfs = surfaces(scene)
        v = view(scene, w, h)
        times = time_interleaved(surfs, v, settings, cfg.repeats, cfg.warmup)
        plain_ms = statistics.median(times[0]) * 1000.0
        for name, s, t in zip(names, settings, times):
            # Counters at the timed resolution (the pass-1 share depends on it).
            res = offscreen.render(surfs, v, s)
            n = max(int(res.mask.sum()), 1)
            pass1 = float(res.block_fetches.sum()) if res.block_fetches is not None else 0.0
            total = float(res.fetches[res.mask].sum()) + pass1
            out.append(
                {
                    "variable": variable,
                    "value": list(value) if isinstance(value, tuple) else value,
                    "scene": scene.name,
                    "resolution": [w, h],
                    "family": name,
                    "method": s.label(),
                    "settings": _settings_dict(s),
                    "frame_ms": statistics.median(t) * 1000.0,
                    "ratio_to_plain": statistics.median(t) * 1000.0 / plain_ms,
                    "fetches_per_pixel": total / n,
                    "iterations_per_pixel": float(res.iterations[res.mask].sum()) / n,
                    "pass1_fetches_per_pixel": pass1 / n,
                    "pass1_fetch_share": pass1 / total if total else 0.0,
                    "block": s.block if s.uses_interval else None,
                    "covered_pixels": int(res.mask.sum()),
                    "backend": info["backend"],
                    "renderer": info["renderer"],
                }
            )
        log(f"  scaling {variable}={value}: done")
    return out


def run(cfg: Config, families: list[str] | None = None) -> dict:
    gpu_context.ensure_gpu_context()
    info = machine()
    families = families or list(FAMILIES)
    started = time.perf_counter()
    records, judged_only = [], []
    for scene in cfg.scenes:
        timed, untimed = run_scene(scene, cfg, families, info)
        records.extend(timed)
        judged_only.extend(untimed)
    rows = analysis.equal_error_rows(records)
    analysis.add_pom_ratios(records, rows)
    issue4 = {s.name for s in cfg.scenes if s.group == "issue4"}
    # Scaling at each family's strict setting on the 30-degree smooth-noise plane (loose where strict
    # was not reached, else its last rung).
    chosen: dict[str, MethodSettings] = {}
    ref_scene = Scene("smooth_noise", elevation=30.0).name
    for family in families:
        if family == AUTOMATIC_FAMILY:
            continue  # picked per view: a scaled copy of one pick would not be what it draws
        rec = [r for r in records if r["scene"] == ref_scene and r["family"] == family]
        pick = analysis.cheapest(rec, "strict") or analysis.cheapest(rec, "loose")
        pick = pick or (rec[-1] if rec else None)
        if pick is not None:
            fields = dict(pick["settings"], light_dir=tuple(pick["settings"]["light_dir"]))
            chosen[family] = MethodSettings(**fields)
    scale = scaling(cfg, chosen, info)
    doc = {
        "schema": analysis.SCHEMA,
        "mode": cfg.mode,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": info,
        "config": {
            "resolution": list(cfg.resolution),
            "accuracy_resolution": list(cfg.accuracy_resolution),
            "repeats": cfg.repeats,
            "warmup": cfg.warmup,
            "families": families,
            "scenes": [asdict(s) | {"name": s.name} for s in cfg.scenes],
            "plain": _settings_dict(PLAIN),
            "targets": analysis.TARGETS,
            "interval_tolerance": INTERVAL_TOLERANCE,
            "camera": "orbit 2.2 from the origin, azimuth -80, "
            "fov 45; plane 2x2 with UV 0..1; curved = 24x24 grid bent by 0.35 sin(1.3x) cos(0.9y)",
        },
        "records": records,
        "equal_error": rows,
        "judged_untimed": judged_only,
        "targets": analysis.target_checks([r for r in rows if r["scene"] in issue4])
        + analysis.oracle_target_checks(rows)
        + analysis.automatic_target_checks(records + judged_only, AUTOMATIC_FAMILY),
        "preprocessing": preprocessing(cfg),
        "scaling": scale,
        "seconds": time.perf_counter() - started,
    }
    problems = analysis.validate(doc)
    if problems:
        raise RuntimeError("results do not follow the schema: " + "; ".join(problems[:5]))
    return doc
