#!/usr/bin/env bash
# The check to run on a machine with a real GPU (NVIDIA, AMD, Intel; Linux), in under
# 8 minutes after setup (limits per step add to 480 s): the GPU tests on every backend Blender offers there, the paper-table benchmark
# and the accuracy and footprint benchmarks, into one report (out/gpu_check/report.md).
#
#   bash tools/gpu_check.sh            # needs the package registries once (tools/setup.sh)
#
# Backends: bpy 5.3 on Vulkan (the GPU's own Vulkan driver, which bpy picks by itself) and on
# OpenGL (VK_ICD_FILENAMES pointed at no driver), bpy 4.5 on OpenGL. tests/gpu_shaders/test_backend.py
# checks each run got the backend it was started for and that Vulkan and OpenGL images agree.
# Not run yet: no GPU has been lent to this project's sessions (see docs/backends.md).
set -uo pipefail
cd "$(dirname "$0")/.."
out=out/gpu_check
mkdir -p "$out"
report=$out/report.md
bash tools/setup.sh > "$out/setup.log" 2>&1 || { echo "setup failed: $out/setup.log"; exit 1; }
GPU_TESTS="tests/gpu_shaders/test_backend.py tests/gpu_shaders/test_gpu_render.py tests/gpu_shaders/resample/test_gpu_footprint.py \
  tests/gpu_shaders/test_gpu_compositing.py tests/gpu_shaders/test_gpu_slabs.py tests/gpu_shaders/raycast/test_gpu_iso.py tests/gpu_shaders/test_extremes.py \
  tests/gpu_shaders/test_speed_paths.py tests/gpu_shaders/test_gpu_datasets.py \
  tests/gpu_shaders/resample/test_device_profile.py tests/gpu_shaders/resample/test_point_sprites.py"

{
  echo "# GPU check, $(date -u +%Y-%m-%dT%H:%MZ)"
  echo
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null \
    | sed 's/^/GPU: /' || echo "GPU: (nvidia-smi not found)"
  echo
} > "$report"

run_tests() {   # run_tests ENV BACKEND [VAR=VALUE for env]
  local env=$1 backend=$2; shift 2
  echo "## tests: $env on $backend" >> "$report"
  # shellcheck disable=SC2086
  env "$@" SPH_VOLUME_EXPECT_BACKEND="$backend" timeout 90 \
    "$env/bin/python" -m pytest $GPU_TESTS -q -p no:cacheprovider 2>&1 | tail -5 >> "$report"
  echo >> "$report"
}
# Vulkan: the GPU's own driver, found by the loader's default search
run_tests .venv-py313 VULKAN -u VK_ICD_FILENAMES
run_tests .venv-py313 OPENGL VK_ICD_FILENAMES=/nonexistent
run_tests .venv-py311 OPENGL VK_ICD_FILENAMES=/nonexistent

bench() {   # bench TITLE LIMIT_S COMMAND...
  local title=$1 limit=$2; shift 2
  { echo "## $title"; echo; } >> "$report"
  timeout "$limit" "$@" 2>&1 | grep -E '^\|' >> "$report"
  echo >> "$report"
}
bench "paper table (--full), Vulkan" 45 .venv-py313/bin/python benchmarks/bench_paper_table.py --full --repeat 1 --no-write
bench "footprint cost, Vulkan" 30 .venv-py313/bin/python benchmarks/bench_footprint.py --repeat 2
# issue 14's targets (1M clustered at 256^2 against swiftsimio, the dam-break frame): plain text
{ echo "## speed (bench_speed.py), Vulkan"; echo; timeout 60 .venv-py313/bin/python \
    benchmarks/bench_speed.py 2>&1 | tail -60 | sed 's/^/    /'; echo; } >> "$report"
# the hardware profile (this GPU's default) against the software profile's pixel-mass blocks
bench "device profiles, Vulkan" 30 .venv-py313/bin/python benchmarks/bench_device_profile.py --quick --repeat 2
bench "accuracy against the continuous reference" 45 .venv-py313/bin/python benchmarks/bench_quality.py
echo "report: $report"
