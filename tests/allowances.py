# SPDX-License-Identifier: GPL-3.0-or-later
"""The benchmark's accuracy classes (bench/analysis.TARGETS) by error target, for the tests that hold a pick.

One declaration of the allowances: a p99 in texels, and the rates of wrong hits (over 1 texel off, among
the pixels both hit) and of holes (among the pixels the reference hits).  TARGETS declares no rate for
extra pixels (hits the reference misses); they are the holes' mirror (a method must not reach a p99 by
drawing pixels that are not there either), so the tests hold them to the hole allowance.
"""

from __future__ import annotations

from pixel_displacement.bench.analysis import TARGETS
from pixel_displacement.core import method_choice

STRICT = TARGETS["strict"]["p99_texels"]
LOOSE = TARGETS["loose"]["p99_texels"]


def for_target(p99_texels: float) -> dict[str, float]:
    """The class whose p99 is ``p99_texels``, with ``extra_rate`` added (the hole allowance): what the
    Automatic method promises for that target (core/method_choice.promise)."""
    if not any(bound["p99_texels"] == p99_texels for bound in TARGETS.values()):
        raise KeyError(f"no accuracy class of bench/analysis.TARGETS has p99 {p99_texels}")
    return method_choice.promise(p99_texels)
