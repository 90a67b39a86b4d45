#!/usr/bin/env bash
# The whole test suite, on both ends of the supported range: bpy 4.5 (Python 3.11), bpy 5.3 (3.13).
set -uo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh || exit 1
status=0
for env in .venv-py311 .venv-py313; do
  echo "=== tests with $env ($("$env/bin/python" -c 'import sys; print(sys.version.split()[0])')) ==="
  # faulthandler: a hung GPU call prints its stack instead of eating the CI time
  "$env/bin/python" -m pytest tests -q -o faulthandler_timeout=600 -p no:cacheprovider "$@" || status=1
done
exit $status
