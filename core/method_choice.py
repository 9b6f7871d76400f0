# SPDX-License-Identifier: GPL-3.0-or-later
"""The automatic method: per object and view, the cheapest search predicted to meet the error target.

Pure numpy (no bpy).  Two halves:

* :func:`map_profile`, once per height map: rays at a ladder of view angles
  are traced on the CPU by the exact reference and by numpy twins of the
  shader's POM and secant searches (``gpu_shaders/lib_search.glsl``:
  ``linear_bracket``, one interpolation, ``refine_secant``) at a ladder of
  step densities and fixed step counts.  Per (setting, angle) it keeps the
  rays' sorted uv errors against the exact hit and their mean height
  samples; the exact walks (the interval grid over its default inner walk
  and over the cell walk alone, max-mip alone, the cell walk alone) have
  their cost replayed on the same rays.  The angle is the ray's *travel*:
  texels of uv footprint per unit of texture-space height (0 head-on, large
  at grazing; a map's slopes and feature sizes enter through the errors,
  not through a formula).
* :func:`choose`, per frame: the view's distribution of travel over the
  object's pixels (:func:`view_travels`, pieces of the base triangles
  weighted by their projected area) mixes the profile's rows into a
  predicted share of pixels over the target and of wrong hits per setting,
  and a predicted cost; the cheapest setting inside both budgets wins, else
  the cheapest exact walk (error zero by construction).

The prediction is checked, not trusted: ``tests/test_auto_method.py``
renders the chosen setting on the GPU and judges it against the exact
reference on the benchmark's and the hard scenes.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from . import methods
from .heightfield import HeightField, bilinear_texels
from .metrics import uv_error_texels
from .pyramids import MinMaxPyramid, build_minmax_pyramid
from .records import MethodSettings, Surface, View
from .reference import first_hit
from .step_policy import budgets, settings_for

# Travel ladder, texels per unit height: head-on (0.25) to grazing (4096, beyond ~86 degrees on a shell
# 1/64 of the map deep).  A view's pixel takes the figures of the two rungs around it, interpolated.
TRAVELS = tuple(2.0**k for k in range(-2, 13))
# Linear steps per texel of travel tried for the approximate searches (the shader's u_step_density).
DENSITIES = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0, 2.0)
SECANT_REFINES = (2, 4, 6)
# Fixed step counts over the whole height, as a game's POM is set: at grazing views of a map that is
# mostly flat floor (sparse spikes) a few steps bracket the floor, where interpolation is exact.
FIXED_STEPS = (2, 4, 8, 16, 32)
# Past this many linear steps a setting is not replayed: the panel's (and the shader's) step cap.
MAX_SIMULATED_STEPS = 1024
PROFILE_RAYS = 768
# The share of pixels allowed over the target: the target is a p99 (1%); half of it goes to the
# model's own error (a few hundred rays per rung, float32 on the GPU, curved faces between rungs).
EXCEED_BUDGET = 0.005
# The accuracy classes an error target promises (the benchmark's equal-error comparison, issue 4): the
# p99 uv error within the target, and wrong hits (more than a texel off) and holes each under the class's
# rate.  Holes are held to the same bound as wrong hits: a method must not reach a p99 by dropping the
# pixels it gets wrong (p99 is taken over pixels both hit).  A target under half a texel is held to the
# strict rates.  bench/analysis.TARGETS is this table.
ACCURACY_CLASSES: dict[str, dict[str, float]] = {
    "loose": {"p99_texels": 0.5, "wrong_hit_rate": 0.01, "hole_rate": 0.01},
    "strict": {"p99_texels": 0.05, "wrong_hit_rate": 0.001, "hole_rate": 0.001},
}
LOOSE_TARGET = ACCURACY_CLASSES["loose"]["p99_texels"]
# Hits more than a texel off (or none): the pick allows itself half of the class's wrong-hit rate (the
# model's own error takes the other half).
WRONG_TEXELS = 1.0
WRONG_BUDGET_STRICT = ACCURACY_CLASSES["strict"]["wrong_hit_rate"] / 2
WRONG_BUDGET_LOOSE = ACCURACY_CLASSES["loose"]["wrong_hit_rate"] / 2


def promise(target: float) -> dict[str, float]:
    """What an error target of ``target`` texels promises: its p99 and the rates of its accuracy class
    (extra pixels, the holes' mirror, held to the hole rate)."""
    rates = ACCURACY_CLASSES["loose" if target >= LOOSE_TARGET else "strict"]
    return {
        "p99_texels": float(target),
        "wrong_hit_rate": rates["wrong_hit_rate"],
        "hole_rate": rates["hole_rate"],
        "extra_rate": rates["hole_rate"],
    }


def within(bound: dict, p99: float, wrong_hit_rate: float, hole_rate: float, extra_rate: float) -> bool:
    """The one accuracy rule (the Automatic method's promise, the benchmark's classes, the bake report's
    verdicts): p99 within the bound's, wrong hits, holes and extra pixels each under its rate (extra
    pixels, the holes' mirror, held to the hole rate where the bound names no rate of their own)."""
    return (
        p99 <= bound["p99_texels"]
        and wrong_hit_rate < bound["wrong_hit_rate"]
        and hole_rate < bound["hole_rate"]
        and extra_rate < bound.get("extra_rate", bound["hole_rate"])
    )


def promise_kept(metrics: dict, target: float) -> bool:
    """Whether a render's metrics against the exact reference (core/evaluate.compare's) keep the target's
    promise (``within``)."""
    return within(
        promise(target),
        metrics["uv_error_texels"]["p99"],
        metrics["wrong_hit_rate"],
        metrics["hole_rate"],
        metrics["extra_rate"],
    )


def promise_summary(metrics: dict, target: float) -> str:
    """One line: kept or missed, and the figures it was judged on."""
    verdict = "kept" if promise_kept(metrics, target) else "missed"
    return (
        f"{target:g} texel {verdict}: p99 {metrics['uv_error_texels']['p99']:.3g} texel, wrong hits "
        f"{100 * metrics['wrong_hit_rate']:.2g}%, holes {100 * metrics['hole_rate']:.2g}%, extra "
        f"{100 * metrics['extra_rate']:.2g}% of {metrics['reference_hits']} pixels"
    )


# Cost per height sample relative to one POM layer: each family's frame time beyond the plain draw (the
# mesh shaded with no search, which every candidate pays alike) per fetch, over POM's, per scene at loose
# accuracy, the median over the quick sweep's scenes (bench/analysis.sample_costs on
# bench/results/quick.json, llvmpipe; tests/test_bench_tools.py holds these to the committed sweep).  An
# exact walk's sample carries its cell-edge and pyramid bookkeeping, the interval grid's also pass 1's.
# Whole frames per fetch (the plain draw left in) gave 0.9, 1.38, 1.03 and 1.09: the share every
# candidate pays, counted in both sides of each ratio, pulled them all towards 1 and understated what an
# exact walk's sample costs; with the plain draw taken off (1.1, 2.46, 1.62, 1.86 from the sweep of then)
# the quick sweep drew 5% (loose) and 6.5% (strict) faster, every target still met (same hour, llvmpipe).
# Taken off, the medians move more between sweeps (the cell walk's by 40% from that sweep to this one), so
# the weights are the mean of two sweeps of the same code run the same hour (2026-12-25: 0.97 and 1.08,
# 2.28 and 2.72, 1.49 and 1.79, 1.81 and 2.01, 0.88 and 1.04), and the committed sweep was drawn with them.
# render/cost_calibration.py measures the same on the user's GPU.
SAMPLE_COST = {
    "POM": 1.0,
    "SECANT": 1.02,
    "EXACT": 2.5,
    "EXACT_CELLS": 1.64,
    "MAXMIP": 1.91,
    "CELLS": 0.96,
}  # keys: Candidate.method_id
BUILT_IN_COSTS = "built in (llvmpipe, bench/results/quick.json)"
# The weights choose() uses: SAMPLE_COST, or what render/cost_calibration.py measured on this GPU and
# driver: (costs, where they come from), replaced whole, so a reader on another thread never sees half
# of a change.
_sample_costs: tuple[dict[str, float], str] = (dict(SAMPLE_COST), BUILT_IN_COSTS)


def sample_costs() -> dict[str, float]:
    """The per-sample weights in use (a copy), keyed like SAMPLE_COST."""
    return dict(_sample_costs[0])


def sample_costs_source() -> str:
    """Where the weights in use come from: BUILT_IN_COSTS or the calibration's description."""
    return _sample_costs[1]


def use_sample_costs(costs: Mapping[str, float] | None, source: str = "") -> None:
    """Weigh candidates with ``costs`` (every SAMPLE_COST key, positive and finite) from now on; None: the
    built-in SAMPLE_COST again.  Raises ValueError for weights that cannot be used."""
    global _sample_costs
    if costs is None:
        _sample_costs = (dict(SAMPLE_COST), BUILT_IN_COSTS)
        return
    checked = {key: float(costs[key]) for key in SAMPLE_COST if key in costs}
    if set(checked) != set(SAMPLE_COST) or not all(np.isfinite(v) and v > 0.0 for v in checked.values()):
        raise ValueError(f"sample costs need every one of {sorted(SAMPLE_COST)}, positive: {dict(costs)}")
    _sample_costs = (checked, source or "calibrated")


# Pass 1 bounds blocks of 4 x 4 pixels (the default block); a block's beam is 4 pixels' footprint wide,
# 2**level cells: the profile keeps the exact default's cost for each of these levels.
BLOCK_SIDE = 4
BLOCK_PIXELS = BLOCK_SIDE * BLOCK_SIDE
BLOCK_LEVELS = tuple(range(0, 8))

# Pieces of the base triangles judged per surface and view: the pixel-weighted travel distribution needs
# no more, and a dense mesh then costs the same per frame as a light one (about 6 ms in numpy).  A
# light mesh's triangles are cut into up to 4**MAX_SUBDIVISIONS pieces (a big triangle spans head-on and
# grazing pixels alike); a dense one's are sampled, every n-th.
MAX_VIEW_PIECES = 4096
MAX_SUBDIVISIONS = 2

EXACT = "EXACT"  # the interval grid with its default exact inner search
EXACT_CELLS = "EXACT_CELLS"  # the interval grid with the cell walk alone inside each interval
EXACT_MAXMIP = "MAXMIP"  # max-mip alone
EXACT_CELL_WALK = "CELLS"  # the cell walk alone, every cell from the shell's top (no pass 1, no pyramid)
EXACT_WALKS = (EXACT, EXACT_CELLS, EXACT_MAXMIP, EXACT_CELL_WALK)
# The MethodSettings fields that draw each exact walk (over the material's settings): what a pick draws,
# what the calibration times and what the replay benchmark measures.
EXACT_WALK_FIELDS = {
    EXACT: {},
    EXACT_CELLS: {"method_id": "INTERVAL", "inner": "CELLS"},
    EXACT_MAXMIP: {"method_id": "MAXMIP"},
    EXACT_CELL_WALK: {"method_id": "CELLS"},
}


@dataclass(frozen=True)
class Candidate:
    method_id: str  # "POM", "SECANT", or one of EXACT_WALKS
    density: float = 0.0  # linear steps per texel of travel (0: `steps` over the whole height instead)
    refine: int = 0
    steps: int = 0  # fixed linear steps over the shell's height (a flat floor or a smooth map needs few)

    @property
    def exact(self) -> bool:
        return self.method_id in EXACT_WALKS

    def label(self) -> str:
        if self.method_id == EXACT:
            return "exact interval grid"
        if self.method_id == EXACT_CELLS:
            return "exact interval grid over the cell walk"
        if self.method_id == EXACT_MAXMIP:
            return "exact max-mip traversal"
        if self.method_id == EXACT_CELL_WALK:
            return "exact cell walk"
        name = methods.method(self.method_id).label
        steps = f"{self.steps} steps" if self.steps else f"{self.density:g} steps per texel"
        return f"{name}, {steps}" + (f", {self.refine} refinements" if self.refine else "")


CANDIDATES: tuple[Candidate, ...] = tuple(
    [Candidate("POM", d) for d in DENSITIES]
    + [Candidate("SECANT", d, r) for d in DENSITIES for r in SECANT_REFINES]
    + [Candidate("POM", steps=n) for n in FIXED_STEPS]
    + [Candidate("SECANT", refine=r, steps=n) for n in FIXED_STEPS for r in SECANT_REFINES]
)


@dataclass(frozen=True)
class MapProfile:
    """Per candidate and travel rung: the sorted uv errors (texels, inf for a miss) and mean samples."""

    size: tuple[int, int]
    travels: np.ndarray  # (K,)
    candidates: tuple[Candidate, ...]
    errors: np.ndarray  # (C, K, R) sorted; inf where the setting was not replayed (too many steps)
    samples: np.ndarray  # (C, K) mean height samples per ray (not replayed: the steps it would take)
    exact_samples: np.ndarray  # (J, K) the exact default's samples per ray, per block beam level
    maxmip_samples: np.ndarray  # (K,) max-mip alone: node visits and leaf tests, replayed per ray
    cells_samples: np.ndarray  # (J, K) the interval grid over the cell walk alone: pass 1, cells to the hit
    walk_samples: np.ndarray  # (K,) the cell walk alone: every cell from the shell's top to the hit

    def exceed(self, threshold: float) -> np.ndarray:
        """(C, K) share of rays whose error is over ``threshold`` (kept per threshold: asked every frame)."""
        cache = self.__dict__.setdefault("_exceed", {})
        if threshold not in cache:
            rays = self.errors.shape[-1]
            below = np.apply_along_axis(np.searchsorted, -1, self.errors, threshold, side="right")
            cache[threshold] = 1.0 - below / rays
        return cache[threshold]


@dataclass(frozen=True)
class Choice:
    candidate: Candidate
    predicted_exceed: float  # share of pixels over the target
    predicted_samples: float  # height samples per pixel
    exact_samples: float  # the cheaper exact walk's, for the reason
    travel_p50: float
    travel_p99: float
    exact_candidate: Candidate = Candidate(EXACT)  # the cheaper exact walk, the one it is weighed against
    rival: Candidate | None = None  # an exact pick's cheapest approximate search predicted to meet the target

    @property
    def reason(self) -> str:
        view = f"travel {self.travel_p50:.3g}-{self.travel_p99:.3g} texels per height (median-p99)"
        if self.candidate.exact and self.rival is not None:
            return f"costs less than {self.rival.label()}, the cheapest search predicted to meet the target ({view})"
        if self.candidate.exact:
            return f"no approximate search meets the target at this view ({view})"
        return (
            f"predicted {100 * self.predicted_exceed:.2g}% of pixels over the target, "
            f"{self.predicted_samples:.3g} samples per pixel against {self.exact_samples:.3g} "
            f"for the {self.exact_candidate.label()} ({view})"
        )


class _Sampler:
    """The shader's bilinear height (``lib_height.glsl``) over float64 texels, without per-call copies."""

    def __init__(self, field: HeightField) -> None:
        self.h = np.asarray(field.normalized, dtype=np.float64)
        self.repeat = field.wrap == "REPEAT"

    def __call__(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        rows, cols = self.h.shape
        return bilinear_texels(self.h, u * cols - 0.5, v * rows - 0.5, self.repeat)


def _rays(field: HeightField, travel: float, count: int, rng: np.random.Generator):
    """Rays from the shell top (z = 1) down to z = 0 with ``travel`` texels of footprint per unit height."""
    lo, hi = (0.0, 1.0) if field.wrap == "REPEAT" else (0.25, 0.75)
    origin = np.column_stack([rng.uniform(lo, hi, count), rng.uniform(lo, hi, count), np.ones(count)])
    azimuth = rng.uniform(0.0, 2.0 * np.pi, count)
    direction = np.column_stack(
        [travel * np.cos(azimuth) / field.width, travel * np.sin(azimuth) / field.height, -np.ones(count)]
    )
    return origin, direction


def _linear_steps(field: HeightField, direction: np.ndarray, density: float) -> np.ndarray:
    """lib_common.glsl's linear_steps over t in [0, 1]: ceil(max texels crossed * density), at least 1."""
    texels = np.maximum(np.abs(direction[:, 0]) * field.width, np.abs(direction[:, 1]) * field.height)
    return np.maximum(np.ceil(texels * density), 1).astype(np.int64)


def _searches(sample: _Sampler, o: np.ndarray, d: np.ndarray, n: np.ndarray) -> dict:
    """POM and secant hits (t per ray) and their samples, as lib_search.glsl computes them in float."""

    def above(t: np.ndarray, idx: np.ndarray) -> np.ndarray:
        p = o[idx] + t[:, None] * d[idx]
        return p[:, 2] - sample(p[:, 0], p[:, 1])

    count = o.shape[0]
    every = np.arange(count)
    ta = np.zeros(count)
    fa = above(ta, every)
    tb, fb = ta.copy(), fa.copy()
    steps = np.zeros(count, dtype=np.int64)
    active = fa > 0.0
    for i in range(1, int(n.max()) + 1):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        last = i == n[idx]
        t = np.where(last, 1.0, i / n[idx])
        f = np.where(last, np.minimum(above(t, idx), 0.0), above(t, idx))  # bracketed: z = 0 is under
        steps[idx] = i
        under = f <= 0.0
        tb[idx], fb[idx] = t, f
        over = idx[~under]
        ta[over], fa[over] = t[~under], f[~under]
        active[idx[under]] = False
    samples = 1 + steps
    bracket = fa > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        pom = np.where(bracket, ta + (tb - ta) * fa / (fa - fb), ta)
    out = {("POM", 0): (pom, samples)}
    # Illinois secant (refine_secant), snapshots of its final interpolation after each refine count.
    a, fa_, b, fb_ = ta.copy(), fa.copy(), tb.copy(), fb.copy()
    side = np.zeros(count, dtype=np.int64)
    idx = np.flatnonzero(bracket)
    for it in range(1, max(SECANT_REFINES) + 1):
        denom = fa_[idx] - fb_[idx]
        with np.errstate(divide="ignore", invalid="ignore"):
            tm = np.where(denom > 0.0, a[idx] + (b[idx] - a[idx]) * fa_[idx] / denom, 0.5 * (a[idx] + b[idx]))
        fm = above(tm, idx)
        under = fm <= 0.0
        u_idx, o_idx = idx[under], idx[~under]
        b[u_idx], fb_[u_idx] = tm[under], fm[under]
        fa_[u_idx] = np.where(side[u_idx] == -1, 0.5 * fa_[u_idx], fa_[u_idx])
        side[u_idx] = -1
        a[o_idx], fa_[o_idx] = tm[~under], fm[~under]
        fb_[o_idx] = np.where(side[o_idx] == 1, 0.5 * fb_[o_idx], fb_[o_idx])
        side[o_idx] = 1
        if it in SECANT_REFINES:
            denom_all = fa_ - fb_
            with np.errstate(divide="ignore", invalid="ignore"):
                final = np.where(denom_all > 0.0, a + (b - a) * fa_ / denom_all, b)
            out[("SECANT", it)] = (np.where(bracket, final, ta), samples + np.where(bracket, it, 0))
    return out


def _uv_error(field: HeightField, o, d, t, ref) -> np.ndarray:
    uv = o[:, :2] + t[:, None] * d[:, :2]
    err = uv_error_texels(uv, ref.uv, (field.width, field.height), field.wrap)
    return np.where(ref.hit, err, np.inf)


def _top_level(pyramid: MinMaxPyramid) -> int:
    """The coarsest level a traversal uses (lib_pyramid.glsl's pyramid_top_level)."""
    return pyramid.max_level_repeat if pyramid.wrap == "REPEAT" else len(pyramid.levels) - 1


class _CellRays:
    """Rays in the pyramid's cell space, as maxmip.glsl sets them up: origin, direction, step signs and
    inverse direction (a zero component sent far away, so it never bounds a node)."""

    def __init__(self, pyramid: MinMaxPyramid, o: np.ndarray, d: np.ndarray) -> None:
        self.wrap = pyramid.wrap
        size = np.array(pyramid.texels, dtype=np.float64)
        self.co = o[:, :2] * size - 0.5 + pyramid.cell_offset
        self.cd = d[:, :2] * size
        self.sign = np.where(self.cd >= 0.0, 1.0, -1.0)
        with np.errstate(divide="ignore"):
            self.inv = np.where(np.abs(self.cd) > 1e-30, 1.0 / np.where(self.cd == 0.0, 1.0, self.cd), 1e30)

    def node(self, idx: np.ndarray, t: np.ndarray, scale: np.ndarray | float) -> np.ndarray:
        """The node (at ``scale`` cells) each ray enters at ``t``: nudged along the ray (boundary_nudge) so a
        point on a node boundary belongs to the node ahead."""
        pc = self.co[idx] + t[:, None] * self.cd[idx]
        return np.floor((pc + self.sign[idx] * np.maximum(1e-4, np.abs(pc) * 5e-7)) / scale)

    def exit(self, idx: np.ndarray, node: np.ndarray, scale: np.ndarray | float) -> np.ndarray:
        """t where each ray leaves its node."""
        far = (node + np.maximum(self.sign[idx], 0.0)) * scale
        return ((far - self.co[idx]) * self.inv[idx]).min(axis=1)

    def node_max(self, grid: np.ndarray, node: np.ndarray) -> np.ndarray:
        """The max of each node in ``grid`` (one level), wrapped or clamped as lib_height.glsl's wrap_index."""
        nx, ny = node[:, 0].astype(np.int64), node[:, 1].astype(np.int64)
        if self.wrap == "REPEAT":
            return grid[ny % grid.shape[0], nx % grid.shape[1]]
        return grid[np.clip(ny, 0, grid.shape[0] - 1), np.clip(nx, 0, grid.shape[1] - 1)]


def _maxmip_samples(
    pyramid: MinMaxPyramid, o: np.ndarray, d: np.ndarray, ref, t_start=None, start_level=None, check=None
) -> np.ndarray:
    """Per ray, the node visits and leaf tests of ``methods/maxmip.glsl``'s traversal over t in [0, 1].

    The traversal is replayed step for step (start level from the travel, skip a node the ray passes
    above, descend where it may touch, climb after a leaf); a leaf ends the walk where the exact hit
    (``ref``) lies in it, so only the cost is modelled, not the leaf's own intersection."""
    top = _top_level(pyramid)
    levels = [pyramid.level(k)[1] for k in range(top + 1)]  # max per node
    rays = _CellRays(pyramid, o, d)
    t = np.zeros(o.shape[0]) if t_start is None else np.array(t_start, dtype=np.float64)
    travel = np.abs(rays.cd).max(axis=1) * np.maximum(1.0 - t, 0.0)
    level = np.clip(np.ceil(np.log2(np.maximum(travel, 1.0))), 0, top).astype(np.int64)
    if start_level is not None:
        level = np.clip(np.asarray(start_level, dtype=np.int64), 0, top)
    t_hit = np.where(ref.hit, ref.t, np.inf)
    count = np.zeros(o.shape[0])
    active = np.ones(o.shape[0], dtype=bool)
    budget = int(3 * (np.abs(rays.cd).max() * 2 + 2) + 4 * top + 16)
    check = check or _never
    for _ in range(budget):
        check()
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        count[idx] += 1.0
        lv, tt = level[idx], t[idx]
        scale = np.exp2(lv.astype(np.float64))[:, None]
        node = rays.node(idx, tt, scale)
        node_max = np.empty(idx.size)
        for k in np.unique(lv):
            sel = lv == k
            node_max[sel] = rays.node_max(levels[k], node[sel])
        t_exit = np.minimum(rays.exit(idx, node, scale), 1.0)
        t_top = o[idx, 2] - node_max
        skip = t_top > t_exit
        done = np.zeros(idx.size, dtype=bool)
        # Passes above the node: on to the next one, a level up.
        t[idx[skip]] = np.maximum(t_exit[skip], tt[skip])
        done |= skip & (t_exit >= 1.0)
        level[idx[skip]] = np.minimum(lv[skip] + 1, top)
        touch = ~skip
        t[idx[touch]] = np.maximum(tt[touch], t_top[touch])
        descend = touch & (lv > 0)
        level[idx[descend]] = lv[descend] - 1
        leaf = touch & (lv == 0)
        count[idx[leaf]] += 1.0  # the leaf's patch test
        found = leaf & (t_hit[idx] <= t_exit + 1e-9)
        done |= found | (leaf & (t_exit >= 1.0))
        moved = leaf & ~found
        t[idx[moved]] = t_exit[moved]
        level[idx[moved]] = np.minimum(lv[moved] + 1, top)
        active[idx[done]] = False
    return count


def _first_touch(pyramid: MinMaxPyramid, o: np.ndarray, d: np.ndarray, level: int, check=None) -> tuple:
    """Per ray, the first t where it drops under the max of the level-``level`` node it is over (where
    the interval grid's pass 1 bounds a block whose beam is about 2**level cells wide), and the nodes
    visited on the way."""
    level = min(level, _top_level(pyramid))
    grid = pyramid.level(level)[1]
    rays = _CellRays(pyramid, o, d)
    scale = float(2**level)
    t = np.zeros(o.shape[0])
    steps = np.zeros(o.shape[0])
    active = np.ones(o.shape[0], dtype=bool)
    check = check or _never
    for _ in range(int(np.abs(rays.cd).max() / scale * 2 + 8)):
        check()
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        steps[idx] += 1.0
        node = rays.node(idx, t[idx], scale)
        t_exit = rays.exit(idx, node, scale)
        t_top = o[idx, 2] - rays.node_max(grid, node)
        under = t_top <= t_exit
        t[idx[under]] = np.maximum(t[idx[under]], t_top[under])
        t[idx[~under]] = t_exit[~under]
        active[idx[under | (t_exit >= 1.0)]] = False
    return np.minimum(t, 1.0), steps


def _cells_to_hit(texels: tuple[int, int], d: np.ndarray, ref, t_start) -> np.ndarray:
    """Per ray, the cells the exact cell walk visits from ``t_start`` to the hit (the range's end for a miss):
    one fetch per cell (``walk_cells`` in lib_cells.glsl steps one axis per crossing)."""
    width, height = texels
    per_t = np.abs(d[:, 0]) * width + np.abs(d[:, 1]) * height  # cells crossed per unit t
    t_hit = np.where(ref.hit, ref.t, 1.0)
    return per_t * np.maximum(t_hit - t_start, 0.0) + 1.0


def _interval_samples(
    pyramid: MinMaxPyramid, o: np.ndarray, d: np.ndarray, ref, block_level: int, check=None
) -> tuple[np.ndarray, np.ndarray]:
    """Per ray, the interval grid's cost for a block beam ``2**block_level`` cells wide: pass 1's share
    (reading the block's interval, and 2 x 2 pyramid nodes per step of its beam shared by the block's
    pixels), then, for the exact default, the cell walk from the block's bound for l + 2 cells and
    max-mip from level l (``methods/cells_maxmip.glsl``); and with the cell walk alone inside, every
    cell from the bound to the hit.  (default, cell walk alone)."""
    width, height = pyramid.texels
    t0, pass1_steps = _first_touch(pyramid, o, d, block_level, check)
    pass1 = 1.0 + 4.0 * pass1_steps / BLOCK_PIXELS
    per_t = np.abs(d[:, 0]) * width + np.abs(d[:, 1]) * height  # cells crossed per unit t
    to_hit = _cells_to_hit(pyramid.texels, d, ref, t0)
    span = np.maximum(np.abs(d[:, :2] * [width, height]).max(axis=1) * (1.0 - t0), 1.0)
    level = np.ceil(np.log2(span))
    walk = level + 2.0
    near = to_hit <= walk
    cost = np.where(near, to_hit, walk)
    far = np.flatnonzero(~near)
    if far.size:
        t_walked = t0[far] + walk[far] / np.maximum(per_t[far], 1e-30)
        sub = type(ref)(ref.hit[far], ref.t[far], ref.uv[far], ref.z[far])
        cost[far] += _maxmip_samples(pyramid, o[far], d[far], sub, t_walked, level[far], check)
    return pass1 + cost, pass1 + to_hit


class ProfileCancelled(Exception):
    """map_profile was asked to stop (its ``should_stop`` answered True) before it finished."""


class ProfileFailed(RuntimeError):
    """A height map's profile failed before; the message is the first failure's (it is not recomputed)."""


def _never() -> None:
    """The stop check of a profile nobody can cancel."""


def _stop_check(should_stop: Callable[[], bool] | None) -> Callable[[], None]:
    """A check to call between steps: raises ProfileCancelled once ``should_stop()`` is True."""
    if should_stop is None:
        return _never

    def check() -> None:
        if should_stop():
            raise ProfileCancelled

    return check


def map_profile(
    field: HeightField,
    *,
    rays: int = PROFILE_RAYS,
    seed: int = 0,
    should_stop: Callable[[], bool] | None = None,
) -> MapProfile:
    """Every candidate's error and cost on this map at every rung of the travel ladder (seconds, once).

    ``should_stop`` (a threading.Event's ``is_set``, say) is asked between steps: per rung and search,
    and per numpy step of the exact walks inside them (a grazing rung's walks take up to a second on a
    2048^2 map); once it answers True the profile raises ProfileCancelled within one step (a few ms)."""
    check = _stop_check(should_stop)
    rng = np.random.default_rng(seed)
    sample = _Sampler(field)
    index = {(c.method_id, c.density, c.refine, c.steps): k for k, c in enumerate(CANDIDATES)}
    errors = np.full((len(CANDIDATES), len(TRAVELS), rays), np.inf, dtype=np.float32)  # 2 MB at the defaults
    samples = np.full((len(CANDIDATES), len(TRAVELS)), np.inf)
    exact = np.zeros((len(BLOCK_LEVELS), len(TRAVELS)))
    cells = np.zeros((len(BLOCK_LEVELS), len(TRAVELS)))
    maxmip = np.zeros(len(TRAVELS))
    walk = np.zeros(len(TRAVELS))
    check()
    pyramid = build_minmax_pyramid(field)
    for k, travel in enumerate(TRAVELS):
        check()
        o, d = _rays(field, travel, rays, rng)
        ref = first_hit(field, o, d, 1.0, check=check)
        for j in BLOCK_LEVELS:
            default, cells_only = _interval_samples(pyramid, o, d, ref, j, check)
            exact[j, k], cells[j, k] = float(default.mean()), float(cells_only.mean())
        maxmip[k] = float(_maxmip_samples(pyramid, o, d, ref, check=check).mean())
        walk[k] = float(_cells_to_hit(pyramid.texels, d, ref, 0.0).mean())
        stages = [(density, 0, _linear_steps(field, d, density)) for density in DENSITIES]
        stages += [(0.0, n, np.full(rays, n, dtype=np.int64)) for n in FIXED_STEPS]
        for density, fixed, n in stages:
            check()
            if int(n.max()) > MAX_SIMULATED_STEPS:
                # Not replayed: its rays count as over the target, its cost as every step taken.
                for c, candidate in enumerate(CANDIDATES):
                    if (candidate.density, candidate.steps) == (density, fixed) and not candidate.exact:
                        samples[c, k] = float(n.mean()) + 1.0 + candidate.refine
                continue
            for (method_id, refine), (t, used) in _searches(sample, o, d, n).items():
                c = index[(method_id, density, refine, fixed)]
                errors[c, k] = np.sort(_uv_error(field, o, d, t, ref))
                samples[c, k] = float(used.mean())
    return MapProfile(
        (field.width, field.height),
        np.array(TRAVELS),
        CANDIDATES,
        errors,
        samples,
        exact,
        maxmip,
        cells,
        walk,
    )


def _subdivide(corners: np.ndarray, levels: int) -> np.ndarray:
    """(T, 3, 3) triangles -> (T * 4**levels, 3, 3), each split at its edge midpoints ``levels`` times."""
    for _ in range(levels):
        a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
        ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
        corners = np.stack(
            [np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))], axis=1
        ).reshape(-1, 3, 3)
    return corners


