// SPDX-License-Identifier: GPL-3.0-or-later
// Flamenco job type: a Pixel Displacement bake sweep (the tasks of `bake --plan`), then one merge.
//
// Install: copy this file into the Manager's `scripts/` folder (next to flamenco-manager) and restart it.
// Submit: a job of type "pixel-displacement-sweep" whose setting `plan` holds SWEEP/plan.json's text,
// e.g. with Flamenco's API from the submitting machine.  Each planned task becomes one Flamenco task
// that runs `{blender} -b -c pixel_displacement bake ...` with the plan's own arguments; a last task
// runs `bake-merge SWEEP` once every bake task is done.  The sweep folder must be on storage every
// Worker sees at the same path (Flamenco's shared storage).
//
// Untested against a live Manager (none can be built here); tests/core/test_flamenco_job_type.py runs
// compileJob under Node.js with a stand-in of the Manager's `author` API, checking the tasks it makes.

const JOB_TYPE = {
    label: "Pixel Displacement Sweep",
    settings: [
        { key: "plan", type: "string", required: true, visible: "hidden",
          description: "The sweep's plan.json (written by `bake --plan`), as text" },
        { key: "merge", type: "bool", default: true, visible: "submission",
          description: "Merge the shards into one report once every bake task is done" },
    ],
};

const PLAN_VERSION = 1;  // core/sweep.py PLAN_VERSION: the plan layout this script reads

function compileJob(job) {
    const plan = JSON.parse(job.settings.plan);
    if (plan.plan_version !== PLAN_VERSION) {
        throw `plan.json is version ${plan.plan_version}; this job type reads version ${PLAN_VERSION}`;
    }
    if (!plan.tasks || plan.tasks.length === 0) {
        throw "the plan holds no tasks";
    }
    const bakes = [];
    for (const planned of plan.tasks) {
        const task = author.Task(`bake-${planned.id}`, "blender");
        task.addCommand(author.Command("blender-render", {
            exe: "{blender}",
            exeArgs: "{blenderArgs}",
            argsBefore: [],
            blendfile: "",  // the add-on opens the task's file itself (--blend)
            args: ["-c", "pixel_displacement", ...planned.arguments],
        }));
        job.addTask(task);
        bakes.push(task);
    }
    if (job.settings.merge === false) {
        return;
    }
    const merge = author.Task("merge", "blender");
    merge.addCommand(author.Command("blender-render", {
        exe: "{blender}",
        exeArgs: "{blenderArgs}",
        argsBefore: [],
        blendfile: "",
        args: ["-c", "pixel_displacement", "bake-merge", plan.sweep],
    }));
    for (const bake of bakes) {
        merge.addDependency(bake);
    }
    job.addTask(merge);
}
