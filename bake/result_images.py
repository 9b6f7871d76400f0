# SPDX-License-Identifier: GPL-3.0-or-later
"""A finished bake's sheets, error buffers and reference images, loaded as Image datablocks."""

from __future__ import annotations

from pathlib import Path

import bpy

from ..core.results import Results, as_results

IMAGE_OWNER = "pixel_displacement_bake"  # custom property marking the images a bake loaded


def load_result_images(results: Results | dict, out_dir: Path) -> list[str]:
    """Load the bake's sheets, error buffers and reference images as Image datablocks; returns their names.

    Each is a new image linked to its file, named 'PD ...' (Blender adds .001 rather than take a
    name in use), so no image of the user's is ever replaced; a later bake reloads the images an
    earlier one loaded from the same files.
    """
    results = as_results(results)
    wanted = [
        ("PD ground truth", results.ground_truth.image if results.ground_truth is not None else None),
        ("PD Cycles reference", (results.cycles or {}).get("image")),
    ]
    for r in results.rows:  # the sheet to look at, the error buffers (float EXR) to measure
        wanted += [
            (f"PD {r.method} ({r.setting})", r.files["sheet"]),
            (f"PD {r.method} ({r.setting}) error", r.files["error"]),
            (f"PD {r.method} ({r.setting}) error vs Cycles", r.files.get("cycles_error")),
        ]
    # Texels and fractions of the displacement range, not colours.
    data = {r.files[k] for r in results.rows for k in ("error", "cycles_error") if k in r.files}
    ours = {bpy.path.abspath(im.filepath): im for im in bpy.data.images if im.get(IMAGE_OWNER)}
    names = []
    for name, file in wanted:
        path = out_dir / file if file else None
        if path is None or not path.is_file():
            continue
        image = ours.get(str(path))
        if image is not None:
            image.reload()
        else:
            image = bpy.data.images.load(str(path), check_existing=False)
            image.name = name
            image[IMAGE_OWNER] = True
            if file in data:
                image.colorspace_settings.name = "Non-Color"
        names.append(image.name)
    return names
