"""What the benchmarks' printed tables share: the device and interpreter lines, the cells."""
import os
import sys
from pathlib import Path


def interpreter(root):
    """The Python that ran this, relative to the checkout ``root`` when inside it (a venv)."""
    exe = Path(sys.executable).absolute()
    return str(exe.relative_to(root)) if exe.is_relative_to(root) else str(exe)


def cell(v, spec):
    """A table cell: ``v`` formatted, or "-" when there is none."""
    return "-" if v is None else format(v, spec)


def device():
    """The GPU backend and renderer strings, and the CPU count (needs bpy's gpu module)."""
    import gpu
    try:
        backend = gpu.platform.backend_type_get()
    except AttributeError:
        backend = "?"
    return f"{backend}, {gpu.platform.renderer_get()}, {os.cpu_count()} CPU cores"
