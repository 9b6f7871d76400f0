# SPDX-License-Identifier: GPL-3.0-or-later
"""Report building, no Blender: the speed-vs-error SVG plot, results JSON/CSV and report.html.

``speed_error_svg(points)`` is shared with the benchmark: a point is a dict
with ``method`` (curve label), ``setting``, ``time_ms`` and ``error`` (p99 uv
error in texels); each method is drawn as a curve over its settings and the
Pareto front (no other point is both faster and more accurate) is marked.
"""

from __future__ import annotations

import csv
import html
import json
import math
from pathlib import Path

from . import method_choice
from .comparison import pareto_front
from .results import CSV_NAME, JSON_NAME, GroundTruthResult, MethodResult, Results, as_results

PALETTE = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#ff7f0e",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#7f7f7f",
    "#bcbd22",
)
ERROR_FLOOR = 1e-3  # texels: errors below this plot on the floor (log axes cannot show 0)
LIMITED_MARK = "†"  # a figure the ground truth's capped resolution limits


def _log_ticks(lo: float, hi: float) -> list[float]:
    return [10.0**k for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)]


def _fmt(value: float) -> str:
    return f"{value:g}" if value >= 0.01 else f"{value:.0e}"


def speed_error_svg(
    points: list[dict],
    *,
    title: str = "Speed vs error",
    width: int = 720,
    height: int = 440,
    x_label: str = "frame time (ms, log)",
    y_label: str = "p99 uv error (texels, log)",
) -> str:
    """An SVG plot: x = time_ms, y = error, both log scale; one curve per method; Pareto front marked."""
    pts = [
        dict(p, error=max(float(p["error"]), ERROR_FLOOR), time_ms=max(float(p["time_ms"]), 1e-3))
        for p in points
        if math.isfinite(float(p["time_ms"])) and math.isfinite(float(p["error"]))
    ]
    left, right, top, bottom = 70, 210, 40, 50
    pw, ph = width - left - right, height - top - bottom
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">',
        f'<rect width="{width}" height="{height}" fill="white"/>',
        f'<text x="{left}" y="22" font-size="15" font-weight="bold">{html.escape(title)}</text>',
    ]
    if not pts:
        out.append(f'<text x="{left}" y="{top + 20}">no measurements</text></svg>')
        return "\n".join(out)
    xs = [p["time_ms"] for p in pts]
    ys = [p["error"] for p in pts]
    x_lo, x_hi = 10 ** math.floor(math.log10(min(xs))), 10 ** math.ceil(math.log10(max(xs)))
    y_lo, y_hi = 10 ** math.floor(math.log10(min(ys))), 10 ** math.ceil(math.log10(max(ys)) + 1e-9)
    if y_hi <= y_lo:
        y_hi = y_lo * 10
    if x_hi <= x_lo:
        x_hi = x_lo * 10

    def sx(x: float) -> float:
        return left + pw * (math.log10(x) - math.log10(x_lo)) / (math.log10(x_hi) - math.log10(x_lo))

    def sy(y: float) -> float:
        return top + ph * (1 - (math.log10(y) - math.log10(y_lo)) / (math.log10(y_hi) - math.log10(y_lo)))

    out.append(f'<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>')
    for t in _log_ticks(x_lo, x_hi):
        if x_lo <= t <= x_hi:
            out.append(f'<line x1="{sx(t):.1f}" y1="{top}" x2="{sx(t):.1f}" y2="{top + ph}" stroke="#ddd"/>')
            out.append(f'<text x="{sx(t):.1f}" y="{top + ph + 16}" text-anchor="middle">{_fmt(t)}</text>')
    for t in _log_ticks(y_lo, y_hi):
        if y_lo <= t <= y_hi:
            out.append(
                f'<line x1="{left}" y1="{sy(t):.1f}" x2="{left + pw}" y2="{sy(t):.1f}" stroke="#ddd"/>'
            )
            out.append(f'<text x="{left - 6}" y="{sy(t) + 4:.1f}" text-anchor="end">{_fmt(t)}</text>')
    out.append(
        f'<text x="{left + pw / 2}" y="{height - 12}" text-anchor="middle">{html.escape(x_label)}</text>'
    )
    out.append(
        f'<text x="16" y="{top + ph / 2}" text-anchor="middle" '
        f'transform="rotate(-90 16 {top + ph / 2})">{html.escape(y_label)}</text>'
    )
    front = pareto_front(pts)
    if len(front) > 1:
        path = " ".join(f"{sx(pts[i]['time_ms']):.1f},{sy(pts[i]['error']):.1f}" for i in front)
        out.append(
            f'<polyline points="{path}" fill="none" stroke="#000" stroke-width="1.5" stroke-dasharray="5,4"/>'
        )
    methods = list(dict.fromkeys(p["method"] for p in pts))
    for k, name in enumerate(methods):
        color = PALETTE[k % len(PALETTE)]
        mine = sorted((p for p in pts if p["method"] == name), key=lambda p: p["time_ms"])
        if len(mine) > 1:
            path = " ".join(f"{sx(p['time_ms']):.1f},{sy(p['error']):.1f}" for p in mine)
            out.append(f'<polyline points="{path}" fill="none" stroke="{color}" stroke-width="2"/>')
        for p in mine:
            tip = html.escape(
                f"{name}, {p.get('setting', '')}: {p['time_ms']:.3g} ms, {p['error']:.3g} texels"
            )
            out.append(
                f'<circle cx="{sx(p["time_ms"]):.1f}" cy="{sy(p["error"]):.1f}" r="4" fill="{color}">'
                f"<title>{tip}</title></circle>"
            )
        ly = top + 14 + 18 * k
        out.append(
            f'<line x1="{left + pw + 12}" y1="{ly - 4}" x2="{left + pw + 30}" y2="{ly - 4}" '
            f'stroke="{color}" stroke-width="3"/>'
        )
        out.append(f'<text x="{left + pw + 36}" y="{ly}">{html.escape(_short(name))}</text>')
    for i in front:
        p = pts[i]
        out.append(
            f'<circle cx="{sx(p["time_ms"]):.1f}" cy="{sy(p["error"]):.1f}" r="8" fill="none" '
            'stroke="#000" stroke-width="1.5"/>'
        )
    ly = top + 14 + 18 * len(methods) + 8
    out.append(
        f'<circle cx="{left + pw + 21}" cy="{ly - 4}" r="7" fill="none" stroke="#000" stroke-width="1.5"/>'
    )
    out.append(f'<text x="{left + pw + 36}" y="{ly}">Pareto front</text>')
    out.append(
        f'<text x="{left + pw + 12}" y="{ly + 18}" font-size="10">(dashed: best error for a time)</text>'
    )
    out.append("</svg>")
    return "\n".join(out)


