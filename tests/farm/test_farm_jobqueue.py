"""farm/render_on_dask.py's SLURM and PBS clusters (dask-jobqueue): the job scripts they
would submit. No batch system runs here; nothing is submitted (the cluster is never scaled)."""
import pytest

pytest.importorskip("dask_jobqueue", reason="dask-jobqueue is not installed; run tools/setup.sh")

from farm.render_on_dask import ROOT, batch_cluster, cli_args  # noqa: E402


def job_script(*options):
    opt = cli_args([*options, "--queue", "gpu", "--account", "astro", "--cpus", "6",
                    "--memory", "32GB", "--walltime", "02:30:00", "--", "--out", "/x/f_####.exr"])
    assert opt.script_args == ["--out", "/x/f_####.exr"]
    cluster, jobs = batch_cluster(opt)
    try:
        return cluster.job_script(), jobs
    finally:
        cluster.close()


def worker_line(script):
    [line] = [s for s in script.splitlines() if "distributed.cli.dask_worker" in s]
    return line


@pytest.mark.parametrize("kind", ["--slurm", "--pbs"])
def test_each_job_runs_one_single_threaded_worker_with_the_checkout_importable(kind):
    script, jobs = job_script(kind, "5")
    assert jobs == 5
    assert "--nthreads 1" in worker_line(script)          # one frame at a time per Blender
    assert f'export PYTHONPATH="{ROOT}:$PYTHONPATH"' in script


def test_slurm_job_asks_for_cores_gpu_queue_and_time():
    script, _ = job_script("--slurm", "2")
    for directive in ("#SBATCH -p gpu", "#SBATCH -A astro", "#SBATCH --cpus-per-task=6",
                      "#SBATCH --gres=gpu:1", "#SBATCH -t 02:30:00"):
        assert directive in script.splitlines(), directive
    no_gpu, _ = job_script("--slurm", "2", "--gpus", "0")
    assert "--gres" not in no_gpu


def test_pbs_job_asks_for_cores_gpu_memory_queue_and_time():
    script, _ = job_script("--pbs", "2", "--gpus", "2")
    for directive in ("#PBS -q gpu", "#PBS -A astro", "#PBS -l select=1:ncpus=6:ngpus=2:mem=32GB",
                      "#PBS -l walltime=02:30:00"):
        assert directive in script.splitlines(), directive
