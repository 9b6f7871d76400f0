# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's profile cache (core/method_choice.py) under threads, failures and a stop flag.

The viewport's worker thread stores profiles while the draw thread reads them (render/choice_profiles.py);
these run the cache's own functions in plain Python, with map_profile replaced by a stand-in where only
the cache's bookkeeping is under test (a real profile takes seconds).
"""

from __future__ import annotations

import sys
import threading
import time
from types import SimpleNamespace

import pytest
from pixel_displacement.core import height_maps, heightfield, method_choice


@pytest.fixture(autouse=True)
def empty_cache():
    method_choice.forget_profiles()
    yield
    method_choice.forget_profiles()


def _surface(key: str, field=None) -> SimpleNamespace:
    """What profile_for reads of a core.records.Surface: its height key and field."""
    return SimpleNamespace(height_key=key, field=field)


def test_many_threads_store_and_evict_without_error(monkeypatch):
    """Check-then-evict on a shared dict raced (KeyError / 'changed size during iteration'): each thread
    here fills the cache past its limit with its own maps while the others do the same."""
    monkeypatch.setattr(method_choice, "map_profile", lambda field, **_: object())
    errors: list[BaseException] = []
    old_interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible: the race shows within a few runs

    def fill(thread: int) -> None:
        try:
            for k in range(3000):
                method_choice.profile_for(_surface(f"{thread}-{k}"))
                method_choice.cached_profile(_surface(f"{(thread + 1) % 8}-{k}"))
        except BaseException as error:  # noqa: BLE001 - any error is the failure under test
            errors.append(error)

    try:
        threads = [threading.Thread(target=fill, args=(t,)) for t in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(old_interval)
    assert errors == []
    assert len(method_choice._PROFILES) == method_choice._PROFILES_KEPT


def test_a_failed_profile_is_remembered_not_recomputed(monkeypatch):
    calls = []

    def failing(field, **_):
        calls.append(field)
        raise ValueError("no profile for this map")

    monkeypatch.setattr(method_choice, "map_profile", failing)
    surface = _surface("bad")
    with pytest.raises(ValueError, match="no profile for this map"):
        method_choice.profile_for(surface)
    for _ in range(3):  # every later view asks again: the first failure answers, nothing is recomputed
        with pytest.raises(method_choice.ProfileFailed, match="ValueError: no profile for this map"):
            method_choice.profile_for(surface)
    assert len(calls) == 1
    assert method_choice.profile_failure(surface) == "ValueError: no profile for this map"
    method_choice.forget_profiles(failures_only=True)  # a file load lets it try again
    with pytest.raises(ValueError):
        method_choice.profile_for(surface)
    assert len(calls) == 2


def test_a_stopped_profile_returns_within_a_step_and_stores_nothing():
    """The stop flag is asked between steps: set while the profile runs, it raises ProfileCancelled within
    a small part of the profile's own duration (measured here on the same map, same process)."""
    field = heightfield.from_raw(height_maps.make("rock_noise", 256))
    start = time.perf_counter()
    method_choice.map_profile(field, rays=256)
    full = time.perf_counter() - start

    stop = threading.Event()
    outcome: dict = {}

    def run() -> None:
        try:
            method_choice.map_profile(field, rays=256, should_stop=stop.is_set)
            outcome["result"] = "finished"
        except method_choice.ProfileCancelled:
            outcome["result"] = "cancelled"
        outcome["at"] = time.perf_counter()

    worker = threading.Thread(target=run)
    worker.start()
    time.sleep(0.25 * full)  # well inside the profile
    asked = time.perf_counter()
    stop.set()
    worker.join()
    assert outcome["result"] == "cancelled"
    assert outcome["at"] - asked < 0.1 * full, (outcome["at"] - asked, full)
    # profile_for passes the flag on; a stopped profile is neither stored nor remembered as a failure.
    with pytest.raises(method_choice.ProfileCancelled):
        method_choice.profile_for(_surface("stopped", field), should_stop=lambda: True)
    assert method_choice.cached_profile(_surface("stopped")) is None
    assert method_choice.profile_failure(_surface("stopped")) is None
