# SPDX-License-Identifier: GPL-3.0-or-later
"""All Pixel Displacement settings: one PropertyGroup on each Material.

``bpy.types.Material.pixel_displacement`` holds them, so they are saved with
the .blend and travel with the material when it is appended or linked.  The
method enums are built from ``core.methods``, the one catalogue that the
shaders, the panel, the bake and the benchmark share.
"""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from .core import methods

_SMALL_WORDS = frozenset(
    {"a", "an", "and", "or", "of", "to", "vs", "per", "the", "in", "on", "at", "by", "with"}
)


def title_case(text: str) -> str:
    """A label in Blender's UI style ("Parallax Occlusion Mapping"); the catalogue keeps the README's spelling."""

    def word(w: str, first: bool) -> str:
        if not first and w in _SMALL_WORDS:
            return w
        return "/".join(
            p[:1].upper() + p[1:] if p[:1] != "(" else "(" + p[1:2].upper() + p[2:] for p in w.split("/")
        )

    return " ".join(word(w, i == 0) for i, w in enumerate(text.split(" ")))


# Enum items are (identifier, label, description) triples.  Blender keeps only
# a reference to the list, so build them once, at import, and keep them alive.
_METHOD_ITEMS = [
    (methods.AUTOMATIC, methods.AUTOMATIC_LABEL, methods.AUTOMATIC_DESCRIPTION),
    (
        "INTERVAL",
        "Interval Grid",
        "Screen-space depth interval grid (Judnich & Ling 2013): a coarse pass bounds each block's "
        "first hit, then the inner method searches only that interval. One extra pass, far fewer steps",
    ),
] + [(m.id, title_case(m.label), m.description) for m in methods.METHODS]

_INNER_ITEMS = [
    (m.id, title_case(m.label), f"Search inside each block's interval with: {m.description}")
    for m in (methods.method(method_id) for method_id in methods.INTERVAL_INNER_METHODS)
]

_BOUNDS_ITEMS = [
    (bounds_id, title_case(label), description) for bounds_id, label, description in methods.INTERVAL_BOUNDS
]

_BLOCK_ITEMS = [
    (
        str(size),
        f"{size} × {size}",
        f"One interval per {size} × {size} pixel block: larger blocks make the coarse pass cheaper "
        "but the intervals looser, so the inner search takes more steps",
    )
    for size in methods.BLOCK_SIZES
]