@dataclass(frozen=True)
class TravelTerms:
    """What view_travels needs of some pieces that no view changes: a view is then a few matrix products.

    Laid out component-major, so each per-view product is one BLAS call and each column a contiguous
    array (numpy's reductions over a short trailing axis cost more than the arithmetic).  P pieces:"""

    linear: np.ndarray  # (3, P, 3) row i of each piece's world -> texture map (uv in texels), linear part
    rc_top: np.ndarray  # (3, P) that linear part times the piece's top centre
    rc_bottom: np.ndarray  # (3, P) ... times its bottom centre
    middle: np.ndarray  # (4, 3, P) homogeneous corners of the piece halfway down the shell
    texel_area: np.ndarray  # (P,) the middle's area in texels
    scale: np.ndarray  # (P,) how many pieces each stands for (a dense mesh's triangles are sampled)

    @property
    def count(self) -> int:
        return int(self.texel_area.size)


def travel_terms(
    tex_from_world: np.ndarray,
    top: np.ndarray,
    bottom: np.ndarray,
    subdivisions: int = MAX_SUBDIVISIONS,
    scale: float = 1.0,
) -> TravelTerms:
    """view_travels' view-independent half (its arguments as it takes them; ``scale``: pieces per piece)."""
    pieces = 4**subdivisions
    top, bottom = _subdivide(top, subdivisions), _subdivide(bottom, subdivisions)
    rows = np.repeat(tex_from_world, pieces, axis=0)
    linear = rows[:, :, :3]
    middle = 0.5 * (top + bottom)
    texel = np.einsum("tij,tcj->tci", rows[:, :2, :3], middle) + rows[:, None, :2, 3]
    f1, f2 = texel[:, 1] - texel[:, 0], texel[:, 2] - texel[:, 0]
    homogeneous = np.concatenate([middle, np.ones(middle.shape[:2] + (1,))], axis=2)
    return TravelTerms(
        linear=np.ascontiguousarray(linear.transpose(1, 0, 2)),
        rc_top=np.ascontiguousarray(np.einsum("tij,tj->it", linear, top.mean(axis=1))),
        rc_bottom=np.ascontiguousarray(np.einsum("tij,tj->it", linear, bottom.mean(axis=1))),
        middle=np.ascontiguousarray(homogeneous.transpose(2, 1, 0)),
        texel_area=0.5 * np.abs(f1[:, 0] * f2[:, 1] - f1[:, 1] * f2[:, 0]),
        scale=np.full(top.shape[0], float(scale)),
    )


