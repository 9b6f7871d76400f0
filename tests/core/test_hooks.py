# SPDX-License-Identifier: GPL-3.0-or-later
"""core/hooks: registering twice adds a callback once; unregistering leaves none, however many there were."""

from __future__ import annotations

from pixel_displacement.core import hooks


def _callback():
    pass


def _other():
    pass


def test_add_once_adds_a_callback_once_and_keeps_the_others():
    callbacks = [_other]
    hooks.add_once(callbacks, _callback)
    hooks.add_once(callbacks, _callback)
    assert callbacks == [_other, _callback]


def test_remove_all_removes_every_copy_and_nothing_else():
    callbacks = [_callback, _other, _callback]
    hooks.remove_all(callbacks, _callback)
    assert callbacks == [_other]
    hooks.remove_all(callbacks, _callback)  # none left: no error
    assert callbacks == [_other]
