"""The manifest validates with Blender's own tool, and the built zip installs into a clean bpy.

Install and enable run in a fresh Python process with its own empty Blender user folder, the
way a user's first install happens; the extension there is a copy from the zip, not this
checkout, and imports its bundled wheels."""
import os
import subprocess
import sys
import textwrap
import zipfile

import pytest

pytest.importorskip("bpy", reason="headless bpy is not installed; run tools/setup.sh")

import build_extension  # noqa: E402  (tools/ is on sys.path, see conftest)


def test_manifest_validates():
    out = build_extension.validate()
    assert out.returncode == 0


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    return build_extension.build(tmp_path_factory.mktemp("dist"))


def test_zip_bundles_wheels_for_every_platform_and_python(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    wheels = [n for n in names if n.endswith(".whl")]
    for package in ("openexr", "h5py", "pykdtree"):
        for py in ("cp311", "cp313"):
            for platform in (("manylinux", "x86_64"), ("win_amd64",), ("macosx", "arm64"),
                             ("macosx", "x86_64")):
                assert any(w.startswith(f"wheels/{package}-") and py in w
                           and all(t in w for t in platform)
                           for w in wheels), (package, py, platform)
    assert ("blender_manifest.toml" in names
            and "gpu_shaders/glsl/raycast/raycast_frag.glsl" in names)
    assert not any(n.startswith(("tests/", ".venv", "tools/")) for n in names)


INSTALL_SCRIPT = textwrap.dedent("""
    import sys
    import bpy
    import addon_utils
    zip_path, data_path, exr_path = sys.argv[1:4]
    bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                             enable_on_install=True)
    name = "bl_ext.user_default.sph_volume_render"
    assert addon_utils.check(name)[1], "extension not enabled"
    assert "/extensions/user_default/sph_volume_render" in sys.modules[name].__file__
    import glob, os
    site = bpy.utils.user_resource("EXTENSIONS", path=".local")
    unpacked = [os.path.basename(p) for p in glob.glob(site + "/lib/python3*/site-packages/*")]
    assert "h5py" in unpacked and "meshio" in unpacked and "pykdtree" in unpacked, unpacked
    assert any(n.startswith("OpenEXR") for n in unpacked), unpacked
    import OpenEXR, h5py
    for obj in list(bpy.data.objects):   # (factory settings would disable the extension)
        bpy.data.objects.remove(obj)
    assert bpy.ops.sph_volume.import_file(filepath=data_path) == {"FINISHED"}
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    bpy.context.scene.collection.objects.link(cam)
    cam.location = (0.0, -5.0, 0.0)
    cam.rotation_euler = (1.5707963, 0.0, 0.0)
    bpy.context.scene.camera = cam
    bpy.context.scene.render.resolution_x = 24
    bpy.context.scene.render.resolution_y = 16
    assert bpy.ops.sph_volume.render_exr(filepath=exr_path) == {"FINISHED"}
    print("INSTALLED-AND-RENDERED", OpenEXR.__file__, flush=True)
    import os
    os._exit(0)   # bpy may hang in its exit-time destructors (see tests/conftest.py)
""")


def test_built_zip_installs_enables_and_renders_in_a_clean_blender(built_zip, tmp_path):
    from sph_volume.demo import clustered_cloud
    from sph_volume.io.npz import write_npz

    data = tmp_path / "cloud.npz"
    write_npz(data, clustered_cloud(n=300, seed=2))
    script = tmp_path / "install.py"
    script.write_text(INSTALL_SCRIPT)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    env.pop("PYTHONPATH", None)
    out = subprocess.run([sys.executable, str(script), str(built_zip), str(data),
                          str(tmp_path / "x.exr")], env=env, capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert "INSTALLED-AND-RENDERED" in out.stdout, out.stdout[-3000:] + out.stderr[-3000:]
    assert (tmp_path / "x.exr").exists()
