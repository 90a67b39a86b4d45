"""Frame change: every series dataset loads the step mapped to the new frame and shows it
(step number, particle count; a missing step becomes a message on the object, not an error)."""
import bpy
from bpy.app.handlers import persistent

from ..sph_volume.errors import SPHVolumeError
from .datasets import dataset_objects, file_particles, open_series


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


def register():
    if on_frame_change not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(on_frame_change)


def unregister():
    while on_frame_change in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.remove(on_frame_change)


CLASSES = ()
