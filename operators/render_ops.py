"""The "Render SPH Volume to EXR" operators: scene camera, scene resolution; one EXR, or one
EXR per frame of the scene's range."""
import bpy
from bpy.props import BoolProperty, IntProperty, StringProperty

from ..sph_volume.errors import SPHVolumeError
from .api import iter_render_animation, render_animation, render_to_exr
from .scene_composite import disable_composite, enable_composite

_ERRORS = (SPHVolumeError, OSError, ValueError)


class SPHVOLUME_OT_render_exr(bpy.types.Operator):
    """Render the SPH dataset from the scene camera at the scene resolution to an EXR file"""
    bl_idname = "sph_volume.render_exr"
    bl_label = "Render SPH Volume to EXR"

    filepath: StringProperty(name="File", subtype="FILE_PATH", default="",
                             description="EXR to write; empty = the scene's SPH output path")
    only_active: BoolProperty(name="Only the Active Dataset", default=False,
                              description="Render the active dataset alone; off = every "
                                          "dataset enabled for render, together (as F12)")

    def execute(self, context):
        try:
            out = render_to_exr(self.filepath or None, context.scene,
                                _dataset(context) if self.only_active else None)
        except _ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        stages = ", ".join(f"{k} {out[k]:.2f} s" for k in ("read", "hierarchy", "select", "plan",
                                                            "resample", "raycast", "write"))
        self.report({"INFO"}, f"Wrote {out['exr']} ({stages})")
        return {"FINISHED"}


def _dataset(context):
    obj = context.active_object
    return obj if obj is not None and obj.sph_volume.is_dataset else None


class SPHVOLUME_OT_render_animation(bpy.types.Operator):
    """Render every frame of the range to its own EXR (RGBA, Z, T), each written whole; frames
    already written are skipped, so a re-run resumes an interrupted animation. Esc cancels
    between frames"""
    bl_idname = "sph_volume.render_animation"
    bl_label = "Render SPH Animation to EXR"

    filepath: StringProperty(name="Frames", subtype="FILE_PATH", default="",
                             description="Pattern with #### for the frame number, or a folder; "
                                         "empty = the scene's SPH frames path")
    frame_start: IntProperty(name="Start", default=-1,
                             description="First frame; -1 = the scene's start frame")
    frame_end: IntProperty(name="End", default=-1,
                           description="Last frame; -1 = the scene's end frame")
    skip_existing: BoolProperty(name="Skip Existing", default=True,
                                description="Keep frames whose EXR exists (resume)")
    only_active: BoolProperty(name="Only the Active Dataset", default=False,
                              description="Render the active dataset alone; off = every "
                                          "dataset enabled for render, together (as F12)")

    def _args(self, context):
        scene = context.scene
        return dict(directory_or_pattern=self.filepath or scene.sph_volume.animation_output,
                    scene=scene, obj=_dataset(context) if self.only_active else None,
                    frame_start=None if self.frame_start < 0 else self.frame_start,
                    frame_end=None if self.frame_end < 0 else self.frame_end,
                    skip_existing=self.skip_existing)

    def _summary(self, written, skipped, stopped=False):
        what = "Stopped after" if stopped else "Rendered"
        self.report({"WARNING" if stopped else "INFO"},
                    f"{what} {written} frames ({skipped} already there were skipped)")

    # blocking: scripts, background mode, F3 with no event loop to come back to
    def execute(self, context):
        try:
            out = render_animation(**self._args(context))
        except _ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._summary(len(out["written"]), len(out["skipped"]))
        return {"FINISHED"}

    # interactive: one frame per timer tick, so the UI stays alive and Esc is seen
    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        args = self._args(context)
        scene = context.scene
        start = scene.frame_start if args["frame_start"] is None else args["frame_start"]
        end = scene.frame_end if args["frame_end"] is None else args["frame_end"]
        self._frames = iter_render_animation(**args)
        self._counts = [0, 0]
        self._wm = context.window_manager
        self._wm.progress_begin(0, max(1, end - start + 1))
        self._timer = self._wm.event_timer_add(0.01, window=context.window)
        self._wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _finish(self, context):
        self._frames.close()
        self._wm.event_timer_remove(self._timer)
        self._wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def modal(self, context, event):
        if event.type == "ESC":
            self._finish(context)
            self._summary(*self._counts, stopped=True)
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            info = next(self._frames)
        except StopIteration:
            self._finish(context)
            self._summary(*self._counts)
            return {"FINISHED"}
        except _ERRORS as exc:
            self._finish(context)
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._counts[1 if info["skipped"] else 0] += 1
        self._wm.progress_update(sum(self._counts))
        context.workspace.status_text_set(f"SPH Volume: frame {info['frame']} (Esc cancels)")
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        self._finish(context)


class SPHVOLUME_OT_composite_enable(bpy.types.Operator):
    """Put the SPH volume over this scene's own render (Cycles, EEVEE, ...): F12 and Render
    Animation then give the composite, with the volume's rays stopped at the scene's surfaces"""
    bl_idname = "sph_volume.composite_enable"
    bl_label = "Composite Over Scene Render"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        try:
            companion = enable_composite(context.scene)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"The volume renders in scene '{companion.name}'; the compositor "
                              "puts it over this scene's render")
        return {"FINISHED"}


class SPHVOLUME_OT_composite_disable(bpy.types.Operator):
    """Stop compositing the SPH volume over this scene's render (removes the companion scene
    and the compositor nodes, reconnecting what they interrupted)"""
    bl_idname = "sph_volume.composite_disable"
    bl_label = "Remove Volume Composite"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene.sph_volume.composite_scene is not None

    def execute(self, context):
        disable_composite(context.scene)
        return {"FINISHED"}


CLASSES = (SPHVOLUME_OT_render_exr, SPHVOLUME_OT_render_animation,
           SPHVOLUME_OT_composite_enable, SPHVOLUME_OT_composite_disable)