def _short(name: str, limit: int = 26) -> str:
    return name if len(name) <= limit else name[: limit - 1] + "…"


# ---- Results files ----------------------------------------------------------------------------


def flatten(record: dict, prefix: str = "") -> dict:
    """Nested dicts as one level of dotted keys (for CSV)."""
    out = {}
    for key, value in record.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        elif isinstance(value, (list, tuple)):
            out[name] = json.dumps(value)
        else:
            out[name] = value
    return out


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def write_results(out_dir: Path, results: Results | dict) -> tuple[Path, Path]:
    """results.json (everything) and results.csv (one row per method render, every figure a column)."""
    out_dir = Path(out_dir)
    results = as_results(results)
    json_path = out_dir / JSON_NAME
    json_path.write_text(json.dumps(_json_safe(results.to_dict()), indent=2), encoding="utf-8")
    rows = [flatten(r.to_dict()) for r in results.rows]
    columns = list(dict.fromkeys(k for r in rows for k in r))
    csv_path = out_dir / CSV_NAME
    with csv_path.open("w", newline="", encoding="utf-8") as file:
        writer = csv.DictWriter(file, fieldnames=columns)
        writer.writeheader()
        for r in rows:
            writer.writerow(r)
    return json_path, csv_path


# ---- report.html ------------------------------------------------------------------------------


