# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's costs calibrated on this GPU and driver (issue 22, item 2).

``calibrate`` draws each kind of search the Automatic method weighs (POM, secant, the exact interval grid,
the interval grid over the cell walk, max-mip) and a floor (the mesh shaded with no search) on two small
synthetic scenes: one counting frame for its fetches per pixel, then timed lean frames (read-back
synchronised, interleaved rounds, medians); the per-sample weights follow by
core/cost_calibration.costs_from (the floor taken off).  The record is kept in the user's config folder under this
GPU's key (vendor, renderer, driver version, backend, Blender and add-on versions: an update calibrates
again) and applied to core/method_choice at once; ``apply_saved`` applies a kept one (the viewport and the
bake ask once per session).  Without a calibration the built-in llvmpipe weights stay, and the panel says
which weights are in use.

At first use (``calibrate_at_first_use``: the viewport's first Automatic pick of a session on a GPU with
nothing kept) the same calibration runs by itself, one step per timer tick (a case's counting frame or one
timed round), so Blender stays responsive; the built-in weights are used meanwhile, the Quality panel says
how far it is, and once it is kept the views' picks are made again with it (``on_new_weights``).  It runs
once per session: a failure is said in the panel and the built-in weights stay.

``PIXEL_DISPLACEMENT_COSTS=built-in`` keeps the built-in weights whatever is saved (the tests set it, so
their picks do not depend on the machine); ``PIXEL_DISPLACEMENT_CONFIG`` names another folder for the file.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import bpy
import gpu

from ..core import cost_calibration, method_choice
from ..core.records import MethodSettings
from . import background, offscreen, synthetic

FILE_NAME = "sample_costs.json"
COSTS_ENV = "PIXEL_DISPLACEMENT_COSTS"  # "built-in": never apply a calibration
CONFIG_ENV = "PIXEL_DISPLACEMENT_CONFIG"  # a folder for the calibration file instead of the user's config
TARGET = (480, 270)  # a second or two on llvmpipe, a blink on a GPU; enough pixels that frames are not noise
ROUNDS = 9  # timed frames per case, one per round
# Maps of the kinds the built-in weights were judged on (bench/sweep.py's quick scenes): smooth noise and
# texel-sharp bricks at 1024^2 seen at 30 degrees, rock noise at 256^2 grazing at 10.
SCENES = (
    ("smooth noise 1024^2, 30 degrees", "smooth_noise", 1024, 30.0),
    ("bricks 1024^2, 30 degrees", "bricks", 1024, 30.0),
    ("rock noise 256^2, 10 degrees", "rock_noise", 256, 10.0),
)
VIEW_DISTANCE = 1.5  # the 2 x 2 plane fills the frame at both views: every pixel searches
# Each weight's search, at settings the Automatic method draws (its candidates, bench/analysis's families),
# and the floor taken off them all (the mesh shaded with no search, as bench/sweep.py's plain draw).
SEARCHES = {
    cost_calibration.FLOOR: MethodSettings(method_id="BUMP", shadow=False),
    "POM": MethodSettings(method_id="POM", steps=16, refine=0),
    "SECANT": MethodSettings(method_id="SECANT", steps=16, refine=4),
    **{walk: MethodSettings(**fields) for walk, fields in method_choice.EXACT_WALK_FIELDS.items()},
}

_applied = [False]  # apply_saved asked this session


def gpu_key() -> str:
    """This GPU, driver and software: a calibration is kept per key (vendor | renderer | version | ...)."""
    from ..core.version import addon_version

    platform = gpu.platform
    return " | ".join(
        (
            str(platform.vendor_get()),
            str(platform.renderer_get()),
            str(platform.version_get()),
            str(platform.backend_type_get()) if hasattr(platform, "backend_type_get") else "OPENGL",
            f"Blender {bpy.app.version_string}",
            f"Pixel Displacement {addon_version()}",
        )
    )


def config_file() -> Path:
    folder = os.environ.get(CONFIG_ENV) or bpy.utils.user_resource("CONFIG", path="pixel_displacement")
    return Path(folder) / FILE_NAME


def _cases() -> list[tuple[str, str, list, object, MethodSettings]]:
    """(scene, family, surfaces, view, settings) for every scene and search."""
    out = []
    for scene, height_map, size, elevation in SCENES:
        surfaces = [synthetic.plane(height_map, size)]
        view = synthetic.orbit_view(elevation, width=TARGET[0], height=TARGET[1], distance=VIEW_DISTANCE)
        out.extend((scene, family, surfaces, view, settings) for family, settings in SEARCHES.items())
    return out


def step_count() -> int:
    """Progress steps of a calibration: one counting frame per case, then ROUNDS timed rounds."""
    return len(SCENES) * len(SEARCHES) + ROUNDS


def calibrate(progress: Callable[[int, int, str], None] | None = None) -> dict:
    """Measure, keep and apply this GPU's weights; returns the record kept.  ``progress(done, total,
    label)`` is called before each step.  Each case's fetches come from one counting frame; its time is
    the median of ROUNDS lean frames, one per round, the rounds going through every case in turn so
    that a load on the machine falls on all of them alike.  Raises RuntimeError when a weight cannot be
    measured."""
    steps = calibration_steps()
    while True:
        try:
            done, total, label = next(steps)
        except StopIteration as end:
            return end.value
        if progress is not None:
            progress(done, total, label)


