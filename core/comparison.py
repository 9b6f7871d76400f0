# SPDX-License-Identifier: GPL-3.0-or-later
"""What a bake compares and how: the method plan and per-pixel metrics (no Blender).

A bake renders one view with several methods at a few quality settings each
(``default_plan``), then judges every render against the subdivided ground
truth (``compare_to_ground_truth``: same buffers, rasterised from the real
mesh) and against the exact per-pixel reference (``compare_to_reference``:
core/evaluate.py's traced hits, in the same texture-space maps).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import methods as method_catalogue
from . import metrics, step_policy

# Blender's render tests (tests/python/modules/render_report.py): a pixel fails above
# 0.016 and an image fails when more than 1% of its pixels fail.
FAIL_THRESHOLD = 0.016
FAIL_PERCENT = 1.0
DIFF_SCALE = 16.0  # idiff -scale 16, as those tests magnify the difference image
# Steps per pixel a bake accepts: the panel's own limit.  POM at 1024 steps took 1.04 s per 640x360
# frame on llvmpipe (256² bricks plane at 30°; 16 steps: 52 ms); POM:100000 took 91 s.  Frames
# much past a second are what GPU drivers' watchdogs kill.
MAX_STEPS = step_policy.MAX_STEPS
STEP_CAP_REASON = (
    f"more than {MAX_STEPS} steps makes a frame run past about a second, which GPU drivers "
    "abort (the panel stops at the same limit)"
)


@dataclass(frozen=True)
class PlanEntry:
    """One render of the bake: a method at one quality setting."""

    method_id: str  # INTERVAL or a catalogue id
    setting: str  # short label of the quality setting ("16 steps")
    params: dict = field(default_factory=dict)  # MethodSettings fields

    @property
    def family(self) -> str:
        if self.method_id == method_catalogue.AUTOMATIC:
            return method_catalogue.AUTOMATIC_LABEL
        if self.method_id == "INTERVAL":
            inner = self.params.get("inner", method_catalogue.INTERVAL_INNER_METHODS[0])
            return f"Interval grid + {method_catalogue.method(inner).label}"
        return method_catalogue.method(self.method_id).label

    @property
    def slug(self) -> str:
        text = f"{self.method_id}_{self.setting}".lower()
        return "".join(c if c.isalnum() else "_" for c in text).strip("_")


# The Automatic method's rows: the benchmark's strict and loose accuracies (p99 texels).
AUTOMATIC_TARGETS = (0.05, 0.5)
EXACT_INNER = method_catalogue.INTERVAL_INNER_METHODS[0]


def automatic_entry(target: float) -> PlanEntry:
    return PlanEntry(method_catalogue.AUTOMATIC, f"target {target:g} texel", {"error_target": float(target)})


def _steps(method_id: str, counts, **extra) -> list[PlanEntry]:
    return [PlanEntry(method_id, f"{n} steps", {"steps": n, **extra}) for n in counts]


def default_plan() -> list[PlanEntry]:
    """Every default method at one to three quality settings (the speed-vs-error curves).

    First the Automatic method (the panel's default) at a strict and a loose error target: what it picks
    for the camera's view, judged like every other row.  The interval grid appears twice: exact (its
    default inner search, cell walk then max-mip, at two block sizes) and with a secant search at two
    step densities, the cheap approximate use.
    """
    plan = [automatic_entry(target) for target in AUTOMATIC_TARGETS]
    plan += [
        PlanEntry("INTERVAL", f"exact, {b}x{b} blocks", {"inner": EXACT_INNER, "block": b}) for b in (8, 4)
    ]
    plan += [
        PlanEntry(
            "INTERVAL",
            f"{d:g} steps/texel",
            {"inner": "SECANT", "auto_steps": True, "steps": 512, "step_density": d},
        )
        for d in (0.5, 1.0)
    ]
    plan += [PlanEntry("CELLS", "exact")]
    plan += _steps("POM", (8, 16, 32))
    plan += _steps("RELIEF", (8, 16, 32), refine=6)
    plan += _steps("SECANT", (8, 16, 32), refine=4)
    plan += [PlanEntry("MAXMIP", "exact")]
    plan += [PlanEntry("PARALLAX", "1 fetch"), PlanEntry("BUMP", "no search")]
    return plan


def parse_methods(tokens: list[str]) -> list[PlanEntry]:
    """``ID`` (every default setting of that method) or ``ID:N`` (N steps; for INTERVAL, the default exact
    interval grid with N x N blocks; for AUTO, the Automatic method at an error target of N texels)."""
    plan = default_plan()
    known = {method_catalogue.AUTOMATIC, "INTERVAL", *method_catalogue.METHODS_BY_ID}
    out: list[PlanEntry] = []
    for token in tokens:
        for part in token.split(","):
            part = part.strip()
            if not part:
                continue
            name, _, value = part.partition(":")
            name = name.upper()
            if name not in known:
                raise ValueError(f"unknown method {name!r}; known: {', '.join(sorted(known))}")
            if not value:
                entries = [e for e in plan if e.method_id == name]
                out += entries or [
                    PlanEntry(
                        name,
                        "default",
                        {
                            "steps": max(method_catalogue.method(name).steps, 1),
                            "refine": method_catalogue.method(name).refine,
                        },
                    )
                ]
                continue
            try:
                number = float(value)
            except ValueError:
                raise ValueError(f"method setting {part!r}: expected ID:NUMBER") from None
            if name == method_catalogue.AUTOMATIC:
                if not number > 0:
                    raise ValueError(
                        f"method setting {part!r}: AUTO:N takes an error target in texels, above 0"
                    )
                out.append(automatic_entry(number))
            elif name == "INTERVAL":
                block = int(number)
                if block not in method_catalogue.BLOCK_SIZES:
                    raise ValueError(
                        f"method setting {part!r}: INTERVAL:N takes a block size, one of "
                        f"{', '.join(map(str, method_catalogue.BLOCK_SIZES))}"
                    )
                out.append(
                    PlanEntry(name, f"exact, {block}x{block} blocks", {"inner": EXACT_INNER, "block": block})
                )
            else:
                if number != int(number) or not 1 <= number <= MAX_STEPS:
                    raise ValueError(
                        f"method setting {part!r}: steps must be a whole number from 1 to {MAX_STEPS}; "
                        f"{STEP_CAP_REASON}"
                    )
                refine = method_catalogue.method(name).refine
                out.append(PlanEntry(name, f"{int(number)} steps", {"steps": int(number), "refine": refine}))
    if not out:
        raise ValueError("no methods given")
    return out


# ---- Metrics -----------------------------------------------------------------------------------


@dataclass
class Buffers:
    """The buffers a comparison reads (a RenderResult has them all)."""

    mask: np.ndarray  # (H, W) bool
    uv: np.ndarray  # (H, W, 2)
    height: np.ndarray | None  # (H, W) texture-space z (None: Cycles' passes have none)
    view_depth: np.ndarray  # (H, W) planar: distance along the camera's axis
    normal: np.ndarray | None = None  # (H, W, 3)
    color: np.ndarray | None = None  # (H, W, 3)
    map_id: np.ndarray | None = None  # (H, W) global base-triangle id


@dataclass(frozen=True)
class SurfaceInfo:
    """Per drawn surface: its texel size, wrap and the world thickness of its shell."""

    width: int
    height: int
    wrap: str
    id_offset: int
    triangles: int
    thickness: float  # world distance between z = 0 and z = 1


def surface_of(map_id: np.ndarray, surfaces: list[SurfaceInfo]) -> np.ndarray:
    out = np.full(map_id.shape, -1, dtype=np.int64)
    for index, s in enumerate(surfaces):
        out[(map_id >= s.id_offset) & (map_id < s.id_offset + s.triangles)] = index
    return out


def uv_error_map(a: Buffers, b: Buffers, surfaces: list[SurfaceInfo], which: np.ndarray) -> np.ndarray:
    """(H, W) uv distance in texels of the surface at each pixel; nan where either side misses."""
    out = np.full(a.mask.shape, np.nan)
    both = a.mask & b.mask
    for index, s in enumerate(surfaces):
        sel = both & (which == index)
        out[sel] = metrics.uv_error_texels(a.uv[sel], b.uv[sel], (s.width, s.height), s.wrap)
    return out


def _thickness_map(which: np.ndarray, surfaces: list[SurfaceInfo]) -> np.ndarray:
    values = np.array([s.thickness for s in surfaces] + [np.nan])
    return values[np.where(which >= 0, which, len(surfaces))]


def compare_buffers(
    method: Buffers,
    truth: Buffers,
    surfaces: list[SurfaceInfo],
    *,
    exclude: np.ndarray | None = None,
    error_map: str = "uv",
) -> tuple[dict, np.ndarray]:
    """Every figure of `method` against `truth`, and one per-pixel error map (nan off-surface).

    The one judge of the bake: the truth is the exact reference, the ground-truth mesh or Cycles' passes
    (core/cycles_compare.py).  Pixels are told to their surface by the truth's map id, else the method's;
    with neither (Cycles' passes against a bare buffer) there must be one surface.  ``exclude`` (H, W) drops
    pixels from the error statistics, not from coverage.  ``error_map``: "uv" (texels) or "depth" (fraction
    of the displacement range).
    """
    ids = truth.map_id if truth.map_id is not None else method.map_id
    if ids is None:
        if len(surfaces) != 1:
            raise ValueError("buffers without map ids can only be compared on one surface")
        which = np.where(method.mask | truth.mask, 0, -1)
    else:
        which = surface_of(
            np.where(truth.mask, ids, method.map_id if method.map_id is not None else ids), surfaces
        )
    both = method.mask & truth.mask
    if exclude is not None:
        both = both & ~np.asarray(exclude, bool)
    uv_err = uv_error_map(method, truth, surfaces, which)
    depth = np.abs(method.view_depth.astype(np.float64) - truth.view_depth)
    rel = depth / _thickness_map(which, surfaces)
    out = {
        "coverage": metrics.coverage(method.mask, truth.mask),
        "uv_error_texels": metrics.summarize(uv_err[both]),
        "wrong_hit_rate": metrics.wrong_hits(uv_err[both]),
        "depth_error_world": metrics.summarize(depth[both]),
        "depth_error_relative": metrics.summarize(rel[both]),
    }
    if method.height is not None and truth.height is not None:  # Cycles has no texture-space height
        out["height_error"] = metrics.summarize(metrics.depth_error(method.height, truth.height)[both])
    if method.normal is not None and truth.normal is not None:
        out["normal_error_deg"] = metrics.summarize(
            metrics.normal_angle_deg(method.normal, truth.normal)[both]
        )
    if method.color is not None and truth.color is not None:
        out["color_rmse"] = metrics.rmse(method.color, truth.color)
        out["color_psnr"] = metrics.psnr(method.color, truth.color)
    if error_map == "depth":
        return out, np.where(both, rel, np.nan)
    return out, uv_err


def cycles_row(figures: dict, every_pixel: dict | None = None, edge_pixels: int = 0) -> dict:
    """The headline figures against Cycles (results.json's ``vs_cycles``), from compare_buffers' dict with
    Cycles' occlusion edges excluded (``edge_pixels`` of them) and, when given, the same comparison on every
    pixel both cover (``every_pixel``): percentages of the pixels Cycles covers and of the displacement
    range."""
    cov, depth = figures["coverage"], figures["depth_error_relative"]
    extra = {}
    if every_pixel is not None:
        extra = {
            "depth_p99_all_pct": 100.0 * every_pixel["depth_error_relative"]["p99"],
            "uv_p99_all_texels": every_pixel["uv_error_texels"]["p99"],
        }
    return {
        "coverage_mismatch_pct": 100.0 * cov["mismatch_rate"],
        "depth_p50_pct": 100.0 * depth["p50"],
        "depth_p95_pct": 100.0 * depth["p95"],
        "depth_p99_pct": 100.0 * depth["p99"],
        "normal_p95_deg": figures.get("normal_error_deg", {}).get("p95", float("nan")),
        "uv_p99_texels": figures["uv_error_texels"]["p99"],
        "covered": cov["ref_hits"],
        "only_method": cov["extra"],
        "only_cycles": cov["holes"],
        "compared": depth["count"],
        "edge_pixels": int(edge_pixels),
        "edge_pct": 100.0 * edge_pixels / cov["ref_hits"] if cov["ref_hits"] else 0.0,
        **extra,
    }


def reference_buffers(
    ref_mask: np.ndarray,
    ref_uv: np.ndarray,
    ref_z: np.ndarray,
    ref_ids: np.ndarray,
    tri_world_from_tex: np.ndarray,
    view_matrix: np.ndarray,
) -> Buffers:
    """The exact reference as Buffers: its world hit from the map it was traced in, then view depth."""
    mask = ref_mask & (ref_ids >= 0)
    depth = np.zeros(mask.shape)
    if mask.any():
        rows = tri_world_from_tex[ref_ids[mask]]  # (N, 3, 4)
        p = np.concatenate([ref_uv[mask], ref_z[mask][:, None]], axis=1)
        world = np.einsum("nij,nj->ni", rows[:, :, :3], p) + rows[:, :, 3]
        vm = np.asarray(view_matrix, dtype=np.float64)
        depth[mask] = -(world @ vm[2, :3] + vm[2, 3])
    return Buffers(
        mask=mask,
        uv=np.nan_to_num(ref_uv),
        height=np.nan_to_num(ref_z),
        view_depth=depth,
        map_id=np.where(mask, ref_ids, -1),
    )


def pareto_front(points: list[dict], x: str = "time_ms", y: str = "error") -> list[int]:
    """Indices of the points no other point beats on both `x` and `y` (lower is better), by increasing x."""
    order = sorted(range(len(points)), key=lambda i: (points[i][x], points[i][y]))
    front, best = [], float("inf")
    for i in order:
        if points[i][y] < best:
            front.append(i)
            best = points[i][y]
    return front
