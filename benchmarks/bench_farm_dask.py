"""Frames per minute of a series rendered on Dask workers (farm/dask_frames.py), 1 and 2 workers.

    .venv-py311/bin/python benchmarks/bench_farm_dask.py [--frames 16] [--size 160 120]

Writes a synthetic series (clustered clouds, one per step), renders it once in one process
with tools/example_render_script.py (the baseline without Dask), then on a LocalCluster of
1 and of 2 worker processes, each worker with its own headless Blender. Every run starts
from an empty output folder and includes the cluster's and the Blenders' start-up, as a
real job does. All runs' frames are compared byte for byte with the baseline's.

On a machine without a GPU every Blender draws through llvmpipe, which already spreads one
frame over all cores (LP_NUM_THREADS); two workers then share the cores rather than adding
any. The "2 workers, 1 llvmpipe thread each" row shows that split. The load average
printed is the machine's, other processes included.
"""
import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from farm.dask_frames import FrameJob, render_frames  # noqa: E402
from sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume.io.npz import write_npz  # noqa: E402


def write_series(folder, steps, particles):
    for i in range(steps):
        write_npz(folder / f"snap_{i:04d}.npz", clustered_cloud(n=particles, seed=100 + i))


def frames_of(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.exr"))}


def one_process(args, out):
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "example_render_script.py"),
                           *args, "--out", str(out / "f_####.exr")],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(done.stderr[-3000:])
    return time.perf_counter() - t0


def on_dask(args, out, workers, env):
    from dask.distributed import Client, LocalCluster
    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None, env=env) as cluster, Client(cluster) as client:
        report = render_frames(client, FrameJob([*args, "--out", str(out / "f_####.exr")]))
    seconds = time.perf_counter() - t0
    pids = {r["worker_pid"] for r in report["results"]}
    return seconds, len(report["rendered"]), len(pids)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--frames", type=int, default=16, help="frames in the series")
    ap.add_argument("--particles", type=int, default=20_000, help="per step")
    ap.add_argument("--size", type=int, nargs=2, default=(160, 120))
    ap.add_argument("--repeat", type=int, default=2, help="rounds of all runs")
    opt = ap.parse_args()

    work = Path(tempfile.mkdtemp(prefix="bench_farm_"))
    try:
        write_series(work, opt.steps, opt.particles)
        per_step = opt.frames / opt.steps
        args = ["--data", str(work / "snap_0000.npz"), "--series", "--frames-per-step",
                str(per_step), "--frames", "1", str(opt.frames), "--resolution",
                *map(str, opt.size)]
        print(f"{opt.steps} steps x {opt.particles} particles, {opt.frames} frames at "
              f"{opt.size[0]}x{opt.size[1]}; {os.cpu_count()} CPUs; times include start-up\n")
        base = work / "one_process"
        one_process(args, base)
        reference = frames_of(base)
        assert len(reference) == opt.frames, len(reference)
        runs = [("one process, no Dask", None, {}), ("1 worker", 1, {}), ("2 workers", 2, {}),
                ("2 workers, 1 llvmpipe thread each", 2, {"LP_NUM_THREADS": "1"})]
        times = {label: [] for label, _, _ in runs}
        loads, same, used = [], {}, {}
        # rounds of every configuration in turn, so a burst of load from other processes
        # falls on all of them; the best of the rounds is the least disturbed
        for _ in range(opt.repeat):
            for label, workers, env in runs:
                out = work / "run"
                shutil.rmtree(out, ignore_errors=True)
                loads.append(os.getloadavg()[0])
                if workers is None:
                    times[label].append(one_process(args, out))
                    used[label] = 1
                else:
                    seconds, rendered, used[label] = on_dask(args, out, workers, env)
                    assert rendered == opt.frames, rendered
                    times[label].append(seconds)
                same[label] = same.get(label, True) and frames_of(out) == reference
        print(f"{opt.repeat} rounds; load average before the runs: {min(loads):.1f} to "
              f"{max(loads):.1f}\n")
        one = min(times["1 worker"])
        print("| run | workers that rendered | best wall s | all wall s | frames / min (best) "
              "| vs 1 worker | bytes = one process |")
        print("|---|---:|---:|---|---:|---:|---|")
        for label, _, _ in runs:
            best = min(times[label])
            print(f"| {label} | {used[label]} | {best:.1f} | "
                  f"{', '.join(f'{t:.1f}' for t in times[label])} | {60 * opt.frames / best:.1f} "
                  f"| {one / best:.2f}x | {'yes' if same[label] else 'NO'} |")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
