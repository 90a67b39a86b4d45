"""Render SPH frames on a Dask cluster: local worker processes, a running scheduler, or
SLURM / PBS jobs through dask-jobqueue. Arguments after "--" are those of
tools/example_render_script.py.

    # two worker processes on this machine
    python farm/render_on_dask.py --local 2 -- \\
        --data /data/snap_0000.h5 --series --resolution 960 540 --out /data/frames/f_####.exr

    # 16 SLURM jobs, one GPU each (the same for --pbs)
    python farm/render_on_dask.py --slurm 16 --queue gpu --walltime 02:00:00 -- ...

    # workers started by hand: dask worker tcp://host:8786 --nthreads 1
    python farm/render_on_dask.py --scheduler tcp://host:8786 -- ...

    # bake each step to OpenVDB instead (the render script's --bake; a fixed voxel size)
    python farm/render_on_dask.py --local 2 -- \\
        --data /data/snap_0000.h5 --series --bake /data/vdb/fluid.vdb --voxel-size 0.01

Re-run the same command after an interruption: only missing frames (or steps' .vdb files)
are made. This repository and the Python that runs this (a venv with bpy, dask and
distributed) must be at the same paths on the compute nodes (shared storage).
"""
import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from farm.dask_frames import FrameJob, render_frames  # noqa: E402


def cli_args(argv):
    split = argv.index("--") if "--" in argv else len(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--local", type=int, metavar="N", help="N worker processes here")
    where.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler")
    where.add_argument("--slurm", type=int, metavar="N", help="N SLURM jobs, one worker each")
    where.add_argument("--pbs", type=int, metavar="N", help="N PBS jobs, one worker each")
    ap.add_argument("--queue", help="SLURM partition / PBS queue")
    ap.add_argument("--account", help="SLURM account / PBS project")
    ap.add_argument("--walltime", default="01:00:00")
    ap.add_argument("--cpus", type=int, default=4, help="CPU cores per job (reading, LOD)")
    ap.add_argument("--memory", default="16GB", help="memory per job")
    ap.add_argument("--gpus", type=int, default=1, help="GPUs per job (0: none, llvmpipe)")
    ap.add_argument("--blender", help="run frames in this Blender binary (extension "
                                      "installed) instead of this Python's bpy module")
    ap.add_argument("--blendfile", help="blend file the Blender binary opens first")
    ap.add_argument("--overwrite", action="store_true", help="render every frame again")
    opt = ap.parse_args(argv[:split])
    opt.script_args = argv[split + 1:]
    return opt


def batch_cluster(opt):
    """A dask-jobqueue cluster whose jobs each run one single-threaded worker (Blender
    renders one frame at a time) on ``--cpus`` cores and ``--gpus`` GPUs, with this
    checkout importable."""
    import dask_jobqueue
    common = dict(cores=1, processes=1, memory=opt.memory, walltime=opt.walltime,
                  queue=opt.queue, account=opt.account, python=sys.executable,
                  job_script_prologue=[f'export PYTHONPATH="{ROOT}:$PYTHONPATH"'])
    if opt.slurm:
        gres = [f"--gres=gpu:{opt.gpus}"] if opt.gpus else []
        return dask_jobqueue.SLURMCluster(job_cpu=opt.cpus, job_extra_directives=gres,
                                          **common), opt.slurm
    gpus = f":ngpus={opt.gpus}" if opt.gpus else ""
    return dask_jobqueue.PBSCluster(
        resource_spec=f"select=1:ncpus={opt.cpus}{gpus}:mem={opt.memory}", **common), opt.pbs


def client_for(opt):
    from dask.distributed import Client, LocalCluster
    if opt.scheduler:
        return Client(opt.scheduler)
    if opt.local:
        return Client(LocalCluster(n_workers=opt.local, threads_per_worker=1))
    cluster, jobs = batch_cluster(opt)
    cluster.scale(jobs=jobs)
    return Client(cluster)


def main(argv=None):
    opt = cli_args(sys.argv[1:] if argv is None else argv)
    job = FrameJob(opt.script_args, blender=opt.blender, blendfile=opt.blendfile)
    try:            # bad arguments: say so before any cluster or Blender starts
        job.frames()
    except ValueError as exc:
        sys.exit(f"render_on_dask.py: {exc}")
    with client_for(opt) as client:
        report = render_frames(client, job, overwrite=opt.overwrite,
                               on_frame=lambda r: print(f"frame {r['frame']}: {r['file']} "
                                                        f"({r['seconds']:.2f} s)", flush=True))
    done = "baked" if job.parsed().bake else "rendered"
    print(f"{len(report['rendered'])} {done}, {len(report['existing'])} already there, "
          f"{len(report['found'])} found written, {report['seconds']:.1f} s")


if __name__ == "__main__":
    main()
