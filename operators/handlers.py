"""Frame change: every series dataset loads the step mapped to the new frame and shows it
(step number, particle count; a missing step becomes a message on the object, not an error).
Render start: a scene composited with its volume hands its camera and resolution to the
companion scene that renders the volume (scene_composite.py)."""
import bpy
from bpy.app.handlers import persistent

from ..sph_volume.errors import SPHVolumeError
from .datasets import dataset_objects, file_particles, open_series
from .scene_composite import sync_companion


def show_step(obj, frame):
    """Load the step of ``frame`` for a series object and store what the panel shows."""
    s = obj.sph_volume
    if not s.series:
        return
    series = open_series(s)
    step = series.step_for_frame(frame)
    try:
        n = len(file_particles(obj, frame))
        error = ""
    except (SPHVolumeError, OSError) as exc:
        n, error = 0, str(exc)
    # write only what changed: every write tags the object for a depsgraph update
    if s.current_step != step:
        s.current_step = step
    if s.n_particles != n:
        s.n_particles = n
    if s.step_error != error:
        s.step_error = error


@persistent
def on_frame_change(scene, depsgraph=None):
    for obj in dataset_objects(scene):
        show_step(obj, scene.frame_current)


@persistent
def on_render_init(scene, depsgraph=None):
    sync_companion(scene)


HANDLERS = ((bpy.app.handlers.frame_change_post, on_frame_change),
            (bpy.app.handlers.render_init, on_render_init))


def add_handlers(pairs):
    """Append each (handler list, function) of ``pairs`` once (a reload must not add twice)."""
    for handlers, func in pairs:
        if func not in handlers:
            handlers.append(func)


def remove_handlers(pairs):
    """Take every copy of each (handler list, function) of ``pairs`` out."""
    for handlers, func in pairs:
        while func in handlers:
            handlers.remove(func)


class DrawHandler:
    """A 3D-viewport draw callback at ``stage`` ("POST_VIEW", "POST_PIXEL"), added at most
    once and removed again (``handle``: Blender's, None while not added)."""

    def __init__(self, callback, stage):
        self.callback, self.stage, self.handle = callback, stage, None

    def add(self):
        """Add the callback to every 3D viewport's window region (once)."""
        if self.handle is None:
            self.handle = bpy.types.SpaceView3D.draw_handler_add(self.callback, (), "WINDOW",
                                                                 self.stage)

    def remove(self):
        """Take it out again (nothing if it was not added)."""
        if self.handle is not None:
            bpy.types.SpaceView3D.draw_handler_remove(self.handle, "WINDOW")
            self.handle = None


def register():
    add_handlers(HANDLERS)


def unregister():
    remove_handlers(HANDLERS)


CLASSES = ()
