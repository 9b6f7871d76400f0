# SPDX-License-Identifier: GPL-3.0-or-later
"""Grouping equal values and equal integer rows by one sort (numpy's ``unique(axis=0)`` sorts rows as
structured records, ten times slower here): the shells' shared edges, welded points and shared maps."""

from __future__ import annotations

import numpy as np


def row_mix(rows: np.ndarray) -> np.ndarray:
    """(N,) uint64: the columns of integer rows mixed (multiply and xor-shift per column)."""
    with np.errstate(over="ignore"):
        mix = np.zeros(rows.shape[0], dtype=np.uint64)
        for c in range(rows.shape[1]):
            mix = (mix ^ rows[:, c].astype(np.uint64)) * np.uint64(0x9E3779B97F4A7C15 + 2 * c)
            mix ^= mix >> np.uint64(29)
    return mix


def value_groups(values: np.ndarray) -> np.ndarray:
    """(N,) ids 0.. of a 1-D array's distinct values, equal where the values are (np.unique's inverse, by
    one sort: faster here than numpy's hashed unique)."""
    order = np.argsort(values)
    sorted_values = values[order]
    new = np.ones(values.shape[0], dtype=bool)
    new[1:] = sorted_values[1:] != sorted_values[:-1]
    ids = np.empty(values.shape[0], dtype=np.int64)
    ids[order] = np.cumsum(new) - 1
    return ids


def row_groups(rows: np.ndarray) -> np.ndarray:
    """(N,) an id per row of the integer array ``rows`` (N, C), equal exactly where the rows are equal.

    Sorted by a 64-bit mix of each row's columns (one sort instead of one per column); rows of equal mix
    are then checked equal, and in the (astronomically rare) case two different rows share a mix, every
    column is sorted instead."""
    if rows.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    mix = row_mix(rows)
    order = np.argsort(mix)
    sorted_rows, sorted_mix = rows[order], mix[order]
    same_mix = sorted_mix[1:] == sorted_mix[:-1]
    same_row = (sorted_rows[1:] == sorted_rows[:-1]).all(axis=1)
    if not np.array_equal(same_mix, same_row):
        order = np.lexsort(tuple(rows[:, c] for c in reversed(range(rows.shape[1]))))
        sorted_rows = rows[order]
        same_row = (sorted_rows[1:] == sorted_rows[:-1]).all(axis=1)
    ids = np.empty(rows.shape[0], dtype=np.int64)
    ids[order] = np.concatenate([[0], np.cumsum(~same_row)])
    return ids


def first_occurrence_order(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group ids renumbered in the order their groups first occur, and the first member of each group.

    ``(inverse, first)`` as ``np.unique(..., return_index=True, return_inverse=True)`` would give if its
    groups were listed by first occurrence rather than by value."""
    count = int(ids.max()) + 1 if ids.size else 0
    first = np.full(count, ids.shape[0], dtype=np.int64)
    np.minimum.at(first, ids, np.arange(ids.shape[0], dtype=np.int64))
    order = np.argsort(first, kind="stable")  # ids no member has sort last (first == N) and are cut
    renumber = np.empty(count, dtype=np.int64)
    renumber[order] = np.arange(count, dtype=np.int64)
    return renumber[ids], first[order][: np.count_nonzero(first < ids.shape[0])]
