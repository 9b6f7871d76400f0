# SPDX-License-Identifier: GPL-3.0-or-later
"""What moved since the last committed results: the check `make bench-stages` and `make bench` end with.

A benchmark run compares its per-stage (or per-setting) medians against the results file as it was last
committed, and prints every entry whose ratio to the run's own baseline (the floor, or the PLAIN draw)
moved by more than ``THRESHOLD``, with the commits between the two runs: the list to bisect.  Ratios,
not milliseconds, because only ratios in the same run travel between machines and loads (issue 27: the
walks got 2.2x slower in frame time over 138 commits, and no run said so).

Pure: json and git only, so tests/core checks it without Blender.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Commits listed at most (the oldest first: where a bisection starts); the rest are counted.
MAX_COMMITS_LISTED = 40
# A median ratio that moved by more than this is reported.  Run-to-run noise of a stage median over the
# 9 scenes of stages.py on a quiet 2-core llvmpipe machine is 5-10%; 15% is the threshold.
THRESHOLD = 0.15


@dataclass(frozen=True)
class Move:
    name: str
    before: float
    after: float

    @property
    def change(self) -> float:
        return self.after / self.before - 1.0


def git(*args: str, root: Path = ROOT) -> str | None:
    """Output of a git command in `root`, or None where git or the repository is missing."""
    try:
        done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=False)
    except OSError:
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def current_commit(root: Path = ROOT) -> str:
    """HEAD's hash, with '-dirty' where tracked files differ from it (the run measured uncommitted code)."""
    head = git("rev-parse", "HEAD", root=root) or "unknown"
    dirty = git("status", "--porcelain", "--untracked-files=no", root=root)
    return head + ("-dirty" if dirty else "")


def committed_results(path: Path, root: Path = ROOT) -> tuple[dict | None, str | None]:
    """The results file as committed at HEAD, and the commit its numbers were measured at: the
    ``commit`` it records, else the commit that last changed it.  (None, None) where it was never
    committed."""
    rel = path.resolve().relative_to(root.resolve()).as_posix()
    text = git("show", f"HEAD:{rel}", root=root)
    if not text:
        return None, None
    doc = json.loads(text)
    measured_at = doc.get("commit") or git("log", "-1", "--format=%H", "--", rel, root=root)
    return doc, measured_at


def results_at(commit: str, script: str, args: list[str], root: Path = ROOT) -> dict:
    """Run `script` (a path in the repository) as it was at `commit`, in a scratch worktree with this
    interpreter, and return the results it writes (its ``--out``).  A committed file's numbers come from
    another day, and on a shared machine a day moves ratios by 20-40% (the textbook POM loop, which no
    commit touched, read 2.4x the floor in one committed table and 3.3x today): a baseline measured in
    the same hour, on the same machine, is the one to compare with."""
    commit = commit.removesuffix("-dirty")  # a run of a dirty tree is rerun at its commit
    with tempfile.TemporaryDirectory(prefix="pd_baseline_") as tmp:
        tree = Path(tmp) / "tree"
        if git("worktree", "add", "--detach", os.fspath(tree), commit, root=root) is None:
            raise RuntimeError(f"cannot check out {commit} in a worktree")
        try:
            out = Path(tmp) / "results.json"
            # Its tables and its own comparison are not this run's: only its results file is read.
            subprocess.run(
                [sys.executable, os.fspath(tree / script), *args, "--out", os.fspath(out)],
                cwd=tree,
                check=True,
                stdout=subprocess.DEVNULL,
            )
            return json.loads(out.read_text())
        finally:
            git("worktree", "remove", "--force", os.fspath(tree), root=root)


def stage_medians(doc: dict) -> dict[str, float]:
    """bench/stages.py: each stage's median over the scenes of time / floor."""
    keys = list(doc["scenes"][0]["per_floor"]) if doc.get("scenes") else []
    return {
        k: statistics.median(s["per_floor"][k] for s in doc["scenes"] if k in s["per_floor"]) for k in keys
    }


def sweep_medians(doc: dict) -> dict[str, float]:
    """bench/run.py: each timed setting's median over the scenes of frame time / PLAIN."""
    by_setting: dict[str, list[float]] = {}
    for r in doc.get("records", []):
        if r.get("ratio_to_plain") is not None:
            by_setting.setdefault(f"{r['family']} {r['setting']}", []).append(float(r["ratio_to_plain"]))
    return {k: statistics.median(v) for k, v in by_setting.items()}


def moves(before: dict[str, float], after: dict[str, float], threshold: float = THRESHOLD) -> list[Move]:
    """Entries in both runs whose value changed by more than `threshold` (relative), largest first."""
    found = [
        Move(k, before[k], after[k])
        for k in after
        if k in before and before[k] > 0 and abs(after[k] / before[k] - 1.0) > threshold
    ]
    return sorted(found, key=lambda m: -abs(m.change))


def commits_between(old: str | None, new: str = "HEAD", root: Path = ROOT) -> list[str]:
    """One line per commit after `old` up to `new` (oldest first); empty where unknown."""
    if not old:
        return []
    old = old.removesuffix("-dirty")
    log = git("log", "--reverse", "--format=%h %s", f"{old}..{new.removesuffix('-dirty')}", root=root)
    return [line[:120] for line in log.splitlines()] if log else []


def report(
    title: str,
    before: dict[str, float],
    after: dict[str, float],
    measured_at: str | None,
    now: str,
    *,
    unit: str,
    threshold: float = THRESHOLD,
    root: Path = ROOT,
    rerun: bool = False,
) -> str:
    """Plain text: what moved by more than `threshold` since the baseline run (the committed one, or one
    made now at that commit: `rerun`), and the commits between."""
    if not before:
        return f"{title}: no committed results to compare with."
    found = moves(before, after, threshold)
    where = "a run now of" if rerun else "the committed run of"
    head = f"{title}: against {where} {(measured_at or 'an unknown commit')[:12]}, this run at {now[:12]}"
    if not found:
        return f"{head}: nothing moved by more than {threshold:.0%} ({unit})."
    lines = [f"{head}: {len(found)} moved by more than {threshold:.0%} ({unit}):"]
    for m in found:
        lines.append(f"  {m.name}: {m.before:.2f} -> {m.after:.2f} ({m.change:+.0%})")
    between = commits_between(measured_at, now, root=root)
    if between:
        lines.append(f"commits between ({len(between)}; bisect with bench/stages.py at each):")
        lines += [f"  {c}" for c in between[:MAX_COMMITS_LISTED]]
        if len(between) > MAX_COMMITS_LISTED:
            lines.append(
                f"  ... and {len(between) - MAX_COMMITS_LISTED} more (git log --oneline {measured_at[:12]}..)"
            )
    elif measured_at and measured_at.removesuffix("-dirty") == now.removesuffix("-dirty"):
        lines.append("no commits between: the change is in the working tree (or the machine's load).")
    return "\n".join(lines)
