# SPDX-License-Identifier: GPL-3.0-or-later
"""Step counts from an error target: the quality model behind the panel's AUTO mode.

Pure Python (no bpy).  ``settings_for`` maps a material's settings (a plain
mapping with the PropertyGroup's field names) to the fields of
``core.records.MethodSettings``.

The model, in texels of the height map (what the error target is in):

* Linear stage.  With ``auto_steps`` the shader takes
  ``ceil(travel_texels * step_density)`` linear steps over a ray's search
  interval (``linear_steps`` in ``gpu_shaders/lib_common.glsl``), so the step
  spacing along the ray's texture-space footprint is ``1 / step_density``
  texels.  A bilinear height field can hold a feature one texel wide, so a
  spacing above one texel can step over it whatever the refinement: the
  density never goes below 1 step per texel for targets under half a texel.
  Coarser targets (>= 0.5 texel) are allowed a spacing of ``2 * target``:
  the artist asked for a draft.
* Refinement.  After the linear stage the hit lies in a bracket one spacing
  wide.  Bisection halves it per iteration and the Illinois secant is never
  slower on the smooth bilinear patches, so ``refine`` iterations leave at
  most ``spacing / 2**refine``; ``refine = ceil(log2(spacing / target))``.
  At the default 0.05 texels: 1 step per texel, 5 iterations.
* Methods without refinement: POM interpolates once between the bracket ends,
  which leaves about a quarter of the spacing on smooth cells, so its density
  is ``1 / (4 * target)``; plain linear search ends within half a spacing:
  ``1 / (2 * target)``.  Both are capped (``MAX_DENSITY``) because a
  sub-0.1-texel spacing costs more than the traversal methods.
* Cap.  ``steps`` is only the cap in AUTO mode: the longest texture-space
  travel a ray can have, ``max_travel_uv`` (the shell's UV extent, a grazing
  ray crosses it all) times the texture size, times the density; clamped to
  ``[MIN_CAP, MAX_STEPS]`` (the property's own range).
* Traversal methods (MAXMIP) get a node budget of a few visits per level plus
  one per texel crossed; cone and sphere stepping keep their catalogue steps
  scaled by ``log2`` of the texture size (they are safe: the target does not
  change what they hit, only when they stop).

FIXED mode passes the artist's steps and refine through unchanged.

The Automatic method (``method`` AUTO, the default) starts as the exact default here, marked
``automatic``; per view, ``core/method_choice.settings_for_view`` replaces it with the cheapest
setting predicted to meet the error target, budgeted by ``budgets`` below.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from . import methods

MAX_STEPS = 1024  # the panel property's max
MIN_CAP = 8
MAX_DENSITY = 8.0  # linear steps per texel
MAX_REFINE = 16  # 2**-16 texel: below float32 resolution of t on any sane shell
REFINING = frozenset({"SECANT", "RELIEF", "RELAXED_CONE"})


def density_for(method_id: str, error_target: float) -> float:
    """Linear steps per texel of travel that keep the linear stage's error under the target."""
    target = max(float(error_target), 1e-4)
    if method_id in REFINING:
        density = 1.0 if target < 0.5 else 1.0 / (2.0 * target)
    elif method_id == "POM":
        density = 1.0 / (4.0 * target)
    else:  # LINEAR and anything that only uses linear_steps as a fallback
        density = 1.0 / (2.0 * target)
    return float(min(max(density, 1.0 / 64.0), MAX_DENSITY))


def refine_for(method_id: str, error_target: float, density: float) -> int:
    """Refinement iterations that shrink a bracket of one linear spacing to the target."""
    target = max(float(error_target), 1e-4)
    if method_id in REFINING:
        spacing = 1.0 / density
        return int(min(max(math.ceil(math.log2(spacing / target)), 0), MAX_REFINE))
    if method_id == "BINARY":
        return 0  # set from the travel in settings_for
    return int(methods.method(method_id).refine)


def settings_for(
    material: Mapping, *, texture_size: tuple[int, int] = (1024, 1024), max_travel_uv: float = 1.0
) -> dict:
    """MethodSettings fields for a material's settings (PropertyGroup field names as keys).

    ``texture_size`` is the height map's (width, height); ``max_travel_uv`` the
    longest UV distance a ray can cross in the shell (the UV domain's extent).
    """
    method_id = str(material.get("method", "INTERVAL"))
    interval = method_id == "INTERVAL"
    inner = str(material.get("interval_inner", methods.INTERVAL_INNER_METHODS[0]))
    search = inner if interval else method_id
    out = {
        "method_id": method_id,
        "inner": inner,
        "bounds": str(material.get("interval_bounds", "PYRAMID")),
        "block": int(material.get("block_size", methods.DEFAULT_BLOCK_SIZE)),
        "silhouettes": bool(material.get("silhouettes", True)),
        "shadow": bool(material.get("self_shadow", False)),
        "flip_u": bool(material.get("flip_tangent", False)),
        "flip_v": bool(material.get("flip_bitangent", False)),
        "fade_distance": max(float(material.get("fade_distance", 0.0)), 0.0),
    }
    automatic = method_id == methods.AUTOMATIC
    target = float(material.get("error_target", 0.05))
    size = max(int(texture_size[0]), int(texture_size[1]), 1)
    travel_texels = max(float(max_travel_uv), 1e-6) * size
    if automatic:
        # Until a view picks (core/method_choice.py): the exact default, whatever the quality mode, since
        # the choice is made for the error target.
        out.update(method_id=methods.INTERVAL, inner=methods.INTERVAL_INNER_METHODS[0], bounds="PYRAMID")
        out.update(budgets(out["inner"], target, size, travel_texels), automatic=True, error_target=target)
        return out
    if str(material.get("quality_mode", "AUTO")) == "FIXED":
        out.update(
            steps=int(material.get("steps", 16)),
            refine=int(material.get("refine_steps", 4)),
            auto_steps=False,
            step_density=1.0,
        )
        return out
    out.update(budgets(search, target, size, travel_texels), error_target=target)
    return out


def budgets(
    search: str,
    target: float,
    size: int,
    travel_texels: float,
    *,
    density: float | None = None,
    refine: int | None = None,
) -> dict:
    """steps / refine / auto_steps / step_density for ``search`` at ``target`` texels (AUTO quality).

    ``size``: the height map's larger side; ``travel_texels``: the longest texture-space travel a ray can
    have.  ``density`` and ``refine`` override the model's (the Automatic method's chosen setting).
    """
    if density is None:
        density = density_for(search, target)
    if methods.method(search).exact:  # MAXMIP, CELLS, CELLS_MAXMIP
        # Exact walks size their budget per ray from the cells it crosses (in the shader); the cap
        # here only matters to the fallback paths.
        levels = math.ceil(math.log2(size)) + 1
        steps = 4 * levels + math.ceil(2.0 * travel_texels)
        chosen_refine = 0
    elif search in {"CONE", "SPHERE"}:
        steps = methods.method(search).steps * max(math.ceil(math.log2(size) / 8.0), 1)
        chosen_refine = methods.method(search).refine
    elif search == "BINARY":
        steps = 1
        chosen_refine = min(max(math.ceil(math.log2(travel_texels / max(target, 1e-4))), 1), MAX_REFINE * 2)
    else:
        steps = math.ceil(travel_texels * density)
        chosen_refine = refine_for(search, target, density)
    return {
        "steps": int(min(max(steps, MIN_CAP), MAX_STEPS)),
        "refine": int(chosen_refine if refine is None else refine),
        "auto_steps": True,
        "step_density": float(density),
    }
