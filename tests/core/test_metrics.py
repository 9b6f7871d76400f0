# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-pixel comparison metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pixel_displacement.core import metrics


def test_uv_error_texels_wraps_only_under_repeat():
    a = np.array([[0.01, 0.5], [0.5, 0.5], [0.2, 0.3]])
    b = np.array([[0.99, 0.5], [0.5, 0.5], [0.2 + 3 / 64, 0.3 + 4 / 32]])
    rep = metrics.uv_error_texels(a, b, (64, 32), "REPEAT")
    ext = metrics.uv_error_texels(a, b, (64, 32), "EXTEND")
    np.testing.assert_allclose(rep, [0.02 * 64, 0.0, 5.0])
    np.testing.assert_allclose(ext, [0.98 * 64, 0.0, 5.0])
    # Whole periods apart is the same texel.
    assert metrics.uv_error_texels(
        np.array([0.3, 0.4]), np.array([2.3, -0.6]), (8, 8), "REPEAT"
    ) == pytest.approx(0.0, abs=1e-12)


def test_summarize():
    s = metrics.summarize(np.array([1.0, 2.0, 3.0, np.nan, 100.0]))
    assert s["count"] == 4 and s["max"] == 100.0 and s["mean"] == pytest.approx(26.5)
    assert s["p50"] == pytest.approx(2.5)
    assert 3.0 < s["p99"] <= 100.0
    empty = metrics.summarize(np.array([np.nan]))
    assert empty["count"] == 0 and math.isnan(empty["mean"])


def test_coverage_and_wrong_hits():
    ref = np.array([1, 1, 1, 1, 1, 1, 0, 0], dtype=bool)
    met = np.array([1, 1, 1, 0, 0, 0, 1, 0], dtype=bool)
    c = metrics.coverage(met, ref)
    assert (c["holes"], c["extra"], c["common"], c["ref_hits"]) == (3, 1, 3, 6)
    # Both rates per reference hit (core/evaluate's meaning): 1 extra of 6 hits, not 1 of 2 misses.
    assert c["hole_rate"] == 0.5 and c["extra_rate"] == 1 / 6
    assert metrics.wrong_hits(np.array([0.5, 1.5, np.nan, 2.0, 1.0])) == 0.5
    assert metrics.wrong_hits(np.array([0.5, 1.5]), threshold_texels=2.0) == 0.0
    assert metrics.coverage(np.zeros(3, bool), np.zeros(3, bool))["hole_rate"] == 0.0


def test_depth_normals_rmse_psnr():
    np.testing.assert_allclose(metrics.depth_error(np.array([0.2, 0.5]), np.array([0.3, 0.5])), [0.1, 0.0])
    n = np.array([[0, 0, 1.0], [0, 0, 2.0], [1, 0, 0.0], [0, 0, 1.0]])
    m = np.array([[0, 0, 1.0], [0, 1, 1.0], [0, 0, 3.0], [0, 0, -1.0]])
    np.testing.assert_allclose(metrics.normal_angle_deg(n, m), [0.0, 45.0, 90.0, 180.0], atol=1e-12)
    tiny = metrics.normal_angle_deg(np.array([0, 0, 1.0]), np.array([1e-9, 0, 1.0]))
    assert tiny == pytest.approx(np.degrees(1e-9), rel=1e-6)
    a = np.zeros((4, 4))
    b = np.full((4, 4), 0.1)
    assert metrics.rmse(a, b) == pytest.approx(0.1)
    assert metrics.psnr(a, b) == pytest.approx(20.0)
    assert metrics.psnr(a, a) == math.inf
    mask = np.zeros((4, 4), bool)
    mask[0, 0] = True
    b[0, 0] = 0.0
    assert metrics.rmse(a, b, mask) == 0.0
