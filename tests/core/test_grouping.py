# SPDX-License-Identifier: GPL-3.0-or-later
"""core/grouping.py: the one-sort groupings agree with numpy's unique on the groups they find."""

from __future__ import annotations

import numpy as np
from pixel_displacement.core import grouping


def test_row_groups_survive_a_mix_collision(monkeypatch):
    rows = np.array([[1, 2], [3, 4], [1, 2], [5, 6], [3, 4]], dtype=np.int64)
    expected = [0, 1, 0, 2, 1]
    ids = grouping.row_groups(rows)
    np.testing.assert_array_equal(ids[:, None] == ids, np.equal.outer(expected, expected))
    # Every row mixed to one value: the fallback sorts by every column and finds the same groups.
    monkeypatch.setattr(grouping, "row_mix", lambda r: np.zeros(r.shape[0], dtype=np.uint64))
    ids = grouping.row_groups(rows)
    np.testing.assert_array_equal(ids[:, None] == ids, np.equal.outer(expected, expected))


def test_groups_match_numpy_unique_on_random_rows():
    rng = np.random.default_rng(7)
    rows = rng.integers(-3, 3, size=(2000, 4))
    ids = grouping.row_groups(rows)
    _, expected = np.unique(rows, axis=0, return_inverse=True)
    np.testing.assert_array_equal(ids[:, None] == ids, np.equal.outer(expected.ravel(), expected.ravel()))
    values = rng.integers(0, 50, size=3000)
    np.testing.assert_array_equal(grouping.value_groups(values), np.unique(values, return_inverse=True)[1])


def test_first_occurrence_order():
    ids = np.array([5, 2, 5, 0, 2, 7])
    inverse, first = grouping.first_occurrence_order(ids)
    np.testing.assert_array_equal(inverse, [0, 1, 0, 2, 1, 3])
    np.testing.assert_array_equal(first, [0, 1, 3, 5])
    empty_inverse, empty_first = grouping.first_occurrence_order(np.zeros(0, dtype=np.int64))
    assert empty_inverse.shape == (0,) and empty_first.shape == (0,)
