# SPDX-License-Identifier: GPL-3.0-or-later
"""The bake's results.json, defined once: written by bake/job.py, read by core/report.py, the command
line's summary and the tests.

``Results.to_dict()`` is the file's content (key order as written); ``Results.from_dict()`` reads it back,
tolerating fields a stopped bake never reached (they are None, and a None field is left out of the file).
The metric blocks (``vs_reference``, ``vs_ground_truth``: core/comparison.compare_buffers' dicts;
``vs_cycles``: comparison.cycles_row's, empty when Cycles did not render) and the Cycles block (render information, ``{"skipped": why}``, or ``{}`` when not asked) stay plain dicts: their
writers define them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

# 2: ``vs_cycles`` on every method row and on the ground truth (Cycles' passes as a per-pixel judge), the
# ``cycles_error`` file, ``p95`` in every error summary, the pixel criterion and the triangle budget in the
# ground truth's ``coarser_than_asked`` (no level cap any more) and the image test's ``shading``.  Files of
# version 1 read back with those fields empty.
SCHEMA_VERSION = 2
JSON_NAME = "results.json"
CSV_NAME = "results.csv"
# The files a method's row may name (MethodResult.files), in the order they are written; "cycles_error" only
# when Cycles rendered.
METHOD_FILE_KINDS = ("color", "depth", "error", "fetches", "iterations", "diff", "sheet", "cycles_error")
# The headline figures against Cycles (comparison.cycles_row), the minimum.
VS_CYCLES_KEYS = (
    "coverage_mismatch_pct",
    "depth_p50_pct",
    "depth_p95_pct",
    "depth_p99_pct",
    "normal_p95_deg",
    "uv_p99_texels",
)


def _known(cls, data: dict) -> dict:
    """The keys of ``data`` that are fields of the dataclass ``cls`` (newer or older files read too)."""
    names = {f.name for f in fields(cls)}
    return {k: v for k, v in data.items() if k in names}


def _without_none(cls, obj) -> dict:
    return {f.name: getattr(obj, f.name) for f in fields(cls) if getattr(obj, f.name) is not None}


@dataclass
class MethodResult:
    """One method's render in one setting: its time, its errors and the files written for it."""

    method: str
    method_id: str
    setting: str
    params: dict
    label: str
    time_ms: float
    times_ms: list[float]
    backend: str
    fetches_per_pixel: float
    iterations_per_pixel: float
    vs_ground_truth: dict
    vs_reference: dict
    vs_cycles: dict = field(default_factory=dict)  # {} when Cycles did not render (skipped or not asked)
    image_test: dict = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)
    # The Automatic method's pick for the bake's view and why ("<setting>: <reason>"); "" for fixed methods.
    chosen_by: str = ""

    @property
    def p99_vs_reference(self) -> float:
        """The figure the report ranks by: p99 uv error against the exact reference, in texels."""
        return self.vs_reference["uv_error_texels"]["p99"]

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(MethodResult)}

    @classmethod
    def from_dict(cls, data: dict) -> MethodResult:
        return cls(**_known(cls, data))


@dataclass
class GroundTruthResult:
    """The subdivided, displaced mesh the methods are compared with."""

    triangles: int = 0
    levels: dict = field(default_factory=dict)
    build_seconds: float = 0.0
    time_ms: float = float("nan")
    texels_per_segment: float = 1.0
    needed_levels: dict = field(default_factory=dict)
    coarser_than_asked: dict = field(default_factory=dict)
    # Surfaces diced on the height texels' lattice (every micro-triangle inside one bilinear cell).
    texel_lattice: list = field(default_factory=list)
    vs_reference: dict = field(default_factory=dict)
    vs_cycles: dict = field(default_factory=dict)
    image: str = ""
    depth: str = ""

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(GroundTruthResult)}

    @classmethod
    def from_dict(cls, data: dict) -> GroundTruthResult:
        return cls(**_known(cls, data))


@dataclass
class Results:
    """Everything one bake found; fields a stopped bake did not reach are None (and not written)."""

    scene: str | None = None
    camera: str | None = None
    width: int | None = None
    height: int | None = None
    backend: str | None = None
    renderer: str | None = None
    blender: str | None = None
    fail_threshold: float | None = None
    fail_percent: float | None = None
    surfaces: list[str] | None = None
    # Per surface: {"model": "curved", **CurvedShell.stats()} or {"model": "flat", "faces": n}.
    surface_models: dict | None = None
    # The Automatic method's per-sample weights: {"source": built in or calibrated on ..., "costs": {...}}.
    automatic_costs: dict | None = None
    ground_truth: GroundTruthResult | None = None
    methods: list[MethodResult] | None = None
    cycles: dict | None = None
    warnings: list[str] = field(default_factory=list)
    seconds: float | None = None
    complete: bool | None = None
    stopped_after: str | None = None  # the last step done, in a stopped bake
    schema_version: int = SCHEMA_VERSION

    @property
    def rows(self) -> list[MethodResult]:
        return self.methods or []

    def to_dict(self) -> dict:
        out = _without_none(Results, self)
        if self.ground_truth is not None:
            out["ground_truth"] = self.ground_truth.to_dict()
        if self.methods is not None:
            out["methods"] = [m.to_dict() for m in self.methods]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Results:
        values = _known(cls, data)
        if values.get("ground_truth") is not None:
            values["ground_truth"] = GroundTruthResult.from_dict(values["ground_truth"])
        if values.get("methods") is not None:
            values["methods"] = [MethodResult.from_dict(m) for m in values["methods"]]
        values.setdefault("schema_version", data.get("schema_version", 0))  # 0: written before the version
        return cls(**values)


def as_results(results: Results | dict) -> Results:
    """Readers take either: the bake's object, or a results.json read back."""
    return results if isinstance(results, Results) else Results.from_dict(results)
