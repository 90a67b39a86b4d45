#!/usr/bin/env bash
# Set up everything the demo, the tests and the build need; safe to run again (fast then).
#   .venv-py311: CPython 3.11 + bpy 4.5 LTS      .venv-py313: CPython 3.13 + bpy 5.3
#   wheels/:     the wheels the extension bundles (listed in blender_manifest.toml)
set -euo pipefail
cd "$(dirname "$0")/.."

find_python() {   # find_python 3.13 -> a command that runs that CPython
  local v=$1
  if command -v "python$v" >/dev/null && "python$v" -c 1 2>/dev/null; then echo "python$v"; return; fi
  if command -v pyenv >/dev/null; then
    local full; full=$(pyenv versions --bare 2>/dev/null | grep -E "^$v(\.|$)" | tail -1 || true)
    if [ -n "$full" ]; then echo "env PYENV_VERSION=$full python$v"; return; fi
  fi
  echo "no CPython $v found (bpy for that Blender needs it)" >&2; exit 1
}

# headless bpy draws through EGL (Mesa's llvmpipe when there is no GPU)
if ! ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libxkbcommon0 libsm6 libxi6 libxxf86vm1 libxfixes3 libxrender1
  else
    echo "warning: libEGL not found; GPU tests will fail to get a context" >&2
  fi
fi

# Vulkan through lavapipe (Mesa's CPU Vulkan): bpy 5.3 picks Vulkan wherever a Vulkan driver
# is installed, as on users' machines, so the tests run on it too (tools/test.sh)
if ! ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 && [ -z "${SPH_VOLUME_LVP_ICD:-}" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && apt-get install -y -qq mesa-vulkan-drivers
  else
    echo "warning: mesa-vulkan-drivers missing; the Vulkan test run will fail" >&2
  fi
fi

make_env() {   # make_env DIR PYTHON_VERSION REQUIREMENTS
  local dir=$1 py; py=$(find_python "$2")
  [ -x "$dir/bin/python" ] || $py -m venv "$dir"
  "$dir/bin/python" -m pip install -q --disable-pip-version-check -r "$3"
}
make_env .venv-py311 3.11 tools/requirements-py311.txt
make_env .venv-py313 3.13 tools/requirements-py313.txt
.venv-py313/bin/python tools/fetch_wheels.py
echo "setup done: .venv-py311 (bpy 4.5), .venv-py313 (bpy 5.3), wheels/"
