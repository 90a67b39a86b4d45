#!/usr/bin/env bash
# Set everything up, then render the bundled demo dataset to out/demo.exr and out/demo.png.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
.venv-py313/bin/python tools/demo.py "$@"
