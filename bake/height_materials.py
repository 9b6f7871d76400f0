# SPDX-License-Identifier: GPL-3.0-or-later
"""Height images and displacement materials made from arrays: the one way the demo scene, the tests and
the benchmarks build them.

A material here is what a user's displaced material is: Image Texture (Linear, Repeat) -> Displacement
(Object space) -> Material Output, with the material's Displacement method set to Displacement Only (a
new material's Bump Only would make the preview, rightly, draw a bump map) and the preview enabled.
"""

from __future__ import annotations

import bpy
import numpy as np


def height_image(name: str, heights: np.ndarray, *, pack: bool = True) -> bpy.types.Image:
    """A float, Non-Color image holding ``heights`` (rows bottom to top, values as given) in R, G and B.

    ``pack``: keep the pixels in the .blend (a saved scene is self-contained, and Cycles reads packed
    pixels exactly as they are)."""
    heights = np.asarray(heights, dtype=np.float32)
    rows, cols = heights.shape
    image = bpy.data.images.new(name, cols, rows, float_buffer=True, alpha=False)
    # Colour space first: changing it later regenerates a generated image's pixels.
    image.colorspace_settings.name = "Non-Color"
    pixels = np.ones((rows, cols, 4), dtype=np.float32)
    pixels[..., :3] = heights[..., None]
    image.pixels.foreach_set(pixels.reshape(-1))
    image.update()
    if pack:
        image.pack()
    return image


def displacement_material(
    name: str,
    image: bpy.types.Image,
    scale: float,
    *,
    midlevel: float = 0.5,
    color: tuple[float, float, float, float] | None = None,
) -> bpy.types.Material:
    """A material displacing by ``image`` (Scale ``scale``, Midlevel ``midlevel``), preview enabled;
    ``color``: the Principled BSDF's base colour (Blender's default when None)."""
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # 5.x materials always have a tree; 4.5 needs use_nodes
        mat.use_nodes = True
    tree = mat.node_tree
    if color is not None:
        bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
        bsdf.inputs["Base Color"].default_value = color
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Linear"
    tex.extension = "REPEAT"
    disp = tree.nodes.new("ShaderNodeDisplacement")
    disp.inputs["Midlevel"].default_value = midlevel
    disp.inputs["Scale"].default_value = scale
    disp.space = "OBJECT"
    tree.links.new(tex.outputs["Color"], disp.inputs["Height"])
    tree.links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
    mat.pixel_displacement.enabled = True
    mat.displacement_method = "DISPLACEMENT"  # relief in the render too: the preview draws it
    return mat