def _num(value, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        if math.isnan(value):
            return "–"
        if math.isinf(value):
            return "∞"
        return f"{value:.{digits}g}"
    return html.escape(str(value))


def meets(row: MethodResult, target: float) -> bool:
    """Whether the row keeps ``target``'s promise against the exact reference (method_choice.within: p99,
    wrong hits, holes and extra pixels; a row written before a rate was recorded is judged without it)."""
    ref = row.vs_reference
    coverage = ref.get("coverage", {})
    return method_choice.within(
        method_choice.promise(target),
        row.p99_vs_reference,
        ref.get("wrong_hit_rate", 0.0),
        coverage.get("hole_rate", 0.0),
        coverage.get("extra_rate", 0.0),
    )


def recommend(rows: list[MethodResult], *, target: float = 0.5) -> MethodResult | None:
    """The fastest render that keeps ``target``'s promise (``meets``)."""
    ok = [r for r in rows if meets(r, target)]
    return min(ok, key=lambda r: r.time_ms) if ok else None


def _automatic_item(auto: MethodResult, rows: list[MethodResult]) -> str:
    """One target's line: Automatic's pick, why, whether it met the target, and the fastest fixed row that
    does, with what it costs against the pick."""
    e = html.escape
    target = float(auto.params.get("error_target", float("nan")))
    picked, _, why = auto.chosen_by.partition(": ")
    verdict = "meets it" if meets(auto, target) else "<b>misses it</b>"
    text = (
        f"<li>target {target:g} texel: <b>{e(picked)}</b>, because {e(why)}; measured p99 "
        f"{_num(auto.p99_vs_reference)} texels vs exact, {_num(auto.time_ms)} ms ({verdict})"
    )
    fixed = [r for r in rows if not r.chosen_by and meets(r, target)]
    if fixed:
        best = min(fixed, key=lambda r: r.time_ms)
        ratio = best.time_ms / auto.time_ms if auto.time_ms > 0 else float("nan")
        text += (
            f". The table's fastest row meeting {target:g} texel: {e(best.method)} ({e(best.setting)}), "
            f"{_num(best.time_ms)} ms ({_num(ratio, 2)}× Automatic's time), p99 {_num(best.p99_vs_reference)}"
        )
    else:
        text += f". No fixed row of the table meets {target:g} texel"
    return text + ".</li>"


def _cycles_cells(c: dict) -> str:
    """The row's figures against Cycles' passes (– where Cycles did not judge it)."""
    if not c:
        return "<td>–</td>" * 4
    return (
        f"<td>{_num(c.get('coverage_mismatch_pct'), 2)}%</td><td>{_num(c.get('depth_p50_pct'), 2)} / "
        f"{_num(c.get('depth_p95_pct'), 2)} / {_num(c.get('depth_p99_pct'), 2)}</td>"
        f"<td>{_num(c.get('normal_p95_deg'))}</td><td>{_num(c.get('uv_p99_texels'))}</td>"
    )


def _setting_cell(row: MethodResult) -> str:
    """The row's setting; for the Automatic method, what it picked too."""
    picked = row.chosen_by.partition(": ")[0]
    return f"{row.setting} → {picked}" if picked else row.setting


def report_html(results: Results | dict, *, plot_file: str = "speed_error.svg") -> str:
    results = as_results(results)
    rows = results.rows
    gt = results.ground_truth or GroundTruthResult()
    capped = gt.coarser_than_asked or {}
    parts = _head_html(results)
    parts += _pick_html(results, plot_file)
    parts += _ground_truth_html(gt, capped)
    parts += _cycles_html(results.cycles or {}, gt)
    parts += _results_table_html(results, capped)
    parts += _sheets_html(rows)
    for w in results.warnings:
        parts.append(f"<p class='note'>Warning: {html.escape(w)}</p>")
    parts.append(_files_html(results, plot_file))
    parts.append("</body></html>")
    return "\n".join(parts)


def _head_html(results: Results) -> list[str]:
    e = html.escape
    return [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>Pixel Displacement: bake comparison</title>",
        "<style>body{font-family:sans-serif;max-width:1300px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}"
        "th{background:#f2f2f2}td.l{text-align:left}tr.front{background:#eef7ee}img{max-width:100%}"
        ".note{color:#555;font-size:13px}</style></head><body>",
        "<h1>Pixel Displacement: bake comparison</h1>",
        f"<p class='note'>{e(results.scene or '')} · {results.width}×{results.height} pixels · "
        f"camera {e(str(results.camera or ''))} · GPU backend {e(str(results.backend or ''))} "
        f"({e(str(results.renderer or ''))}) · Blender {e(str(results.blender or ''))}</p>",
    ]


def _pick_html(results: Results, plot_file: str) -> list[str]:
    """ "Which method to pick": the Automatic method's picks per target, the fastest row under half a texel,
    how to read the plot, and the plot."""
    e = html.escape
    rows = results.rows
    pick = recommend(rows)
    parts = ["<h2>Which method to pick</h2>"]
    if results.automatic_costs:
        parts.append(
            f"<p class='note'>The Automatic method weighed its candidates' height samples with costs "
            f"{e(str(results.automatic_costs.get('source', '')))}.</p>"
        )
    automatic = [r for r in rows if r.chosen_by]
    if automatic:
        parts.append(
            "<p>Per error target (p99 uv error against the exact reference; wrong hits, holes and extra pixels "
            "each under 0.1% of the pixels for a target under half a texel, 1% from half a texel): what the "
            "<b>Automatic</b> method (the panel's default) picked for this camera's view and why, and the fastest "
            "render in the table below meeting the same target.</p><ul>"
            + "".join(_automatic_item(r, rows) for r in automatic)
            + "</ul>"
        )
    if pick is not None:
        parts.append(
            f"<p>Without a target: <b>{e(pick.method)} ({e(pick.setting)})</b> is the fastest render here whose "
            f"99th-percentile error stays under half a height texel (wrong hits, holes and extra pixels "
            f"under 1%): "
            f"{pick.time_ms:.3g} ms per frame, p99 error {pick.p99_vs_reference:.3g}"
            " texels.</p>"
        )
    else:
        parts.append(
            "<p>No render here stays under half a texel of error at the 99th percentile; raise the quality "
            "settings (more steps) or use the interval grid.</p>"
        )
    parts.append(
        "<p>Read the plot left to right: further left is faster, lower is more accurate. Points ringed in black are "
        "on the <b>Pareto front</b>: no other render is both faster and more accurate, so pick among those, "
        "as far right as your frame budget allows. Methods off the front waste time for their accuracy. "
        "Error is the distance, in texels of the height image, between where a method's ray stops and "
        "where the exact intersection is; a p99 below 1 texel is invisible in practice, several texels show "
        "as swimming or missing detail. Holes are pixels the true surface covers that the method misses "
        "(thin features and silhouettes).</p>"
    )
    parts.append(f"<p><img src='{e(plot_file)}' alt='speed versus error plot'></p>")
    return parts


def _ground_truth_html(gt: GroundTruthResult, capped: dict) -> list[str]:
    """Truth A, the subdivided mesh: how it was diced, its own distance from the exact reference, and where
    the triangle budget diced it coarser than asked."""
    e = html.escape
    parts = ["<h2>Ground truth</h2>"]
    lattice = (
        "; on the height texels' lattice, each micro-triangle inside one bilinear cell so that the mesh is the "
        f"bilinear surface but for the saddles at the cells' corners: {e(', '.join(gt.texel_lattice))}"
        if gt.texel_lattice
        else ""
    )
    parts.append(
        f"<p>A: the surfaces subdivided and displaced as Cycles' Subdivision (Simple) and true displacement do, "
        "every face the camera may see diced to micro-edges of at most a texel and half a pixel where the "
        f"triangle budget allows, {gt.triangles:,} triangles (levels {e(json.dumps(gt.levels))}{lattice}), "
        f"built in {gt.build_seconds:.2f} s, one frame {gt.time_ms:.3g} ms, rasterised "
        "with the same shading into the same buffers. Its own distance from the exact per-pixel reference: p99 "
        f"{_num(gt.vs_reference.get('uv_error_texels', {}).get('p99'))} texels, coverage mismatch "
        f"{_num(gt.vs_reference.get('coverage', {}).get('holes'))} holes / "
        f"{_num(gt.vs_reference.get('coverage', {}).get('extra'))} extra pixels. Errors against the "
        "mesh below that level are the mesh's own tessellation, not the method's.</p>"
    )
    if capped:
        detail = "; ".join(
            f"{e(name)}: level {c['level']} where {c['needed_level']} was asked "
            f"({_num(c.get('needed_triangles'))} triangles against a budget of {_num(c.get('max_triangles'))}), "
            f"micro-edges up to {c['texels_per_segment']:.3g} texels and {_num(c.get('pixels_per_segment'))} px"
            for name, c in capped.items()
        )
        parts.append(
            f"<p><b>The ground truth is coarser than asked</b> (at most a texel and half a pixel per micro-edge; "
            f"{detail}): the triangle budget was met by dicing coarser. "
            f"Figures <i>vs mesh</i> marked {LIMITED_MARK} are limited by it: below about that many texels "
            "they measure the mesh's tessellation, not the method. The figures <i>vs exact</i> and "
            "<i>vs Cycles</i> are not limited by it.</p>"
        )
    return parts


def _cycles_html(cycles: dict, gt: GroundTruthResult) -> list[str]:
    """Truth B, Cycles' own displacement: how it was rendered, the mesh against it, what its render changed
    on temporary copies; or why it was skipped."""
    e = html.escape
    if not cycles.get("image"):
        return (
            [f"<p class='note'>Cycles reference: {e(cycles['skipped'])}</p>"] if cycles.get("skipped") else []
        )
    c = cycles
    gt_c = gt.vs_cycles or {}
    judged = (
        f" The ground truth mesh against it: coverage mismatch {_num(gt_c.get('coverage_mismatch_pct'))}%, "
        f"depth p99 {_num(gt_c.get('depth_p99_pct'))}% of the displacement range, uv p99 "
        f"{_num(gt_c.get('uv_p99_texels'))} texels."
        if gt_c
        else ""
    )
    parts = [
        f"<p>B: Cycles' own displacement ({e(c.get('method', ''))}, micro-polygons of "
        f"{_num(c.get('adaptive_pixel_size'))} px, {c.get('samples')} samples, {e(c.get('filter', ''))}, "
        f"{c.get('width')}×{c.get('height')} pixels, {c.get('seconds', 0):.1f} s): a per-pixel judge. "
        "Its Depth, Normal and UV passes and its alpha are the centre ray's first hit, as each method's "
        "buffers are, so every method is compared with it pixel by pixel (the <i>vs Cycles</i> columns and "
        "each sheet's last panel)." + judged + " The picture below uses the material's own shading: "
        f"compare shapes and silhouettes, not colours.</p><p><img src='{e(c['image'])}' alt='Cycles'></p>"
    ]
    if c.get("changed_on_copies"):
        items = "".join(f"<li>{e(x)}</li>" for x in c["changed_on_copies"])
        parts.append(
            f"<p class='note'>Changed for this render, on temporary copies only (the file's "
            f"objects and materials are untouched):</p><ul class='note'>{items}</ul>"
        )
    if c.get("scene_settings_restored"):
        parts.append(
            "<p class='note'>Scene settings set for the render and restored after it: "
            f"{e(', '.join(c['scene_settings_restored']))}.</p>"
        )
    return parts


def _results_table_html(results: Results, capped: dict) -> list[str]:
    """The results table, one row per render (Pareto-front rows green), and the note on its columns."""
    e = html.escape
    rows = results.rows
    with_cycles = any(r.vs_cycles for r in rows)
    parts = [
        "<h2>Results</h2><table><tr><th>method</th><th>setting</th><th>frame ms</th>"
        "<th>fetches/px</th><th>iter/px</th><th>p99 uv err<br>vs exact (texels)</th>"
        "<th>holes<br>vs exact</th><th>p99 uv err<br>vs mesh</th><th>p99 depth err<br>vs mesh (rel.)</th>"
        "<th>p50 normal err<br>vs mesh (°)</th><th>coverage<br>mismatch px</th><th>colour<br>PSNR dB</th>"
        "<th>image test<br>(Blender's)</th>"
        + (
            "<th>coverage<br>mismatch<br>vs Cycles</th><th>depth err<br>p50 / p95 / p99<br>vs Cycles "
            "(% of range)</th><th>p95 normal err<br>vs Cycles (°)</th><th>p99 uv err<br>vs Cycles (texels)</th>"
            if with_cycles
            else ""
        )
        + "</tr>"
    ]
    front = (
        {
            id(rows[i])
            for i in pareto_front(
                [{"time_ms": r.time_ms, "error": max(r.p99_vs_reference, ERROR_FLOOR)} for r in rows]
            )
        }
        if rows
        else set()
    )
    mark = LIMITED_MARK if capped else ""
    for r in rows:
        ref, mesh = r.vs_reference, r.vs_ground_truth
        cov = mesh["coverage"]
        test = r.image_test
        parts.append(
            f"<tr class='{'front' if id(r) in front else ''}'><td class='l'>{e(r.method)}</td>"
            f"<td class='l'>{e(_setting_cell(r))}</td><td>{_num(r.time_ms)}</td><td>{_num(r.fetches_per_pixel)}</td>"
            f"<td>{_num(r.iterations_per_pixel)}</td><td>{_num(ref['uv_error_texels']['p99'])}</td>"
            f"<td>{_num(ref['coverage']['hole_rate'] * 100, 2)}%</td><td>{_num(mesh['uv_error_texels']['p99'])}{mark}</td>"
            f"<td>{_num(mesh['depth_error_relative']['p99'])}</td><td>{_num(mesh.get('normal_error_deg', {}).get('p50'))}</td>"
            f"<td>{cov['holes'] + cov['extra']}</td><td>{_num(mesh.get('color_psnr'))}</td>"
            f"<td>{'pass' if test.get('passed') else 'fail'} ({_num(test.get('fail_percent'), 2)}%)</td>"
            + (_cycles_cells(r.vs_cycles) if with_cycles else "")
            + "</tr>"
        )
    parts.append(
        "</table><p class='note'>Green rows are on the Pareto front. Image test: OpenImageIO compare "
        f"against the mesh's colour image, a pixel fails above {_or(results.fail_threshold, 0.016)}, the "
        f"image fails above {_or(results.fail_percent, 1.0)}% failing pixels (Blender's render tests). "
        "Relative depth error is in units of the displacement range. <i>vs Cycles</i>: against Cycles' own "
        "passes at its resolution; coverage mismatch is the pixels one side covers and the other does not, "
        "in % of the pixels Cycles covers; depth is planar (Cycles' Z pass) in % of the displacement range; "
        "normals are turned to face the camera, as Cycles' Normal pass does.</p>"
    )
    return parts


def _sheets_html(rows: list[MethodResult]) -> list[str]:
    e = html.escape
    parts = [
        "<h2>Sheets</h2><p class='note'>Each sheet: the method | the subdivided mesh | uv error against "
        "the mesh (texels; magenta: coverage differs) | height fetches per pixel"
        + (
            " | depth error against Cycles (% of the displacement range; magenta: coverage differs)"
            if any(r.vs_cycles for r in rows)
            else ""
        )
        + ".</p>"
    ]
    for r in rows:
        parts.append(
            f"<h3>{e(r.method)} · {e(r.setting)}</h3><p><img src='{e(r.files['sheet'])}' "
            f"alt='{e(r.method)}'></p>"
        )
    return parts


def written_files(results: Results | dict, plot_file: str = "speed_error.svg") -> list[tuple[str, str]]:
    """(label, file name) of every file a bake wrote, report.html aside."""
    results = as_results(results)
    gt = results.ground_truth
    out = [
        ("results (everything, JSON)", JSON_NAME),
        ("results (one row per render, CSV)", CSV_NAME),
        ("speed vs error plot", plot_file),
    ]
    if gt is not None:
        out += [(f"ground truth: {key}", getattr(gt, key)) for key in ("image", "depth") if getattr(gt, key)]
    if (results.cycles or {}).get("image"):
        out.append(("Cycles reference", results.cycles["image"]))
    for r in results.rows:
        out += [(f"{r.method} ({r.setting}): {kind}", name) for kind, name in r.files.items()]
    return out


def _or(value, default):
    return default if value is None else value


def _files_html(results: Results, plot_file: str) -> str:
    e = html.escape
    items = "".join(
        f"<li><a href='{e(name)}'>{e(name)}</a> <span class='note'>{e(label)}</span></li>"
        for label, name in written_files(results, plot_file)
    )
    return f"<h2>Files</h2><ul>{items}</ul>"


def incomplete_html(results: Results | dict) -> str:
    """report.html of a bake that was stopped: says so first, then links what was written."""
    results = as_results(results)
    e = html.escape
    return (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>Pixel Displacement: incomplete bake</title>"
        "</head><body style='font-family:sans-serif'><h1>Incomplete bake</h1>"
        f"<p><b>This bake was stopped</b> after: {e(str(results.stopped_after or ''))}. The files in this "
        "folder are partial and some may be from an earlier bake; run it again for a report.</p>"
        f"{_files_html(results, 'speed_error.svg')}</body></html>"
    )
