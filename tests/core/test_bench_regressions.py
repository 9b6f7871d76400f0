# SPDX-License-Identifier: GPL-3.0-or-later
"""bench/regressions.py: what a benchmark run reports as moved since the committed results (pure)."""

from __future__ import annotations

import json
import subprocess

from pixel_displacement.bench import regressions


def _stages(**ratios: float) -> dict:
    return {"scenes": [{"per_floor": dict(ratios)}, {"per_floor": dict(ratios)}]}


def test_only_entries_beyond_the_threshold_are_reported_largest_first():
    before = {"floor": 1.0, "default": 7.0, "MAXMIP": 11.0, "POM": 5.0}
    after = {"floor": 1.0, "default": 14.0, "MAXMIP": 11.5, "POM": 4.0, "new stage": 3.0}
    found = regressions.moves(before, after)
    assert [m.name for m in found] == ["default", "POM"]  # +100%, -20%; MAXMIP +4.5% and new stages are not
    assert abs(found[0].change - 1.0) < 1e-12


def test_stage_and_sweep_medians():
    doc = {"scenes": [{"per_floor": {"a": 1.0}}, {"per_floor": {"a": 3.0}}, {"per_floor": {"a": 2.0}}]}
    assert regressions.stage_medians(doc) == {"a": 2.0}
    sweep = {
        "records": [
            {"family": "POM", "setting": "16", "ratio_to_plain": 2.0},
            {"family": "POM", "setting": "16", "ratio_to_plain": 4.0},
            {"family": "CELLS", "setting": "exact", "ratio_to_plain": None},
        ]
    }
    assert regressions.sweep_medians(sweep) == {"POM 16": 3.0}


def _repo(tmp_path):
    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    git("config", "user.email", "t@example.invalid")
    git("config", "user.name", "t")
    results = tmp_path / "bench" / "results" / "stages.json"
    results.parent.mkdir(parents=True)
    results.write_text(json.dumps(_stages(floor=1.0, default=7.0)))
    git("add", "-A")
    git("commit", "-q", "-m", "stages measured")
    (tmp_path / "walks.glsl").write_text("slower\n")
    git("add", "-A")
    git("commit", "-q", "-m", "exact walks at cell edges")
    return results


def test_report_names_what_moved_and_the_commits_between(tmp_path):
    results = _repo(tmp_path)
    committed, measured_at = regressions.committed_results(results, root=tmp_path)
    assert committed == _stages(floor=1.0, default=7.0)
    now = regressions.current_commit(root=tmp_path)
    text = regressions.report(
        "stages",
        regressions.stage_medians(committed),
        {"floor": 1.0, "default": 9.9},
        measured_at,
        now,
        unit="median time / floor",
        root=tmp_path,
    )
    assert "default: 7.00 -> 9.90 (+41%)" in text
    assert "floor" not in text.split("\n", 1)[1]
    assert "exact walks at cell edges" in text and "stages measured" not in text


def test_nothing_moved_and_nothing_committed(tmp_path):
    results = _repo(tmp_path)
    committed, measured_at = regressions.committed_results(results, root=tmp_path)
    now = regressions.current_commit(root=tmp_path)
    same = regressions.stage_medians(committed)
    assert "nothing moved" in regressions.report(
        "stages", same, same, measured_at, now, unit="x", root=tmp_path
    )
    assert regressions.committed_results(tmp_path / "bench" / "results" / "quick.json", root=tmp_path) == (
        None,
        None,
    )
    assert "no committed results" in regressions.report("quick sweep", {}, same, None, now, unit="x")


def test_a_baseline_is_rerun_at_its_commit_in_a_scratch_worktree(tmp_path):
    results = _repo(tmp_path)
    script = tmp_path / "bench" / "measure.py"
    script.write_text(
        "import json, pathlib, sys\n"
        "out = pathlib.Path(sys.argv[sys.argv.index('--out') + 1])\n"
        "here = pathlib.Path(__file__).resolve().parents[1]\n"
        "out.write_text(json.dumps({'tree': (here / 'walks.glsl').read_text(), 'args': sys.argv[1:-2]}))\n"
    )
    subprocess.run(["git", "add", "-A"], cwd=tmp_path, check=True)
    subprocess.run(["git", "commit", "-q", "-m", "a measuring script"], cwd=tmp_path, check=True)
    (tmp_path / "walks.glsl").write_text("faster\n")  # uncommitted: the rerun must not see it
    commit = regressions.git("rev-parse", "HEAD", root=tmp_path)
    doc = regressions.results_at(commit + "-dirty", "bench/measure.py", ["--small"], root=tmp_path)
    assert doc == {"tree": "slower\n", "args": ["--small"]}
    assert regressions.git("worktree", "list", root=tmp_path).count("\n") == 0  # the scratch tree is gone
    assert results.exists()