# The axis of TravelTerms' arrays that runs over pieces (join_terms concatenates along it).
_PIECE_AXIS = {"linear": 1, "rc_top": 1, "rc_bottom": 1, "middle": 2, "texel_area": 0, "scale": 0}


def join_terms(terms: list[TravelTerms]) -> TravelTerms:
    """Several surfaces' pieces as one set: one view evaluation for all of them."""
    if len(terms) == 1:
        return terms[0]
    return TravelTerms(
        **{
            name: np.concatenate([getattr(t, name) for t in terms], axis=axis)
            for name, axis in _PIECE_AXIS.items()
        }
    )


def view_travels(
    tex_from_world: np.ndarray,
    top: np.ndarray,
    bottom: np.ndarray,
    view,
    subdivisions: int = MAX_SUBDIVISIONS,
) -> tuple:
    """Travel (texels per unit height) and pixel weight of pieces of the base triangles as ``view`` sees them.

    ``tex_from_world``: (T, 3, 4) rows of each triangle's world -> texture map with uv scaled to texels
    (u * W, v * H); ``top``, ``bottom``: (T, 3, 3) world corners of each triangle at the top and the
    bottom of the shell.  Each triangle is cut into 4**subdivisions pieces; a piece's weight is its projected area in pixels (0 behind the camera, off screen or
    seen from below the shell), its travel the larger of the rays' to its top and to its bottom centre;
    with the eye inside the shell every piece has infinite travel (past every rung: an exact walk).
    """
    return terms_travels(travel_terms(tex_from_world, top, bottom, subdivisions), view)


