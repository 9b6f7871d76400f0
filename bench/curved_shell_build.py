# SPDX-License-Identifier: GPL-3.0-or-later
"""What building the curved shell costs on the CPU, against the faceted shell in the same rounds.

    .venv-5.2/bin/python bench/curved_shell_build.py [--sizes 2048 8192 32768 100352] [--repeats 3]
                                                      [--out bench/results/curved_shell_build.json]

Pure numpy (no Blender).  Meshes: smooth UV spheres (quads, triangle fans at the poles) of the given face
counts, a 256^2 rock-noise map, Displace strength 0.1.  Per size, in interleaved rounds (medians of
``--repeats``):

* ``faceted``: core/shell.build_shell, the per-triangle shell every surface builds (the baseline);
* ``curved``: core/curved_shell.curved_shell_for, the whole curved build from the mesh arrays;
* ``shared_10``: ten objects using the one mesh, through core/curved_shell.CurvedShellCache (one build,
  then each object's polytopes placed under its own matrix);
* ``move``: a vertex move on the mesh (60 vertices in one spot pushed along their normals, the
  topology kept), the curved shell updated from the previous one (CurvedShellCache: only the faces
  whose corners changed are rebuilt).

Each case is timed twice: wall-clock seconds (what an artist waits, on this machine whatever else runs on
it) and this process's CPU seconds (``time.process_time``: what the work costs with the machine to itself,
numpy being single-threaded here); read both against ``faceted`` in the same rounds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _import_package():
    sys.path.insert(0, os.fspath(ROOT / "tools"))
    import pkgroot

    pkgroot.ensure()


def _sphere_of(faces: int):
    from pixel_displacement.core import meshes

    # segments x rings faces = 2 rings^2: rings = sqrt(faces / 2).
    rings = max(int(round((faces / 2) ** 0.5)), 3)
    return meshes.uv_sphere(2 * rings, rings)


def _moved(mesh, count: int, amount: float, seed: int = 0):
    """The mesh with ``count`` vertices near one spot pushed along their normals (same topology)."""
    rng = np.random.default_rng(seed)
    centre = mesh.positions[rng.integers(len(mesh.positions))]
    near = np.argsort(np.linalg.norm(mesh.positions - centre, axis=1))[:count]
    positions = mesh.positions.copy()
    positions[near] += amount * mesh.vertex_normal[near] if mesh.vertex_normal is not None else amount
    return dataclasses.replace(mesh, positions=positions)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2048, 8192, 32768, 100352])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "curved_shell_build.json")
    args = parser.parse_args(argv)
    _import_package()
    from pixel_displacement.core import curved_shell, height_maps, heightfield
    from pixel_displacement.core.shell import build_shell

    field = heightfield.from_raw(height_maps.make("rock_noise", 256))
    d_range = field.displacement_range(0.5, 0.1)
    texels = (field.width, field.height)
    matrices = [np.eye(4)] + [
        np.array([[1, 0, 0, 3.0 * k], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]) for k in range(1, 10)
    ]
    rows = []
    for size in args.sizes:
        mesh = _sphere_of(size)
        edited = _moved(mesh, 60, 0.02)
        faces = int(len(mesh.face_loop_total))
        cases = ("faceted", "curved", "shared_10", "move")
        wall: dict[str, list[float]] = {k: [] for k in cases}
        cpu: dict[str, list[float]] = {k: [] for k in cases}

        def timed(case, work):
            start, start_cpu = time.perf_counter(), time.process_time()
            work()
            wall[case].append(time.perf_counter() - start)
            cpu[case].append(time.process_time() - start_cpu)

        for _ in range(args.repeats):
            timed("faceted", lambda: build_shell(mesh, np.eye(4), d_range))
            timed(
                "curved", lambda: curved_shell.curved_shell_for(mesh, np.eye(4), d_range, texels, field=field)
            )
            cache = curved_shell.CurvedShellCache()
            timed(
                "shared_10",
                lambda: [cache.shell_for(mesh, M, d_range, texels, field=field) for M in matrices],
            )
            assert cache.builds == 1, cache.stats()
            timed(
                "move",
                lambda: cache.shell_for(edited, np.eye(4), d_range, texels, field=field, previous=mesh),
            )
            assert cache.updates == 1, cache.stats()
        row = {
            "faces": faces,
            "wall_s": {k: statistics.median(v) for k, v in wall.items()},
            "cpu_s": {k: statistics.median(v) for k, v in cpu.items()},
        }
        rows.append(row)
        for label in ("wall_s", "cpu_s"):
            t = row[label]
            print(
                f"{faces:7d} faces, {label[:-2]:4s}: faceted {t['faceted']:.3f} s, curved {t['curved']:.3f} s "
                f"({t['curved'] / t['faceted']:.2f}x), 10 sharing {t['shared_10']:.3f} s, "
                f"vertex move {t['move']:.3f} s",
                flush=True,
            )
    out = {
        "what": "curved shell build, seconds (medians of wall and CPU time), faceted shell in the same rounds",
        "machine": {
            "cpus": os.cpu_count(),
            "load_average_1min_at_end": os.getloadavg()[0],
            "python": platform.python_version(),
            "numpy": np.__version__,
        },
        "map": "rock_noise 256^2, strength 0.1",
        "repeats": args.repeats,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
