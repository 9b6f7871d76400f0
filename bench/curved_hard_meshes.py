# SPDX-License-Identifier: GPL-3.0-or-later
"""The curved march, the curved reference and the ground-truth mesh on hard open meshes (issue 19's "any mesh").

    .venv-5.2/bin/python bench/curved_hard_meshes.py [--out bench/results/curved_hard_meshes.json]

Smooth-shaded V folds (two strips of quads meeting at a concave crease; seen from the concave and the convex
side), a thin open tube whose offset surface folds (radius 0.06 under 0.1 of displacement), smooth noise at
scale 0.1.  For each: coverage mismatch, depth p99 and the share of pixels off by more than 10% of the
displacement range, GPU (CELLS) against the ground-truth mesh (0.5 texel segments) and the curved reference
against the same truth.  Accuracy, not speed: llvmpipe or any GL.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _import_package():
    sys.path.insert(0, os.fspath(ROOT / "tools"))
    import pkgroot

    pkgroot.ensure()
    import tempfile

    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="pixel_displacement_bench_"))
    import bpy  # noqa: F401  (gpu needs bpy loaded)


def v_fold(angle_deg: float, n: int = 4):
    """Two n x n strips of quads meeting along y at x = 0, opening upwards by ``angle_deg``; one UV island."""
    from pixel_displacement.core.meshes import _assemble

    half = np.radians(angle_deg) / 2
    width = 2 * n + 1
    verts = [
        (np.sign(i - n) * abs(i - n) / n * np.sin(half), -1 + 2 * j / n, abs(i - n) / n * np.cos(half))
        for j in range(n + 1)
        for i in range(width)
    ]
    faces, uvs = [], []
    for j in range(n):
        for i in range(2 * n):
            p = j * width + i
            faces.append([p, p + 1, p + width + 1, p + width])
            u0, u1, v0, v1 = i / (2 * n), (i + 1) / (2 * n), j / n, (j + 1) / n
            uvs.append([(u0, v0), (u1, v0), (u1, v1), (u0, v1)])
    return _assemble(np.array(verts), faces, uvs, True)


def _compare(mask, depth, truth_mask, truth_depth, thickness: float) -> dict:
    both = mask & truth_mask
    covered = max(int(truth_mask.sum()), 1)
    error = np.abs(depth[both] - truth_depth[both]) / thickness
    return {
        "coverage_mismatch": float((mask ^ truth_mask).sum() / covered),
        "depth_p99": float(np.quantile(error, 0.99)) if error.size else 0.0,
        "off_10pct": float(np.mean(error > 0.1)) if error.size else 0.0,
        "nearer_than_truth": float(np.mean((depth[both] - truth_depth[both]) / thickness < -0.1))
        if error.size
        else 0.0,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "curved_hard_meshes.json")
    args = parser.parse_args(argv)
    _import_package()
    from pixel_displacement.core import camera, height_maps, heightfield, meshes
    from pixel_displacement.core.records import MethodSettings, View
    from pixel_displacement.render import accuracy, gpu_context, ground_truth, offscreen, synthetic

    info = gpu_context.ensure_gpu_context()
    field = heightfield.from_raw(height_maps.make("smooth_noise", 128), "REPEAT", scale=0.1)

    def view(eye, target, up=(0.0, 0.0, 1.0)):
        return View(
            camera.look_at(eye, target, up=up), camera.perspective(50.0, 16 / 9, 0.05, 100.0), 160, 90
        )

    cases = {
        "v_fold_60_concave_side": (v_fold(60.0), view((0.3, -2.5, 1.8), (0, 0, 0.5))),
        "v_fold_60_convex_side": (v_fold(60.0), view((0.3, -2.5, -1.5), (0, 0, 0.3))),
        "v_fold_20_concave_side": (v_fold(20.0), view((0.2, -2.8, 2.2), (0, 0, 0.5))),
        "thin_tube_folding_offset": (
            meshes.open_tube(segments=12, rings=4, radius=0.06, length=2.0),
            view((0.3, -1.5, 0.8), (0, 0, 0)),
        ),
    }
    rows = []
    for name, (mesh, v) in cases.items():
        surface = synthetic.surface(mesh, field, scale=0.1, model="AUTO")
        d_lo, d_hi = surface.curved.d_range
        reference = accuracy.curved_view([surface], v)[0]
        gpu = offscreen.render([surface], v, MethodSettings(method_id="CELLS"))
        sources = ground_truth.ground_truth_sources([surface])
        truth = ground_truth.render_ground_truth(
            ground_truth.build_ground_truth(sources, v, texels_per_segment=0.5), v
        )
        row = {
            "scene": name,
            "covered": int(truth.mask.sum()),
            "gpu_vs_truth": _compare(gpu.mask, gpu.view_depth, truth.mask, truth.view_depth, d_hi - d_lo),
            "reference_vs_truth": _compare(
                reference.mask, reference.depth, truth.mask, truth.view_depth, d_hi - d_lo
            ),
        }
        rows.append(row)
        g, r = row["gpu_vs_truth"], row["reference_vs_truth"]
        print(
            f"{name}: covered {row['covered']}; GPU coverage {g['coverage_mismatch']:.3%}, depth p99 "
            f"{g['depth_p99']:.2%}, off >10% {g['off_10pct']:.3%} (nearer {g['nearer_than_truth']:.3%}); "
            f"reference coverage {r['coverage_mismatch']:.3%}, depth p99 {r['depth_p99']:.2%}, "
            f"off >10% {r['off_10pct']:.3%}",
            flush=True,
        )
    out = {
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "backend": info.backend,
        "renderer": info.renderer,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
