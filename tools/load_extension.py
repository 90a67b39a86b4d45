"""Import this repository as the extension package ``sph_volume_render`` from any folder name.

Inside Blender the extension lives at bl_ext.<repo>.sph_volume_render and its subpackages
import each other relatively; tests, the demo and scripts outside Blender load the checkout
under the extension's id so those relative imports resolve the same way."""
import importlib.util
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "sph_volume_render"


def load(root=ROOT, name=PACKAGE):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(
        name, Path(root) / "__init__.py", submodule_search_locations=[str(root)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def exit_now(status=0):
    """Leave the process at once, output flushed: the bpy module can hang in its exit-time
    destructors (a C++ static waits on its GPU worker threads), so scripts end here."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
