# SPDX-License-Identifier: GPL-3.0-or-later
"""The merged report of a bake sweep: one page over every shard (pure: strings and files, no Blender).

Across the sweep: each method setting's time and error over the shards, the Pareto front of their
medians, what the Automatic method picked where, and the shards not merged with why.  Per shard: its
scene, camera and frame, its table, and a link to its own report (tables, sheets, images), which stays in
its task folder.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

from . import sweep
from .report import speed_error_svg

REPORT_NAME = "report.html"
SUMMARY_NAME = "sweep.json"
PLOT_NAME = "speed_error.svg"

_STYLE = (
    "<style>body{font-family:sans-serif;max-width:1300px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;font-size:13px;margin-bottom:1em}td,th{border:1px solid #ccc;"
    "padding:3px 6px;text-align:right}th{background:#f2f2f2}td.l{text-align:left}tr.front{background:#eef7ee}"
    ".note{color:#555;font-size:13px}.bad{color:#a00}</style>"
)


def _num(value, digits: int = 3) -> str:
    if value is None:
        return "–"
    try:
        return f"{float(value):.{digits}g}"
    except (TypeError, ValueError):
        return html.escape(str(value))


def _summary_table(summary: dict) -> str:
    rows = "".join(
        f"<tr class='{'front' if m['on_front'] else ''}'><td class='l'>{html.escape(m['label'])}</td>"
        f"<td>{m['shards']}</td><td>{_num(m['time_ms'].get('median'))}</td>"
        f"<td>{_num(m['time_ms'].get('min'))}–{_num(m['time_ms'].get('max'))}</td>"
        f"<td>{_num(m['p99_uv_error_texels'].get('median'))}</td>"
        f"<td>{_num(m['p99_uv_error_texels'].get('max'))}</td><td>{'yes' if m['on_front'] else ''}</td></tr>"
        for m in sorted(summary["methods"], key=lambda m: m["time_ms"].get("median") or 0.0)
    )
    return (
        "<table><tr><th>method (setting)</th><th>shards</th><th>frame ms<br>median</th><th>frame ms<br>range</th>"
        "<th>p99 uv err vs exact<br>median (texels)</th><th>p99 uv err<br>worst shard</th><th>Pareto front</th></tr>"
        f"{rows}</table>"
    )


def _shard_section(shard: sweep.Shard, sweep_dir: Path) -> str:
    e = html.escape
    task = shard.task
    where = f"{Path(task.blend).name} · camera {task.camera or '(scene camera)'} · " + (
        f"frame {task.frame}" if task.frame is not None else "its saved frame"
    )
    if task.group:
        where += f" · methods {task.group}"
    link = Path(sweep.TASKS_DIR) / task.id / REPORT_NAME
    head = f"<h3>{e(where)}</h3><p class='note'>task {e(task.id)} · <a href='../{e(str(link))}'>its report</a></p>"
    if shard.status != "done":
        return head + f"<p class='bad'>{e(shard.status)}: {e(shard.why)}</p>"
    results = shard.results
    rows = []
    for r in results.rows:
        cycles = r.to_dict().get("vs_cycles") or {}
        rows.append(
            f"<tr><td class='l'>{e(r.method)}</td><td class='l'>{e(r.setting)}</td><td>{_num(r.time_ms)}</td>"
            f"<td>{_num(r.p99_vs_reference)}</td>"
            f"<td>{_num(r.vs_reference.get('coverage', {}).get('hole_rate'))}</td>"
            f"<td>{_num(r.vs_ground_truth.get('uv_error_texels', {}).get('p99'))}</td>"
            f"<td>{_num(cycles.get('depth_p99_pct'))}</td>"
            f"<td class='l'>{e(r.chosen_by)}</td></tr>"
        )
    return head + (
        f"<p class='note'>{e(str(results.scene))} · {results.width}×{results.height} · "
        f"{e(str(results.renderer))}</p><table><tr><th>method</th><th>setting</th><th>frame ms</th>"
        "<th>p99 uv err<br>vs exact</th><th>hole rate<br>vs exact</th><th>p99 uv err<br>vs mesh</th>"
        "<th>depth p99 vs Cycles<br>(% of range)</th><th>Automatic picked</th></tr>"
        f"{''.join(rows)}</table>"
    )


def report_html(merged: sweep.Merged, sweep_dir: Path) -> str:
    summary = sweep.summary(merged)
    e = html.escape
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>Pixel Displacement: sweep</title>",
        _STYLE,
        "</head><body><h1>Pixel Displacement: bake sweep</h1>",
        f"<p>{summary['shards_done']} of {summary['shards_planned']} shards merged.</p>",
    ]
    if summary["not_done"] or summary["problems"]:
        items = "".join(
            f"<li>{e(s['task'])}: {e(s['status'])}, {e(s['why'])}</li>" for s in summary["not_done"]
        )
        items += "".join(f"<li>{e(p)}</li>" for p in summary["problems"])
        parts.append(f"<h2 class='bad'>Not merged</h2><ul>{items}</ul>")
    parts.append(
        "<h2>Across the sweep</h2><p class='note'>Each method setting's frame time and p99 uv error against "
        "the exact reference, over the shards that ran it; green rows are on the Pareto front of the "
        "medians (no other setting is both faster and more accurate on the median).</p>"
    )
    parts.append(_summary_table(summary))
    parts.append(f"<p><img src='{PLOT_NAME}' alt='speed versus error over the sweep'></p>")
    if summary["automatic_picks"]:
        items = "".join(
            f"<li>{e(p['task'])}: {e(p['method'])} drew {e(p['chosen'])}</li>"
            for p in summary["automatic_picks"]
        )
        parts.append(f"<h2>What the Automatic method picked</h2><ul>{items}</ul>")
    parts.append("<h2>Per shard</h2>")
    parts.extend(_shard_section(s, sweep_dir) for s in merged.shards)
    parts.append("</body></html>")
    return "\n".join(parts)


def write(merged: sweep.Merged, sweep_dir: Path) -> Path:
    """Write merged/report.html, merged/sweep.json and the plot; only inside SWEEP/merged/."""
    out = Path(sweep_dir) / sweep.MERGED_DIR
    out.mkdir(parents=True, exist_ok=True)
    summary = sweep.summary(merged)
    points = [
        {
            "method": m["method"],
            "setting": m["setting"],
            "time_ms": m["time_ms"]["median"],
            "error": m["p99_uv_error_texels"]["median"],
        }
        for m in summary["methods"]
        if m["time_ms"].get("n") and m["p99_uv_error_texels"].get("n")
    ]
    (out / PLOT_NAME).write_text(speed_error_svg(points, title="Speed vs error over the sweep (medians)"))
    (out / SUMMARY_NAME).write_text(json.dumps(sweep.merged_dict(merged), indent=1, allow_nan=True))
    path = out / REPORT_NAME
    path.write_text(report_html(merged, sweep_dir))
    return path