# A piece holds the eye when the eye lies between its top and bottom and within this many times the
# square root of its texel area of its centre (a generous radius: thin pieces near a UV sphere's poles).
EYE_IN_PIECE_RADIUS = 3.0


def eye_in_shell(terms: TravelTerms, d_top: np.ndarray, d_bottom: np.ndarray) -> bool:
    """Whether the eye is inside the shell of any piece: between its top and bottom planes and over it.
    ``d_top``, ``d_bottom``: (3, P) each piece's top and bottom centres minus the eye, in its texture frame
    (texels, height).  A piece near a silhouette has the eye within its planes' heights but far off to the
    side: not inside."""
    between = (d_top[2] >= 0.0) & (d_bottom[2] < 0.0)
    over = np.hypot(d_top[0], d_top[1]) <= EYE_IN_PIECE_RADIUS * np.sqrt(terms.texel_area)
    return bool(np.any(between & over))


def terms_travels(terms: TravelTerms, view) -> tuple:
    """view_travels from precomputed TravelTerms: the per-view half (weights times each piece's scale)."""
    view_proj = np.asarray(view.view_projection, dtype=np.float64)
    inv_view = np.linalg.inv(np.asarray(view.view_matrix, dtype=np.float64))
    orthographic = abs(view.projection[3, 3]) > 0.5
    count = terms.count
    linear = terms.linear.reshape(3 * count, 3)
    if orthographic:  # every ray has the view's direction: rows times it, the same for top and bottom
        d_top = d_bottom = (linear @ -inv_view[:3, 2]).reshape(3, count)
    else:  # rows times (centre - eye): the centres' products are kept, the eye's is one product a view
        eye = (linear @ inv_view[:3, 3]).reshape(3, count)
        d_top, d_bottom = terms.rc_top - eye, terms.rc_bottom - eye
    with np.errstate(divide="ignore", invalid="ignore"):
        travel_top = np.where(d_top[2] < 0.0, np.hypot(d_top[0], d_top[1]) / np.abs(d_top[2]), 0.0)
        travel_bottom = np.where(
            d_bottom[2] < 0.0, np.hypot(d_bottom[0], d_bottom[1]) / np.abs(d_bottom[2]), 0.0
        )
    travel = np.nan_to_num(np.maximum(travel_top, travel_bottom), nan=0.0, posinf=np.inf)
    if not orthographic and eye_in_shell(terms, d_top, d_bottom):
        # Rays that start inside the shell, which no rung of the profile replays (they enter at the top):
        # linear searches were seen to miss by 5 texels where the model predicted the target met (the
        # hard scene camera_inside_shell, secant at 0.5 steps per texel).  Past the ladder: exact.
        travel = np.full_like(travel, np.inf)
    h = (view_proj @ terms.middle.reshape(4, 3 * count)).reshape(4, 3, count)  # clip space, per corner
    w = h[3]
    ahead = (w[0] > 0.0) & (w[1] > 0.0) & (w[2] > 0.0)
    safe_w = np.where(w > 0.0, w, 1.0)
    x, y = h[0] / safe_w, h[1] / safe_w  # NDC
    on_screen = (
        (np.minimum(np.minimum(x[0], x[1]), x[2]) <= 1.0)
        & (np.maximum(np.maximum(x[0], x[1]), x[2]) >= -1.0)
        & (np.minimum(np.minimum(y[0], y[1]), y[2]) <= 1.0)
        & (np.maximum(np.maximum(y[0], y[1]), y[2]) >= -1.0)
    )
    half_w, half_h = 0.5 * view.width, 0.5 * view.height
    e1x, e1y = (x[1] - x[0]) * half_w, (y[1] - y[0]) * half_h
    e2x, e2y = (x[2] - x[0]) * half_w, (y[2] - y[0]) * half_h
    area = np.minimum(0.5 * np.abs(e1x * e2y - e1y * e2x), float(view.width * view.height))
    weight = np.where((d_bottom[2] < 0.0) & ahead & on_screen, area * terms.scale, 0.0)
    # Texels per pixel from the piece's texel-space and screen areas: a block's beam is that times its
    # side wide, which sets how tight pass 1's bound is (the profile's block levels).
    with np.errstate(divide="ignore", invalid="ignore"):
        beam = BLOCK_SIDE * np.sqrt(terms.texel_area / np.maximum(area, 1e-12))
        level = np.clip(np.ceil(np.log2(np.maximum(beam, 1.0))), BLOCK_LEVELS[0], BLOCK_LEVELS[-1])
    return travel, weight, np.nan_to_num(level, nan=BLOCK_LEVELS[-1]).astype(np.int64)


