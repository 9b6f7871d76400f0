# SPDX-License-Identifier: GPL-3.0-or-later
"""The Flamenco job type (farm/flamenco/pixel_displacement_sweep.js) compiles a plan into one task per
planned bake plus a merge that waits for them all.

Flamenco's Manager runs job types in its own JavaScript engine with an ``author`` API; none can be built
here, so Node.js runs the script with a stand-in of that API (the names and argument shapes of Flamenco
3's simple_blender_render.js).  This checks our script, not Flamenco.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
from pixel_displacement.core import sweep

SCRIPT = Path(__file__).resolve().parents[2] / "farm" / "flamenco" / "pixel_displacement_sweep.js"

HARNESS = r"""
const fs = require("fs"), vm = require("vm");
const made = [];
const author = {
  Task: (name, type) => { const t = {name, type, commands: [], deps: [],
    addCommand(c) { this.commands.push(c); }, addDependency(d) { this.deps.push(d.name); }}; return t; },
  Command: (name, params) => ({name, params}),
};
const job = {settings: JSON.parse(process.argv[2]), addTask(t) { made.push(t); }};
const context = {author, print: () => {}, JSON};
vm.createContext(context);
vm.runInContext(fs.readFileSync(process.argv[1], "utf8") + "\ncompileJob(job_);", Object.assign(context, {job_: job}));
console.log(JSON.stringify(made.map(t => ({name: t.name, type: t.type, commands: t.commands, deps: t.deps}))));
"""


def _compile(settings: dict) -> subprocess.CompletedProcess:
    node = shutil.which("node")
    if node is None:
        pytest.fail(
            "Node.js (node) is needed to run the Flamenco job type's test; install it (apt-get install nodejs)"
        )
    return subprocess.run(
        [node, "-e", HARNESS, str(SCRIPT), json.dumps(settings)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_each_planned_task_becomes_a_blender_task_and_the_merge_waits_for_all(tmp_path):
    tasks = sweep.plan_tasks({"/shots/a.blend": ["C1", "C2"], "/shots/b.blend": ["C1"]}, [1, 2], [("", ())])
    plan = sweep.plan_dict(tasks, tmp_path)
    result = _compile({"plan": json.dumps(plan), "merge": True})
    assert result.returncode == 0, result.stderr
    made = json.loads(result.stdout)
    assert len(made) == len(tasks) + 1 == 7
    for task, flamenco in zip(tasks, made, strict=False):
        (command,) = flamenco["commands"]
        assert flamenco["name"] == f"bake-{task.id}" and command["name"] == "blender-render"
        assert command["params"]["args"] == ["-c", "pixel_displacement", *task.arguments(tmp_path)]
        assert command["params"]["blendfile"] == ""  # the add-on opens --blend itself
    merge = made[-1]
    assert merge["commands"][0]["params"]["args"][-2:] == ["bake-merge", str(tmp_path)]
    assert sorted(merge["deps"]) == sorted(f"bake-{t.id}" for t in tasks)


def test_a_plan_of_another_version_is_refused(tmp_path):
    plan = sweep.plan_dict(sweep.plan_tasks({"/a.blend": [""]}, [None], [("", ())]), tmp_path)
    plan["plan_version"] = 2
    result = _compile({"plan": json.dumps(plan)})
    assert result.returncode != 0 and "version 2" in result.stderr
