# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator ``Bake Comparison``: the bake from the UI, one step per timer tick, cancellable with Esc."""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from ..bake import job as bake_job
from ..bake import result_images
from ..core import bake_plan, methods
from ..properties import title_case
from ..render import ground_truth
from . import open_report


def _method_label(method_id: str) -> str:
    if method_id == methods.AUTOMATIC:
        return methods.AUTOMATIC_LABEL
    return "Interval Grid" if method_id == "INTERVAL" else title_case(methods.method(method_id).label)


_METHOD_ITEMS = [
    (m, _method_label(m), f"Compare {_method_label(m)} at its default quality settings")
    for m in dict.fromkeys(e.method_id for e in bake_plan.default_plan())
]


class PIXELDISP_OT_bake_comparison(bpy.types.Operator):
    """Compare the per-pixel methods with true subdivided displacement and Cycles; write an HTML report"""

    bl_idname = "pixel_displacement.bake_comparison"
    bl_label = "Bake Comparison"
    bl_options = {"REGISTER"}

    directory: StringProperty(
        name="Output Folder", subtype="DIR_PATH", default="//pixel_displacement_report/"
    )
    methods: EnumProperty(
        name="Methods",
        items=_METHOD_ITEMS,
        options={"ENUM_FLAG"},
        default={item[0] for item in _METHOD_ITEMS},
    )
    use_scene_resolution: BoolProperty(
        name="Scene Resolution",
        default=True,
        description="Bake at the scene's render resolution and percentage, as F12",
    )
    width: IntProperty(name="Width", default=640, min=16, max=8192)
    height: IntProperty(name="Height", default=360, min=16, max=8192)
    load_images: BoolProperty(
        name="Load Images",
        default=True,
        description="Load the sheets and reference images as images named 'PD ...' "
        "(new images: yours are never replaced)",
    )
    max_triangles: IntProperty(
        name="Max Triangles",
        default=ground_truth.DEFAULT_MAX_TRIANGLES,
        min=1000,
        description="Triangle budget of the ground-truth mesh: where a texel and half a pixel per "
        "micro-edge would take more, it is diced coarser and the report says by how much",
    )
    cycles_samples: IntProperty(
        name="Cycles Samples",
        default=16,
        min=0,
        max=4096,
        description="Samples of the Cycles reference; 0 skips it",
    )

    _timer = None
    _steps = None
    _job = None

    @classmethod
    def poll(cls, context):
        scene = context.scene
        if scene is None:
            cls.poll_message_set("No scene")
            return False
        if scene.camera is None:
            cls.poll_message_set("The scene needs a camera: the comparison renders the camera's view")
            return False
        if not any(
            s.material is not None and s.material.pixel_displacement.enabled
            for o in scene.objects
            if o.type == "MESH"
            for s in o.material_slots
        ):
            cls.poll_message_set("Enable Pixel Displacement on a material of a visible mesh first")
            return False
        return True

    def _options(self) -> bake_job.BakeOptions:
        plan = [e for e in bake_plan.default_plan() if e.method_id in self.methods]
        return bake_job.BakeOptions(
            out_dir=Path(bpy.path.abspath(self.directory)),
            plan=plan,
            resolution=None if self.use_scene_resolution else (self.width, self.height),
            max_triangles=self.max_triangles,
            cycles=self.cycles_samples > 0,
            cycles_samples=max(self.cycles_samples, 1),
        )

    def _check(self) -> str:
        if not self.methods:
            return "Choose at least one method"
        if self.directory.startswith("//") and not bpy.data.filepath:
            return "Save the file first or choose an absolute output folder"
        return ""

    def execute(self, context):
        problem = self._check()
        if problem:
            self.report({"ERROR"}, problem)
            return {"CANCELLED"}
        if bpy.app.background or context.window is None:
            # No event loop to step in: run every step now.
            wm = context.window_manager
            wm.progress_begin(0, 100)

            def progress(fraction: float, text: str) -> None:
                wm.progress_update(int(fraction * 100))
                print(f"Bake Comparison: [{fraction * 100:5.1f}%] {text}", flush=True)  # one line per step

            try:
                job = bake_job.BakeJob(context.scene, self._options())
                for fraction, text in job.steps():
                    progress(fraction, text)
            except (bake_job.BakeError, OSError) as error:
                self.report({"ERROR"}, f"Bake Comparison: {error}")
                return {"CANCELLED"}
            except KeyboardInterrupt:
                self.report(
                    {"WARNING"}, "Bake Comparison interrupted; the files written so far are marked incomplete"
                )
                return {"CANCELLED"}
            finally:
                wm.progress_end()
            self._report_done(job)
            return {"FINISHED"}
        # In the UI: one step per timer tick, so Blender stays responsive and Esc cancels.
        self._job = bake_job.BakeJob(context.scene, self._options())
        self._steps = self._job.steps()
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(0.05, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        return context.window_manager.invoke_props_dialog(self)

    def _report_done(self, job: bake_job.BakeJob) -> None:
        out = Path(bpy.path.abspath(self.directory))
        open_report.last_report = out / "report.html"
        # The bake's log replayed as reports; the bake finished, so nothing in it is an ERROR report
        # (which a Python call would also turn into an exception).
        job.log.replay(lambda e: self.report({"INFO" if e.severity == "INFO" else "WARNING"}, e.text))
        loaded = result_images.load_result_images(job.results, out) if self.load_images else []
        images = f"; {len(loaded)} images loaded ('PD ...' in the Image Editor)" if loaded else ""
        self.report({"INFO"}, f"Bake Comparison written to {out / 'report.html'}{images}")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "directory")
        layout.prop(self, "methods")
        layout.prop(self, "use_scene_resolution")
        if not self.use_scene_resolution:
            row = layout.row()
            row.prop(self, "width")
            row.prop(self, "height")
        layout.prop(self, "load_images")
        layout.prop(self, "max_triangles")
        layout.prop(self, "cycles_samples")

    def _finish(self, context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        context.workspace.status_text_set(None)

    def _cancelled(self, context):
        self._steps.close()  # the folder's report then says the bake is incomplete
        self._finish(context)
        self.report(
            {"WARNING"}, "Bake Comparison cancelled; the files written so far are kept, marked incomplete"
        )
        return {"CANCELLED"}

    def modal(self, context, event):
        if event.type == "ESC":
            return self._cancelled(context)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            fraction, message = next(self._steps)
        except KeyboardInterrupt:  # Esc inside the Cycles render
            return self._cancelled(context)
        except StopIteration:
            self._finish(context)
            self._report_done(self._job)
            return {"FINISHED"}
        except (bake_job.BakeError, OSError) as error:
            self._finish(context)
            self.report({"ERROR"}, f"Bake Comparison: {error}")
            return {"CANCELLED"}
        context.window_manager.progress_update(int(fraction * 100))
        context.workspace.status_text_set(f"Bake Comparison: {message} (Esc to cancel)")
        return {"RUNNING_MODAL"}
