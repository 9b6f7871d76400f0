# SPDX-License-Identifier: GPL-3.0-or-later
"""Speed-vs-error SVGs per scene, drawn by the bake report's own plot (core.report.speed_error_svg)."""

from __future__ import annotations

import re
from pathlib import Path

from . import analysis


def scene_points(doc: dict, scene: str) -> list[dict]:
    """The timed settings of one scene as the plot's points (x: frame time, y: p99 uv error)."""
    return [
        {"method": r["family"], "setting": r["setting"], "time_ms": r["frame_ms"], "error": r["uv_error_p99"]}
        for r in doc["records"]
        if r["scene"] == scene
    ]


def slug(scene: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", scene).strip("_")


def write_scene_plots(doc: dict, out_dir: Path) -> list[Path]:
    from ..core.report import speed_error_svg

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    res = doc["config"]["resolution"]
    for scene in sorted({r["scene"] for r in doc["records"]}):
        points = scene_points(doc, scene)
        front = analysis.pareto_front([(p["error"], p["time_ms"]) for p in points])
        title = f"{scene}: {res[0]}x{res[1]}, {doc['machine']['renderer'][:40]}"
        svg = speed_error_svg(points, title=title, x_label="median frame time (ms, log)")
        path = out_dir / f"{slug(scene)}.svg"
        path.write_text(svg + "\n")
        paths.append(path)
        doc.setdefault("plots", {})[scene] = {
            "file": path.name,
            "pareto_front": [f"{points[i]['method']} {points[i]['setting']}" for i in front],
        }
    return paths
