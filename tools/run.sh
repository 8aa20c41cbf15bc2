#!/usr/bin/env bash
# Runs the ocirl program (release build) after making sure its set-up is done:
#   tools/run.sh reproduce        the paper's study (see README)
#   tools/run.sh ARGS...          any `ocirl` subcommand
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
tools/setup.sh
exec cargo run --quiet --release --locked -p ocirl-tools --bin ocirl -- "$@"
