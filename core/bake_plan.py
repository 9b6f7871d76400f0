# SPDX-License-Identifier: GPL-3.0-or-later
"""The bake's plan: which methods it renders at which quality settings (no Blender).

``default_plan()`` is what a bake renders when asked for nothing else: every method of the
catalogue at two or three settings and the Automatic method at the benchmark's two error targets;
``parse_methods`` reads the command line's and the operator's ``METHOD[:STEPS]`` tokens.  What each
render is then judged by is core/comparison.py's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from . import methods as method_catalogue
from . import step_policy

# Steps per pixel a bake accepts: the panel's own limit.  POM at 1024 steps took 1.04 s per 640x360
# frame on llvmpipe (256² bricks plane at 30°; 16 steps: 52 ms); POM:100000 took 91 s.  Frames
# much past a second are what GPU drivers' watchdogs kill.
MAX_STEPS = step_policy.MAX_STEPS
STEP_CAP_REASON = (
    f"more than {MAX_STEPS} steps makes a frame run past about a second, which GPU drivers "
    "abort (the panel stops at the same limit)"
)


@dataclass(frozen=True)
class PlanEntry:
    """One render of the bake: a method at one quality setting."""

    method_id: str  # INTERVAL or a catalogue id
    setting: str  # short label of the quality setting ("16 steps")
    params: dict = field(default_factory=dict)  # MethodSettings fields

    @property
    def family(self) -> str:
        if self.method_id == method_catalogue.AUTOMATIC:
            return method_catalogue.AUTOMATIC_LABEL
        if self.method_id == "INTERVAL":
            inner = self.params.get("inner", method_catalogue.INTERVAL_INNER_METHODS[0])
            return f"Interval grid + {method_catalogue.method(inner).label}"
        return method_catalogue.method(self.method_id).label

    @property
    def slug(self) -> str:
        text = f"{self.method_id}_{self.setting}".lower()
        return "".join(c if c.isalnum() else "_" for c in text).strip("_")


# The Automatic method's rows: the benchmark's strict and loose accuracies (p99 texels).
AUTOMATIC_TARGETS = (0.05, 0.5)
EXACT_INNER = method_catalogue.INTERVAL_INNER_METHODS[0]


def automatic_entry(target: float) -> PlanEntry:
    return PlanEntry(method_catalogue.AUTOMATIC, f"target {target:g} texel", {"error_target": float(target)})


def _steps(method_id: str, counts, **extra) -> list[PlanEntry]:
    return [PlanEntry(method_id, f"{n} steps", {"steps": n, **extra}) for n in counts]


def default_plan() -> list[PlanEntry]:
    """Every default method at one to three quality settings (the speed-vs-error curves).

    First the Automatic method (the panel's default) at a strict and a loose error target: what it picks
    for the camera's view, judged like every other row.  The interval grid appears twice: exact (its
    default inner search, cell walk then max-mip, at two block sizes) and with a secant search at two
    step densities, the cheap approximate use.
    """
    plan = [automatic_entry(target) for target in AUTOMATIC_TARGETS]
    plan += [
        PlanEntry("INTERVAL", f"exact, {b}x{b} blocks", {"inner": EXACT_INNER, "block": b}) for b in (8, 4)
    ]
    plan += [
        PlanEntry(
            "INTERVAL",
            f"{d:g} steps/texel",
            {"inner": "SECANT", "auto_steps": True, "steps": 512, "step_density": d},
        )
        for d in (0.5, 1.0)
    ]
    plan += [PlanEntry("CELLS", "exact")]
    plan += _steps("POM", (8, 16, 32))
    plan += _steps("RELIEF", (8, 16, 32), refine=6)
    plan += _steps("SECANT", (8, 16, 32), refine=4)
    plan += [PlanEntry("MAXMIP", "exact")]
    plan += [PlanEntry("PARALLAX", "1 fetch"), PlanEntry("BUMP", "no search")]
    return plan


def parse_methods(tokens: list[str]) -> list[PlanEntry]:
    """``ID`` (every default setting of that method) or ``ID:N`` (N steps; for INTERVAL, the default exact
    interval grid with N x N blocks; for AUTO, the Automatic method at an error target of N texels)."""
    plan = default_plan()
    known = {method_catalogue.AUTOMATIC, "INTERVAL", *method_catalogue.METHODS_BY_ID}
    out: list[PlanEntry] = []
    for token in tokens:
        for part in token.split(","):
            part = part.strip()
            if not part:
                continue
            name, _, value = part.partition(":")
            name = name.upper()
            if name not in known:
                raise ValueError(f"unknown method {name!r}; known: {', '.join(sorted(known))}")
            if not value:
                entries = [e for e in plan if e.method_id == name]
                out += entries or [
                    PlanEntry(
                        name,
                        "default",
                        {
                            "steps": max(method_catalogue.method(name).steps, 1),
                            "refine": method_catalogue.method(name).refine,
                        },
                    )
                ]
                continue
            try:
                number = float(value)
            except ValueError:
                raise ValueError(f"method setting {part!r}: expected ID:NUMBER") from None
            if name == method_catalogue.AUTOMATIC:
                if not number > 0:
                    raise ValueError(
                        f"method setting {part!r}: AUTO:N takes an error target in texels, above 0"
                    )
                out.append(automatic_entry(number))
            elif name == "INTERVAL":
                block = int(number)
                if block not in method_catalogue.BLOCK_SIZES:
                    raise ValueError(
                        f"method setting {part!r}: INTERVAL:N takes a block size, one of "
                        f"{', '.join(map(str, method_catalogue.BLOCK_SIZES))}"
                    )
                out.append(
                    PlanEntry(name, f"exact, {block}x{block} blocks", {"inner": EXACT_INNER, "block": block})
                )
            else:
                if number != int(number) or not 1 <= number <= MAX_STEPS:
                    raise ValueError(
                        f"method setting {part!r}: steps must be a whole number from 1 to {MAX_STEPS}; "
                        f"{STEP_CAP_REASON}"
                    )
                refine = method_catalogue.method(name).refine
                out.append(PlanEntry(name, f"{int(number)} steps", {"steps": int(number), "refine": refine}))
    if not out:
        raise ValueError("no methods given")
    return out
