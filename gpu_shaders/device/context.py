"""Make sure Blender's gpu module has a context, also under `blender -b` and the bpy module.

In background mode every gpu call raises SystemError until something has created a GPU
context. Blender 5.3 has gpu.init() for that; before it, one tiny Workbench render of a
throw-away scene does, and the context then stays for the rest of the process (see the
shared notes, "Getting a GPU context").
"""
import bpy
import gpu

from ...sph_volume.io.series import background_reads_paused


def gpu_available():
    """Whether a GPU context is active now (a 1x1 texture can be made)."""
    try:
        gpu.platform.renderer_get()
        gpu.types.GPUTexture((1, 1), format="RGBA8")
        return True
    except (SystemError, RuntimeError):   # background mode / no context active right now
        return False


def ensure_gpu_context():
    """Make a GPU context active if none is (gpu.init, or a throw-away Workbench render)."""
    # asked every time, not remembered: a render engine's context is active only inside its
    # render(), so a process whose first GPU work ran there has none afterwards
    if gpu_available():
        return
    if hasattr(gpu, "init"):  # Blender 5.3+: an explicit initialiser for background use
        try:
            gpu.init()
        except SystemError:
            pass
        if gpu_available():
            return
    scene = bpy.data.scenes.new("sph_volume_gpu_init")
    cam_data = bpy.data.cameras.new("sph_volume_gpu_init")
    cam = bpy.data.objects.new("sph_volume_gpu_init", cam_data)
    try:
        scene.collection.objects.link(cam)
        scene.camera = cam
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.resolution_x = scene.render.resolution_y = 4
        scene.render.resolution_percentage = 100
        # (with no series prefetch running Python beside it: that crashed Blender 4.5)
        with bpy.context.temp_override(scene=scene), background_reads_paused():
            bpy.ops.render.render(write_still=False, scene=scene.name)
    finally:
        bpy.data.objects.remove(cam)
        bpy.data.cameras.remove(cam_data)
        bpy.data.scenes.remove(scene)
    if not gpu_available():
        raise RuntimeError("could not create a GPU context for the gpu module")