def _rungs(profile: MapProfile, travel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each travel's rung below, its fraction of the way (in log2 travel) to the rung above, and whether
    it lies past the ladder (no rung speaks for it)."""
    rungs = np.log2(profile.travels)
    log_travel = np.log2(np.maximum(travel, 1e-30))
    position = np.clip(log_travel, rungs[0], rungs[-1])
    below = np.clip(np.searchsorted(rungs, position, side="right") - 1, 0, len(rungs) - 2)
    fraction = np.clip((position - rungs[below]) / (rungs[below + 1] - rungs[below]), 0.0, 1.0)
    beyond = log_travel > rungs[-1] + 0.5
    return below, fraction, beyond


def _weighted_percentiles(values: np.ndarray, share: np.ndarray, qs: tuple[float, ...]) -> list[float]:
    """The values at cumulative shares ``qs`` (one sort for all of them)."""
    if values.size == 0:
        return [0.0 for _ in qs]
    order = np.argsort(values)
    cumulative = np.cumsum(share[order])
    at = np.minimum(np.searchsorted(cumulative, np.asarray(qs)), values.size - 1)
    return [float(v) for v in values[order][at]]


def _level_rung_weights(
    profile: MapProfile, share: np.ndarray, block_level: np.ndarray, rungs: tuple
) -> np.ndarray:
    """(J, K) the pixels' shares summed per (block beam level, rung), split between the two rungs around
    each pixel's travel: every per-pixel figure the choice needs is then a product with a small table."""
    below, fraction, _ = rungs
    k = len(profile.travels)
    cells = profile.exact_samples.shape[0] * k
    index = block_level * k + below
    weights = np.bincount(index, share * (1.0 - fraction), minlength=cells)
    weights += np.bincount(index + 1, share * fraction, minlength=cells)
    return weights.reshape(-1, k)


def exact_walk_samples(
    profile: MapProfile, travel: np.ndarray, share: np.ndarray, block_level: np.ndarray, weights=None
) -> dict[str, float]:
    """The exact walks' samples summed over pixels weighted by ``share`` (Σ share = the part's share of
    the view), by EXACT_WALKS key: the interval grid (its default inner walk), max-mip alone, the interval
    grid over the cell walk alone and the cell walk alone; the profile's replays, each pixel at its travel
    and block beam level (``weights``: _level_rung_weights of these pixels where the caller has them)."""
    if weights is None:
        weights = _level_rung_weights(profile, share, block_level, _rungs(profile, travel))
    per_rung = weights.sum(axis=0)
    return {
        EXACT: float(np.sum(profile.exact_samples * weights)),
        EXACT_MAXMIP: float(profile.maxmip_samples @ per_rung),
        EXACT_CELLS: float(np.sum(profile.cells_samples * weights)),
        EXACT_CELL_WALK: float(profile.walk_samples @ per_rung),
    }


def choose(parts: list[tuple], target: float) -> Choice:
    """The cheapest candidate whose predicted share of pixels over ``target`` texels is in budget.

    ``parts``: (profile, travel, weight, block level) per surface drawn with the one setting (its map
    profile and view_travels' output); the budgets hold over all their pixels together.  Each pixel's
    figures are the profile's, interpolated in log2 travel between the rungs around it; the pixels are
    first summed into per-rung weights, so a frame costs a few small array operations per candidate.
    Costs are weighed in POM layers (sample_costs(): SAMPLE_COST, or a calibration measured on this GPU).
    """
    total = float(sum(part[2].sum() for part in parts))
    if total <= 0.0:  # the view shows none of it (or the model cannot tell what): nothing to save on
        return Choice(Candidate(EXACT), 0.0, 0.0, 0.0, 0.0, 0.0)
    travel = np.concatenate([part[1] for part in parts])
    share_all = np.concatenate([part[2] for part in parts]) / total
    seen = share_all > 0.0  # pieces out of sight weigh nothing: the percentiles sort only the others
    p50, p99 = _weighted_percentiles(travel[seen], share_all[seen], (0.5, 0.99))
    rung_weights = []  # per part: (K,) each rung's share of the pixels, split by the interpolation
    beyond_share = 0.0
    walk_samples = dict.fromkeys(EXACT_WALKS, 0.0)
    for profile, t, w, block_level in parts:
        rungs = _rungs(profile, t)
        share = w / total
        weights = _level_rung_weights(profile, share, block_level, rungs)
        rung_weights.append(weights.sum(axis=0))
        beyond_share += float(share[rungs[2]].sum())
        for walk, samples in exact_walk_samples(profile, t, share, block_level, weights).items():
            walk_samples[walk] += samples

    def mean_over_pixels(table_of) -> np.ndarray:
        """Σ over parts of rung weights · table: tables (C, K) -> (C,)."""
        return sum(table_of(part[0]) @ weights for part, weights in zip(parts, rung_weights))

    # The exact walks, the cheapest by the replays: the interval grid; max-mip alone (grazing views and
    # minified maps, where pass 1's beams are loose); the interval grid over the cell walk alone (short
    # intervals: no max-mip set-up) and the cell walk alone (steep views of texel-sharp maps, whose rays
    # hit within a few cells of the top: no pass 1 either), both only where every pixel's travel is on
    # the ladder, since past its top the cell walk's cost grows with the travel and the top rung's
    # figures would understate it.
    walks = [(EXACT, walk_samples[EXACT]), (EXACT_MAXMIP, walk_samples[EXACT_MAXMIP])]
    if beyond_share == 0.0:
        walks += [(EXACT_CELLS, walk_samples[EXACT_CELLS]), (EXACT_CELL_WALK, walk_samples[EXACT_CELL_WALK])]
    costs = _sample_costs[0]  # one read: a calibration applied meanwhile changes the next choice
    method_id, exact_samples = min(walks, key=lambda walk: walk[1] * costs[walk[0]])
    exact_candidate = Candidate(method_id)
    exact_cost = exact_samples * costs[method_id]
    best = Choice(exact_candidate, 0.0, exact_samples, exact_samples, p50, p99)
    if beyond_share > EXCEED_BUDGET:
        return best
    wrong_budget = WRONG_BUDGET_LOOSE if target >= LOOSE_TARGET else WRONG_BUDGET_STRICT
    samples = mean_over_pixels(lambda p: p.samples)
    over = mean_over_pixels(lambda p: p.exceed(target))
    wrong = mean_over_pixels(lambda p: p.exceed(max(WRONG_TEXELS, target)))
    unit = np.array([costs[c.method_id] for c in CANDIDATES])
    cost = np.where((over <= EXCEED_BUDGET) & (wrong <= wrong_budget), samples * unit, np.inf)
    c = int(np.argmin(cost))
    if cost[c] < exact_cost:
        best = Choice(
            CANDIDATES[c], float(over[c]), float(samples[c]), exact_samples, p50, p99, exact_candidate
        )
    elif np.isfinite(cost[c]):
        best = Choice(exact_candidate, 0.0, exact_samples, exact_samples, p50, p99, rival=CANDIDATES[c])
    return best


# ---- Per surface and view ------------------------------------------------------------------------

# Profiles by height-map content key, oldest first, and the keys whose profile failed (with the message).
# The viewport's worker thread stores here while the draw callback reads: every access holds the lock.
_PROFILES: dict[str, MapProfile] = {}
_PROFILE_FAILURES: dict[str, str] = {}
_PROFILES_LOCK = threading.Lock()
_PROFILES_KEPT = 16  # height maps whose profile is kept (about 2 MB each at the default ray count)


def cached_profile(surface: Surface) -> MapProfile | None:
    """The surface's map profile if it was computed already (profile_for computes it)."""
    with _PROFILES_LOCK:
        return _PROFILES.get(surface.height_key)


def profile_failure(surface: Surface) -> str | None:
    """Why the surface's map profile failed, if it did (remembered until forget_profiles)."""
    with _PROFILES_LOCK:
        return _PROFILE_FAILURES.get(surface.height_key)


def store_profile(key: str, profile: MapProfile) -> None:
    """Keep a profile under its height key, dropping the oldest past _PROFILES_KEPT."""
    with _PROFILES_LOCK:
        _PROFILES.pop(key, None)
        _PROFILES[key] = profile
        while len(_PROFILES) > _PROFILES_KEPT:
            del _PROFILES[next(iter(_PROFILES))]


def remember_failure(key: str, message: str) -> None:
    """A profile that failed is not recomputed at each view: profile_for raises ProfileFailed instead."""
    with _PROFILES_LOCK:
        _PROFILE_FAILURES[key] = message


def forget_profiles(*, failures_only: bool = False) -> None:
    """Drop the remembered failures (a file load may retry them) and, unless ``failures_only``, the profiles."""
    with _PROFILES_LOCK:
        _PROFILE_FAILURES.clear()
        if not failures_only:
            _PROFILES.clear()


def profile_for(surface: Surface, should_stop: Callable[[], bool] | None = None) -> MapProfile:
    """The surface's map profile, computed once per height map (by content key).  Pure numpy on data it
    does not change, so a worker thread may run it (render/choice_profiles.py runs map_profile itself, to
    store only what is still wanted).  A failure is remembered: asked again, it raises ProfileFailed."""
    key = surface.height_key
    profile = cached_profile(surface)
    if profile is not None:
        return profile
    failure = profile_failure(surface)
    if failure is not None:
        raise ProfileFailed(failure)
    try:
        profile = map_profile(surface.field, should_stop=should_stop)
    except ProfileCancelled:
        raise
    except Exception as error:
        remember_failure(key, f"{type(error).__name__}: {error}")
        raise
    store_profile(key, profile)
    return profile


# The pieces' view-independent terms, per (shell, map size, piece budget), by content key: a view change
# is then a few matrix products (terms_travels).  Read and written on the main thread only (the viewport's
# pick, the bake); the profile worker never touches them.  Bounded by pieces held (about 230 bytes each):
# 64 surfaces judged alone, or hundreds judged together (each then gets MAX_VIEW_PIECES / n pieces).
_TERMS: dict[tuple, TravelTerms] = {}
_JOINED: dict[tuple, TravelTerms] = {}  # sets of surfaces judged together, their terms joined
_PIECES_KEPT = 64 * MAX_VIEW_PIECES  # per cache


def _keep(cache: dict, key, value: TravelTerms) -> TravelTerms:
    cache.pop(key, None)
    held = sum(t.count for t in cache.values())
    while cache and held + value.count > _PIECES_KEPT:
        held -= cache.pop(next(iter(cache))).count
    cache[key] = value
    return value


def surface_terms(surface: Surface, budget: int = MAX_VIEW_PIECES) -> TravelTerms:
    """The TravelTerms of about ``budget`` pieces of a core.records.Surface's base triangles (kept): a light
    mesh's triangles cut into up to 4**MAX_SUBDIVISIONS pieces, a dense one's sampled, every n-th, each
    then standing for n."""
    key = (surface.shell_key, surface.field.width, surface.field.height, budget)
    terms = _TERMS.get(key)
    if terms is not None:
        return terms
    shell = surface.shell
    count = shell.triangle_count
    subdivisions = 0
    while subdivisions < MAX_SUBDIVISIONS and count * 4 ** (subdivisions + 1) <= budget:
        subdivisions += 1
    stride = max(1, math.ceil(count / budget))
    picked = np.arange(0, count, stride)
    # The shell's first 3 T vertices are its cap, one triangle per base triangle in order; one unit of
    # texture-space z below it (the map's z column) is the shell's bottom.
    top = np.asarray(shell.position[: 3 * count], dtype=np.float64).reshape(count, 3, 3)[picked]
    bottom = top - np.asarray(shell.tri_world_from_tex[picked, :, 2], dtype=np.float64)[:, None, :]
    rows = np.array(shell.tri_tex_from_world[picked], dtype=np.float64)
    rows[:, 0] *= surface.field.width  # uv -> texels
    rows[:, 1] *= surface.field.height
    terms = travel_terms(rows, top, bottom, subdivisions, scale=count / picked.size)
    return _keep(_TERMS, key, terms)


def surface_travels(surface: Surface, view: View) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """view_travels for a core.records.Surface's base triangles (about MAX_VIEW_PIECES pieces of them)."""
    return terms_travels(surface_terms(surface), view)


def surfaces_travels(surfaces: list[Surface], view: View, budget: int = MAX_VIEW_PIECES) -> tuple:
    """view_travels of several surfaces at once, ``budget`` pieces over all of them (each its share, its
    pieces weighted by how many they stand for): the pick for n objects costs about what one costs."""
    each = max(1, budget // max(len(surfaces), 1))
    if len(surfaces) == 1:
        return terms_travels(surface_terms(surfaces[0], each), view)
    key = tuple((s.shell_key, s.field.width, s.field.height, each) for s in surfaces)
    joined = _JOINED.get(key)
    if joined is None:
        joined = _keep(_JOINED, key, join_terms([surface_terms(s, each) for s in surfaces]))
    return terms_travels(joined, view)


def choose_for_view(
    surfaces: list[Surface], view: View, target: float, profiles: list | None = None
) -> Choice:
    """One setting for these core.records.Surface records drawn together in ``view`` (``profiles``: their
    map profiles, computed here when not given).  Surfaces of one map are judged as one set of pieces
    (MAX_VIEW_PIECES over all of them); the budgets hold over all their pixels together."""
    profiles = profiles or [profile_for(surface) for surface in surfaces]
    by_map: dict[int, tuple[MapProfile, list[Surface]]] = {}
    for profile, surface in zip(profiles, surfaces):
        by_map.setdefault(id(profile), (profile, []))[1].append(surface)
    budget = max(1, MAX_VIEW_PIECES // len(surfaces)) * len(surfaces)  # each surface the same share
    parts = [
        (profile, *surfaces_travels(members, view, budget * len(members) // len(surfaces)))
        for profile, members in by_map.values()
    ]
    return choose(parts, target)


def map_extent(surfaces: list[Surface]) -> tuple[int, float]:
    """The largest height-map side (texels) and the longest UV extent of these surfaces: what the step caps
    of core/step_policy are sized by (a grazing ray can cross the whole extent)."""
    size = max(max(s.field.width, s.field.height) for s in surfaces)
    travel_uv = max(
        max(s.shell.uv_domain[2] - s.shell.uv_domain[0], s.shell.uv_domain[3] - s.shell.uv_domain[1], 1e-6)
        for s in surfaces
    )
    return size, travel_uv


def automatic_settings(surfaces: list[Surface], view: View, material: Mapping) -> MethodSettings:
    """The Automatic method's pick for these surfaces in ``view``; ``material``: settings by the
    PropertyGroup's field names (error_target, flips, ...), the method being Automatic whatever it says."""
    size, travel_uv = map_extent(surfaces)
    base = settings_for(
        {**material, "method": methods.AUTOMATIC}, texture_size=(size, size), max_travel_uv=travel_uv
    )
    return settings_for_view(MethodSettings(**base), surfaces, view)


def settings_for_view(
    settings: MethodSettings, surfaces: list[Surface], view: View, profiles: list | None = None
) -> MethodSettings:
    """The Automatic method's settings for these surfaces in this view (``settings``: its exact fallback)."""
    if not settings.automatic:
        return settings
    choice = choose_for_view(surfaces, view, settings.error_target, profiles)
    candidate = choice.candidate
    chosen_by = f"{candidate.label()}: {choice.reason}"
    if candidate.exact:
        return settings.with_(chosen_by=chosen_by, **EXACT_WALK_FIELDS[candidate.method_id])
    size, travel_uv = map_extent(surfaces)
    if candidate.steps:  # fixed steps over the height, as the panel's Fixed Steps quality draws them
        fields = {
            "steps": candidate.steps,
            "refine": candidate.refine,
            "auto_steps": False,
            "step_density": 1.0,
        }
    else:
        fields = budgets(
            candidate.method_id,
            settings.error_target,
            size,
            travel_uv * size,
            density=candidate.density,
            refine=candidate.refine,
        )
    return settings.with_(method_id=candidate.method_id, chosen_by=chosen_by, **fields)
