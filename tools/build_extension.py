"""Build the installable extension zip: fetch the wheels, validate the manifest, build.

Uses Blender's own extension tool, which the bpy wheel carries
(bpy/<version>/scripts/addons_core/bl_pkg/cli/blender_ext.py)."""
import importlib.util
import subprocess
import sys
from pathlib import Path

import fetch_wheels

ROOT = Path(__file__).resolve().parents[1]


def blender_ext_tool():
    spec = importlib.util.find_spec("bpy")
    if spec is None:
        raise SystemExit("bpy is not installed in this Python: run tools/setup.sh")
    found = sorted(Path(spec.submodule_search_locations[0]).glob(
        "*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise SystemExit("this bpy has no blender_ext.py")
    return found[-1]


def run_tool(*args):
    out = subprocess.run([sys.executable, str(blender_ext_tool()), *args],
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"blender_ext {args[0]} failed:\n{out.stdout}{out.stderr}")
    return out


def validate(source=ROOT):
    return run_tool("validate", str(source))


def build(output_dir=ROOT / "dist", source=ROOT):
    fetch_wheels.main()
    validate(source)
    Path(output_dir).mkdir(parents=True, exist_ok=True)
    out = run_tool("build", "--source-dir", str(source), "--output-dir", str(output_dir))
    zips = sorted(Path(output_dir).glob("*.zip"), key=lambda p: p.stat().st_mtime)
    if not zips:
        raise SystemExit("build made no zip:\n" + out.stdout + out.stderr)
    return zips[-1]


if __name__ == "__main__":
    print(f"built {build()}")
