#!/usr/bin/env bash
# Steps per second of ocirl through its Python API beside CarRacing-v3 and highway-fast-v0 in the
# same run (`python -m ocirl.bench`), after installing the comparison envs (pinned, from PyPI)
# and the package (tools/python/setup.sh) into .venv.
#
# Usage: tools/bench/python-bench.sh [--release] [ocirl.bench arguments, e.g. --seconds 10 --json out.json]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
release=()
if [ "${1:-}" = "--release" ]; then release=(--release); shift; fi
tools/setup.sh
tools/python/setup.sh "${release[@]}"
PIP_DISABLE_PIP_VERSION_CHECK=1 .venv/bin/python -m pip install -q --progress-bar off \
  -r tools/bench/requirements-python-bench.txt
exec .venv/bin/python -m ocirl.bench "$@"
