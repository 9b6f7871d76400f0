# SPDX-License-Identifier: GPL-3.0-or-later
"""Hypothesis profiles: ``ci`` (default, a minute or two on llvmpipe) and ``long`` (local runs).

Select with PD_HYPOTHESIS_PROFILE=ci|long.  Hypothesis prints the falsifying
example and the seed to reproduce it (print_blob) on failure.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

_COMMON = dict(deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile(
    "ci", max_examples=60, derandomize=True, **_COMMON
)  # the same examples every CI run
settings.register_profile("long", max_examples=600, **_COMMON)
PROFILE = os.environ.get("PD_HYPOTHESIS_PROFILE", "ci")
if PROFILE not in ("ci", "long"):
    raise ValueError(f"PD_HYPOTHESIS_PROFILE must be ci or long, not {PROFILE!r}")
settings.load_profile(PROFILE)