def calibration_steps() -> Iterator[tuple[int, int, str]]:
    """calibrate's work as steps: yields (done, total, label) before each, returns the record kept (the
    generator's value) once the last is done."""
    cases = _cases()
    total = step_count()
    fetches = []
    for done, (scene, family, surfaces, view, settings) in enumerate(cases):
        yield done, total, f"counting {family} on {scene}"
        fetches.append(offscreen.render(surfaces, view, settings).fetches_per_pixel())
        offscreen.time_frames(surfaces, view, settings, repeats=1)  # compiled and warm before the rounds
    times: list[list[float]] = [[] for _ in cases]
    for round_ in range(ROUNDS):
        yield len(cases) + round_, total, f"timing, round {round_ + 1} of {ROUNDS}"
        for seconds, (_scene, _family, surfaces, view, settings) in zip(times, cases):
            seconds.extend(offscreen.time_frames(surfaces, view, settings, repeats=1, warmup=0))
    measurements = [
        cost_calibration.Measurement(scene, family, statistics.median(seconds), count)
        for (scene, family, *_), seconds, count in zip(cases, times, fetches)
    ]
    costs = cost_calibration.costs_from(measurements, method_choice.SAMPLE_COST)
    if cost_calibration.valid_costs(costs, method_choice.SAMPLE_COST) is None:
        raise RuntimeError(f"the calibration measured no usable weight for some searches: {costs}")
    entry = cost_calibration.record(costs, gpu_key(), measurements, time.strftime("%Y-%m-%d %H:%M"), TARGET)
    cost_calibration.write(config_file(), entry)
    _use(entry)
    return entry


# ---- At first use ---------------------------------------------------------------------------------------

FIRST_USE_INTERVAL = 0.05  # seconds between steps: the views redraw and the artist works between them
# Called with no arguments whenever weights are applied (the viewport forgets the picks made with others).
on_new_weights: list[Callable[[], None]] = []


class _FirstUse:
    def __init__(self) -> None:
        self.steps: Iterator[tuple[int, int, str]] | None = None
        self.state = ""  # "" not asked this session, "kept" (nothing to do), "running", "done", "failed"
        self.done = 0
        self.total = 0
        self.message = ""


_first_use = _FirstUse()


def calibrate_at_first_use() -> None:
    """Start the calibration on its timer if this session has not asked yet and nothing is kept for this
    GPU (never with PIXEL_DISPLACEMENT_COSTS=built-in).  Returns at once; never raises."""
    if _first_use.state or os.environ.get(COSTS_ENV, "").lower() == "built-in":
        return
    try:
        kept = cost_calibration.read(config_file(), gpu_key(), method_choice.SAMPLE_COST)
    except Exception:  # no GPU context yet: asked again at the next pick
        return
    if kept is not None:
        _first_use.state = "kept"
        return
    _first_use.steps, _first_use.state = calibration_steps(), "running"
    _first_use.done, _first_use.total = 0, step_count()
    bpy.app.timers.register(first_use_step, first_interval=FIRST_USE_INTERVAL)


def first_use_step():
    """Timer: one step of the first-use calibration; at its end the new weights are in use."""
    try:
        _first_use.done, _first_use.total, _label = next(_first_use.steps)
        return FIRST_USE_INTERVAL
    except StopIteration:
        _first_use.state = "done"
    except Exception as error:  # a shader that does not compile, an unwritable folder: said, not retried
        _first_use.state, _first_use.message = "failed", f"{type(error).__name__}: {error}"
    _first_use.steps = None
    background.redraw_views()
    return None


def first_use_status() -> str:
    """What the Quality panel says of the first-use calibration ("" when there is nothing to say)."""
    if _first_use.state == "running":
        return f"calibrating this GPU: step {_first_use.done + 1} of {_first_use.total}"
    if _first_use.state == "failed":
        return f"first-use calibration failed: {_first_use.message}"
    return ""


def _use(entry: dict) -> None:
    method_choice.use_sample_costs(entry["costs"], cost_calibration.describe(entry))
    _applied[0] = True
    for hook in on_new_weights:
        hook()


def apply_saved(force: bool = False) -> str:
    """Apply this GPU's kept calibration (once per session unless ``force``); returns the weights' source.
    Never raises: without a GPU context, a file or a record for this GPU the built-in weights stay."""
    if _applied[0] and not force:
        return method_choice.sample_costs_source()
    _applied[0] = True
    if os.environ.get(COSTS_ENV, "").lower() == "built-in":
        method_choice.use_sample_costs(None)
        return method_choice.sample_costs_source()
    try:
        entry = cost_calibration.read(config_file(), gpu_key(), method_choice.SAMPLE_COST)
    except Exception:  # no GPU context yet, no config folder: the built-in weights
        entry = None
    if entry is not None:
        _use(entry)
    else:  # nothing kept for this GPU (or driver, or version): the built-in weights, not another GPU's
        method_choice.use_sample_costs(None)
    return method_choice.sample_costs_source()


def forget() -> None:
    """Back to the built-in weights; the next apply_saved reads the file again and a first-use calibration
    may run again (unregister, tests); one running is stopped."""
    method_choice.use_sample_costs(None)
    _applied[0] = False
    if bpy.app.timers.is_registered(first_use_step):
        bpy.app.timers.unregister(first_use_step)
    _first_use.__init__()
