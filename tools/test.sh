#!/usr/bin/env bash
# The whole test suite once, and the GPU and Blender tests on every GPU backend each end of the supported range uses:
#   bpy 4.5 (Python 3.11) on OpenGL; bpy 5.3 (Python 3.13) on Vulkan and on OpenGL.
# The backend is chosen through the Vulkan loader: pointing it at lavapipe's driver file
# gives Vulkan (bpy 5.3 prefers it), pointing it at no driver makes bpy fall back to OpenGL.
# SPH_VOLUME_EXPECT_BACKEND makes tests/gpu_shaders/test_backend.py check that the run got that backend.
set -uo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh || exit 1
lvp_icd=${SPH_VOLUME_LVP_ICD:-$(ls /usr/share/vulkan/icd.d/lvp_icd*.json 2>/dev/null | head -1)}
status=0
# the float64 references, computed by the first run, read back by the other two
# (tests/reference_cache.py)
export SPH_VOLUME_REFERENCE_CACHE=$(mktemp -d "${TMPDIR:-/tmp}/sph_volume_refs.XXXXXX")
trap 'rm -rf "$SPH_VOLUME_REFERENCE_CACHE"' EXIT
echo "=== ruff (pyproject.toml) ==="
.venv-py313/bin/ruff check . || status=1
run() {   # run ENV BACKEND ICD [pytest args]
  local env=$1 backend=$2 icd=$3; shift 3
  echo "=== tests with $env ($("$env/bin/python" -c 'import sys; print(sys.version.split()[0])')) on $backend ==="
  # faulthandler: a hung GPU call prints its stack instead of eating the CI time
  VK_ICD_FILENAMES=$icd SPH_VOLUME_EXPECT_BACKEND=$backend SPH_VOLUME_LVP_ICD=$lvp_icd \
    "$env/bin/python" -m pytest tests -q -o faulthandler_timeout=600 -p no:cacheprovider "$@" \
    || status=1
}
# Every test once (bpy 4.5 on OpenGL); then the tests that touch the GPU or bpy (marked gpu
# by tests/conftest.py) on the other two backends.
run .venv-py311 OPENGL /nonexistent "$@"
run .venv-py313 VULKAN "${lvp_icd:-/lavapipe-not-installed}" -m gpu "$@"
run .venv-py313 OPENGL /nonexistent -m gpu "$@"
exit $status