class PixelDisplacementSettings(bpy.types.PropertyGroup):
    enabled: BoolProperty(
        name="Pixel Displacement",
        description="Draw this material with per-pixel displacement in the viewport. "
        "Costs a ray search per pixel wherever the material is visible",
        default=False,
    )
    preview_displacement: BoolProperty(
        name="Preview Displacement",
        description="Draw the relief even though the material's Displacement method is Bump Only. "
        "The final render will not have it: set Material > Settings > Displacement to Displacement "
        "for a render that matches",
        default=False,
    )
    method: EnumProperty(
        name="Method",
        description="How each pixel's ray finds the displaced surface. "
        "Methods differ in steps per pixel, preprocessing and how often they miss thin features",
        items=_METHOD_ITEMS,
        default=methods.AUTOMATIC,
    )
    interval_inner: EnumProperty(
        name="Inner Method",
        description="Search run inside each block's depth interval",
        items=_INNER_ITEMS,
        default=methods.INTERVAL_INNER_METHODS[0],
    )
    interval_bounds: EnumProperty(
        name="Interval Bounds",
        description="How the coarse pass bounds each block's interval",
        items=_BOUNDS_ITEMS,
        default="PYRAMID",
    )
    block_size: EnumProperty(
        name="Block Size",
        description="Pixels per interval-grid block side",
        items=_BLOCK_ITEMS,
        default=str(methods.DEFAULT_BLOCK_SIZE),
    )
    quality_mode: EnumProperty(
        name="Quality",
        description="How the number of search steps is chosen",
        items=[
            (
                "AUTO",
                "Error Target",
                "Choose steps per pixel from the view so the error stays under the target: "
                "grazing views cost more steps, head-on views fewer",
            ),
            (
                "FIXED",
                "Fixed Steps",
                "The same step counts for every pixel: predictable cost, error grows at grazing angles",
            ),
        ],
        default="AUTO",
    )
    error_target: FloatProperty(
        name="Error Target",
        description="Allowed hit error (99th percentile of the pixels), in height-map texels. "
        "Automatic draws the cheapest search predicted to stay under it; a fixed method's step counts "
        "follow it (halving it roughly doubles the linear steps per pixel)",
        default=0.05,
        min=0.001,
        soft_max=2.0,
        precision=3,
    )
    steps: IntProperty(
        name="Steps",
        description="Linear or traversal steps per pixel (Fixed Steps). Cost grows linearly with it",
        default=16,
        min=1,
        max=1024,
    )
    refine_steps: IntProperty(
        name="Refine Steps",
        description="Binary or secant iterations after the linear search. "
        "Each one costs a height fetch and halves the remaining error",
        default=4,
        min=0,
        max=64,
    )
    height_source: EnumProperty(
        name="Height Source",
        description="Where the height comes from",
        items=[
            (
                "NODE",
                "Displacement Node",
                "Follow the image plugged into the material output's Displacement node, "
                "with its scale and midlevel: what Cycles would displace",
            ),
            (
                "IMAGE",
                "Image",
                "Use the image below with the scale and midlevel set here, whatever the node tree says",
            ),
        ],
        default="NODE",
    )
    height_image: PointerProperty(
        name="Height Image",
        description="Height map used when the source is Image. "
        "Larger images cost more preprocessing and memory, not more steps",
        type=bpy.types.Image,
    )
    uv_map: StringProperty(
        name="UV Map",
        description="UV map the height map is laid out on; empty uses the active render UV map",
        default="",
    )
    scale: FloatProperty(
        name="Scale",
        description="Object-space displacement per unit of height (Image source). "
        "A thicker shell needs more steps for the same error",
        default=0.1,
        soft_min=-10.0,
        soft_max=10.0,
    )
    midlevel: FloatProperty(
        name="Midlevel",
        description="Height value that means no displacement (Image source)",
        default=0.5,
        soft_min=0.0,
        soft_max=1.0,
    )
    invert_height: BoolProperty(
        name="Invert Height",
        description="Treat bright texels as low. Free: the preprocessed maps are flipped once",
        default=False,
    )
    flip_tangent: BoolProperty(
        name="Flip Tangent",
        description="Mirror the texture-space U axis, for UV maps laid out mirrored. Free",
        default=False,
    )
    flip_bitangent: BoolProperty(
        name="Flip Bitangent",
        description="Mirror the texture-space V axis, for UV maps laid out mirrored. Free",
        default=False,
    )
    lock_to_object_scale: BoolProperty(
        name="Lock to Object Scale",
        description="Displacement is in object space and scales with the object, as Blender's "
        "Displacement node does. Off: the displacement keeps its size in world units",
        default=True,
    )
    fade_distance: FloatProperty(
        name="Fade Distance",
        description="Beyond this distance from the view the material falls back to normal mapping, "
        "which costs no search. 0 never fades",
        default=0.0,
        min=0.0,
        subtype="DISTANCE",
    )
    self_shadow: BoolProperty(
        name="Self Shadow",
        description="Trace a second ray toward the light so bumps shadow each other. "
        "Roughly doubles the per-pixel cost",
        default=False,
    )
    silhouettes: BoolProperty(
        name="Silhouettes",
        description="Discard pixels whose ray leaves the shell, so edges show the displaced outline. "
        "Costs a few instructions per pixel and breaks early depth testing",
        default=True,
    )
    debug_view: EnumProperty(
        name="Debug View",
        description="What the viewport shows instead of (or over) the shaded result",
        items=[
            ("SHADED", "Shaded", "The material as it would look"),
            ("STEPS", "Steps Heatmap", "Search steps taken per pixel, as a heat map"),
            ("INTERVALS", "Interval Grid", "Each block's depth interval from the coarse pass"),
            ("DEPTH", "Depth", "Depth of the found hit"),
            (
                "ERROR",
                "Error vs Exact Reference",
                "Distance to the exact intersection; runs the exact reference per pixel, so it is slow",
            ),
        ],
        default="SHADED",
    )


classes = (PixelDisplacementSettings,)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    _register_classes()
    bpy.types.Material.pixel_displacement = PointerProperty(
        type=PixelDisplacementSettings,
        name="Pixel Displacement",
        description="Per-pixel displacement settings of this material",
    )


def unregister() -> None:
    del bpy.types.Material.pixel_displacement
    _unregister_classes()
