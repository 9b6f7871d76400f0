# SPDX-License-Identifier: GPL-3.0-or-later
"""core/records.MethodSettings' kept values: the hash and the unlabelled copy are the dataclass's own, and a
pickled copy (a worker thread's) carries neither."""

from __future__ import annotations

import pickle

from pixel_displacement.core.records import MethodSettings


def test_unlabelled_is_the_settings_without_chosen_by_and_kept():
    picked = MethodSettings(method_id="POM", steps=8, chosen_by="Automatic: POM 8")
    plain = picked.unlabelled()
    assert plain == picked.with_(chosen_by="") and plain.chosen_by == ""
    assert picked.unlabelled() is plain  # made once
    assert plain.unlabelled() is plain  # nothing to take off
    assert hash(plain) == hash(MethodSettings(method_id="POM", steps=8))


def test_a_pickled_copy_carries_no_kept_values():
    picked = MethodSettings(method_id="POM", chosen_by="x")
    hash(picked), picked.unlabelled()
    state = pickle.loads(pickle.dumps(picked)).__dict__
    assert "_hash" not in state and "_unlabelled" not in state
