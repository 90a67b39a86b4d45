#!/usr/bin/env bash
# Set everything up, then make the README's pictures of real data (docs/*.png).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
.venv-py313/bin/python tools/pictures.py "$@"
