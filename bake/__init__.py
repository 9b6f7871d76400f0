# SPDX-License-Identifier: GPL-3.0-or-later
"""The bake comparison pipeline, without UI: the operator (operators/bake_comparison.py) and the command
line (operators/bake_cli.py) are thin over it.

job.py              BakeJob: the bake as steps (ground truth, exact and Cycles references, each method)
cycles_reference.py Cycles' own displacement of the same view, on temporary copies
demo_scenes.py      the built-in demo scene
result_images.py    a finished bake's images loaded as Image datablocks

Imports core/ and render/, never operators/ or ui/ (tests/test_layering.py).
"""
