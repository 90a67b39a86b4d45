"""The Flamenco job type (farm/flamenco/sph_volume_render.js), compiled under Node.

Flamenco itself does not run here, so its job compiler runs under Node with a stand-in for
the Manager's `author` API (tests/farm/flamenco_mock.js): these tests check what the script
makes of a frame range and a chunk size (the tasks, their names and command lines) and that
the command lines are ones tools/example_render_script.py accepts. Whether a live Manager
and Worker run them is not tested."""
import json
import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
JOB_TYPE_FILE = ROOT / "farm" / "flamenco" / "sph_volume_render.js"
MOCK = ROOT / "tests" / "farm" / "flamenco_mock.js"
NODE = shutil.which("node")

if NODE is None:
    if os.environ.get("CI"):
        pytest.fail("node is not installed on this CI machine; the Flamenco job type "
                    "tests need it", pytrace=False)
    pytest.skip("node is not installed: the Flamenco job type is not compiled",
                allow_module_level=True)

BASE = {"render_output_root": "/farm/out/", "render_script": "/farm/sph/render.py",
        "blendfile": "/farm/shots/scene.blend"}


def compile_job(name="SPH job", **settings):
    job = {"name": name, "settings": {**BASE, **settings}}
    out = subprocess.run([NODE, str(MOCK), str(JOB_TYPE_FILE), json.dumps(job)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def chunks_of(compiled):
    """[(start, end)] of every task, read back from its command line."""
    result = []
    for task in compiled["tasks"]:
        args = task["commands"][0]["parameters"]["args"]
        i = args.index("--frames")
        result.append((int(args[i + 1]), int(args[i + 2])))
    return result


def test_job_type_declares_the_settings_the_add_on_shows():
    job_type = compile_job(frames="1")["job_type"]
    assert job_type["label"] == "SPH Volume Render"
    keys = [s["key"] for s in job_type["settings"]]
    assert len(keys) == len(set(keys))
    assert {"frames", "chunk_size", "render_output_root", "render_script", "blendfile"} <= set(keys)
    for s in job_type["settings"]:
        assert s["type"] in {"string", "int32", "float", "bool"}, s
    frames = next(s for s in job_type["settings"] if s["key"] == "frames")
    assert frames["required"] and "C.scene.frame_start" in frames["eval"]


def test_a_range_becomes_chunks_with_blender_render_commands():
    out = compile_job(name="shot 12/a", frames="1-10", chunk_size=4)
    assert [t["name"] for t in out["tasks"]] == ["render-1-4", "render-5-8", "render-9-10"]
    pattern = "/farm/out/shot_12_a/frame_####.exr"
    assert out["settings"]["render_output_path"] == pattern
    for task, (start, end) in zip(out["tasks"], [(1, 4), (5, 8), (9, 10)]):
        assert task["type"] == "blender" and task["dependencies"] == []
        [command] = task["commands"]
        assert command["name"] == "blender-render"
        assert command["parameters"] == {
            "exe": "{blender}", "exeArgs": "{blenderArgs}", "argsBefore": [],
            "blendfile": "/farm/shots/scene.blend",
            "args": ["--python-exit-code", "1", "--python", "/farm/sph/render.py", "--",
                     "--frames", str(start), str(end), "--out", pattern]}


def test_chunks_never_span_a_gap_and_take_each_frame_once():
    out = compile_job(frames="47-49, 3, 5-10, 6", chunk_size=3)
    assert chunks_of(out) == [(3, 3), (5, 7), (8, 10), (47, 49)]
    assert [t["name"] for t in out["tasks"]] == ["render-3", "render-5-7", "render-8-10",
                                                 "render-47-49"]


@pytest.mark.parametrize("seed", range(3))
def test_chunks_cover_exactly_the_frames_asked_for(seed):
    rng = random.Random(seed)
    parts, wanted = [], set()
    for _ in range(rng.randint(1, 5)):
        a = rng.randint(-5, 60)
        b = a + rng.randint(0, 12)
        parts.append(f"{a}-{b}" if b > a or rng.random() < 0.5 else f"{a}")
        wanted.update(range(a, b + 1))
    size = rng.randint(1, 6)
    chunks = chunks_of(compile_job(frames=", ".join(parts), chunk_size=size))
    covered = [f for a, b in chunks for f in range(a, b + 1)]
    assert covered == sorted(wanted)                 # each once, in order
    assert all(1 <= b - a + 1 <= size for a, b in chunks)
    # a chunk ends early only at a gap or at the last frame
    for (a, b), (c, _) in zip(chunks, chunks[1:]):
        assert b - a + 1 == size or c > b + 1


def test_default_chunk_size_comes_from_the_job_type():
    assert chunks_of(compile_job(frames="1-20")) == [(1, 8), (9, 16), (17, 20)]


def test_command_line_is_one_the_render_script_accepts(monkeypatch):
    """Blender hands the script everything after '--'; parse it with the script's own parser."""
    import example_render_script
    out = compile_job(frames="5-6", chunk_size=2, data="/data/snap_0000.h5", series=True,
                      field="temperature", overwrite=True)
    params = out["tasks"][0]["commands"][0]["parameters"]
    argv = ["blender", "-b", params["blendfile"], *params["args"]]
    monkeypatch.setattr(sys, "argv", argv)
    args = example_render_script.script_args()
    assert args.frames == [5, 6]
    assert args.out == "/farm/out/SPH_job/frame_####.exr"
    assert (args.data, args.series, args.field, args.overwrite) == \
        ("/data/snap_0000.h5", True, "temperature", True)
    # without data, the dataset in the blend file is rendered: no --data / --series
    plain = compile_job(frames="1")["tasks"][0]["commands"][0]["parameters"]["args"]
    assert "--data" not in plain and "--series" not in plain and "--overwrite" not in plain


@pytest.mark.parametrize("settings, message", [
    ({"frames": "1-x"}, "cannot read frame range"),
    ({"frames": "9-3"}, "ends before it starts"),
    ({"frames": "1-3", "chunk_size": 0}, "chunk_size"),
])
def test_bad_settings_are_refused(settings, message):
    assert message in compile_job(**settings).get("error", "")
