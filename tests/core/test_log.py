# SPDX-License-Identifier: GPL-3.0-or-later
"""core/log.py: the one log type the panel, the operators, the CLI, the viewport and the bake share."""

from __future__ import annotations

from pixel_displacement.core import records
from pixel_displacement.core.log import ERROR, INFO, WARNING, Entry, Log


def test_a_surface_problem_is_a_log_entry():
    assert records.Problem is Entry
    problem = records.Problem("ERROR", "no UV map")
    assert problem.text == "no UV map" and problem.at("Plane / Mat").text == "Plane / Mat: no UV map"


def test_entries_keep_their_order_and_replay_the_callers_way():
    log = Log()
    log.warning("capped", where="Plane / Mat")
    log.error("no image")
    log.info("packed")
    log.add(WARNING, "capped", "Plane / Mat", once=True)  # already there: not added again
    assert log.texts() == ["Plane / Mat: capped", "no image", "packed"]
    assert log.texts(ERROR) == ["no image"] and log.has_errors
    assert [e.severity for e in log.of(WARNING, INFO)] == [WARNING, INFO]
    shown: list[str] = []
    log.replay(lambda e: shown.append(f"{e.severity}: {e.text}"))
    assert shown == ["WARNING: Plane / Mat: capped", "ERROR: no image", "INFO: packed"]


def test_one_entry_per_place_when_set_at_it():
    log = Log()
    assert log.set_at("viewport", ERROR, "first")
    assert not log.set_at("viewport", ERROR, "first"), "the same error is not new"
    assert log.set_at("viewport", ERROR, "second")
    assert [e.message for e in log.at("viewport")] == ["second"] and log.wheres() == {"viewport"}
    log.extend([Entry(WARNING, "w")], where="Plane / Mat")
    log.drop("viewport")
    assert log.texts() == ["Plane / Mat: w"] and len(log) == 1
