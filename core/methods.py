# SPDX-License-Identifier: GPL-3.0-or-later
"""The catalogue of per-pixel methods: one entry per method, no Blender needed.

Each entry names the GLSL file under ``gpu_shaders/methods/`` that defines the
method's search function, the preprocessed maps it needs and its quality
knobs.  The shader assembler, the material panel's enum, the benchmark and the
bake all read this one table: adding a method means one GLSL file and one
entry here.

Names follow Szirmay-Kalos & Umenhoffer, "Displacement Mapping on the GPU -
State of the Art" (CGF 2008), and Judnich & Ling, "Fast Per-Pixel
Displacement Mapping with Screen-Space Depth Interval Grids" (2013).
"""

from __future__ import annotations

from dataclasses import dataclass, field

# Preprocessed maps a method can ask for.
MAP_MINMAX_PYRAMID = "minmax_pyramid"  # min/max of bilinear cells, per level
MAP_CONE = "cone"  # conservative cone ratios (cone step mapping)
MAP_RELAXED_CONE = "relaxed_cone"  # relaxed cone ratios (Policarpo & Oliveira)
MAP_DISTANCE = "distance"  # 3D distance map (sphere tracing, Donnelly 2005)
MAP_CELLS = "cells"  # no map: only the cell-walking library (lib_cells.glsl)


@dataclass(frozen=True)
class Method:
    id: str  # stable identifier, used in settings, files and reports
    label: str
    description: str
    glsl: str  # gpu_shaders/methods/<glsl>.glsl defines `search_<glsl>`
    maps: tuple[str, ...] = ()
    steps: int = 0  # default linear/traversal steps (0: knob unused)
    refine: int = 0  # default refinement iterations (0: knob unused)
    exact: bool = False  # exact by construction (analytic leaf intersection)
    safe: bool = False  # never misses a hit the reference has (survey's "safe")
    tags: tuple[str, ...] = field(default=())


METHODS: tuple[Method, ...] = (
    Method(
        "BUMP",
        "Bump / normal only",
        "No ray search: the base surface shaded with the height map's normal.",
        "bump",
    ),
    Method(
        "PARALLAX", "Parallax", "One height fetch shifts the texture coordinate (Kaneko 2001).", "parallax"
    ),
    Method(
        "OFFSET_LIMIT",
        "Parallax, offset limiting",
        "Parallax with the shift limited to the height (Welsh 2004).",
        "offset_limit",
    ),
    Method(
        "ITERATIVE_PARALLAX",
        "Iterative parallax",
        "Parallax repeated a few times (Premecz 2006).",
        "iterative_parallax",
        refine=4,
    ),
    Method(
        "LINEAR",
        "Linear search",
        "Fixed steps along the ray; the first sample under the surface.",
        "linear",
        steps=32,
    ),
    Method(
        "BINARY",
        "Binary search",
        "Bisection between the shell top and bottom (Policarpo 2005).",
        "binary",
        refine=8,
    ),
    Method(
        "SECANT",
        "Linear + secant search",
        "Linear search then secant iterations (Yerex 2004).",
        "secant",
        steps=16,
        refine=4,
    ),
    Method(
        "RELIEF",
        "Relief mapping",
        "Linear search then binary refinement (Policarpo et al. 2005).",
        "relief",
        steps=16,
        refine=6,
    ),
    Method(
        "POM",
        "Parallax occlusion mapping",
        "Linear search then one linear interpolation (Tatarchuk 2006).",
        "pom",
        steps=16,
    ),
    Method(
        "CELLS",
        "Exact cell walk",
        "Every bilinear cell the ray crosses is intersected analytically: exact, "
        "no preprocessing, cost grows with the cells crossed (the GPU twin of the reference).",
        "cells",
        maps=(MAP_CELLS,),
        steps=1024,
        exact=True,
        safe=True,
    ),
    Method(
        "SPHERE",
        "Sphere tracing",
        "Steps by a 3D distance map (Donnelly 2005).",
        "sphere",
        maps=(MAP_DISTANCE,),
        steps=64,
        safe=True,
    ),
    Method(
        "CONE",
        "Cone step mapping",
        "Steps by conservative cones (Dummer 2006).",
        "cone",
        maps=(MAP_CONE,),
        steps=96,
        safe=True,
    ),
    Method(
        "RELAXED_CONE",
        "Relaxed cone stepping",
        "Relaxed cones then binary refinement (Policarpo 2007).",
        "relaxed_cone",
        maps=(MAP_RELAXED_CONE,),
        steps=32,
        refine=6,
    ),
    Method(
        "MAXMIP",
        "Maximum mipmap traversal",
        "Quadtree traversal of a max pyramid with an exact leaf test (Tevs et al. 2008; Oh et al. 2006).",
        "maxmip",
        maps=(MAP_MINMAX_PYRAMID,),
        steps=256,
        exact=True,
        safe=True,
    ),
    Method(
        "CELLS_MAXMIP",
        "Cell walk, then max-mip",
        "The exact cell walk for the first cells of the range "
        "(as many as max-mip needs fetches to reach its first leaf), then a max-mip traversal of the rest: "
        "exact, the cheaper walk for short intervals and long ones alike.",
        "cells_maxmip",
        maps=(MAP_MINMAX_PYRAMID, MAP_CELLS),
        steps=256,
        exact=True,
        safe=True,
    ),
)

METHODS_BY_ID: dict[str, Method] = {m.id: m for m in METHODS}

# The interval grid accelerates an inner search.  These are the inner methods
# it composes with; the default is listed first.
INTERVAL_INNER_METHODS: tuple[str, ...] = (
    "CELLS_MAXMIP",
    "CELLS",
    "SECANT",
    "POM",
    "RELIEF",
    "CONE",
    "MAXMIP",
    "LINEAR",
)

# How pass 1 bounds each block's interval.
INTERVAL_BOUNDS = (
    (
        "PYRAMID",
        "Min/max pyramid (conservative)",
        "Marches each block's beam against a min/max pyramid: every pixel's first hit is inside its interval.",
    ),
    (
        "NONE",
        "No preprocessing (paper)",
        "Casts one ordinary ray per block corner, as the paper does: cheaper to set up, but a few pixels "
        "can find their hit outside the interval on hard scenes.",
    ),
)

# The default: per object and view, the cheapest setting predicted to meet the error target
# (core/method_choice.py); not a search of its own, so not in METHODS.
AUTOMATIC = "AUTO"
AUTOMATIC_LABEL = "Automatic"
AUTOMATIC_DESCRIPTION = (
    "Per object and view, the cheapest search predicted to meet the error target: parallax occlusion or "
    "secant search with few steps where the map is smooth and the view steep, the exact interval grid "
    "where they would miss"
)
INTERVAL = "INTERVAL"

BLOCK_SIZES = (2, 4, 8)
DEFAULT_BLOCK_SIZE = 4


def method(method_id: str) -> Method:
    try:
        return METHODS_BY_ID[method_id]
    except KeyError:
        known = ", ".join(METHODS_BY_ID)
        raise ValueError(f"unknown method {method_id!r}; known methods: {known}") from None
