#!/usr/bin/env bash
# Runs the ocirl program after making sure its set-up is done:
#   tools/run.sh reproduce        the paper's study (see README)
#   tools/run.sh ARGS...          any `ocirl` subcommand
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
tools/setup.sh
# The dev profile, not --release: it is the build tools/test.sh makes (dependencies and the
# simulator crates fully optimised, see Cargo.toml), so a fresh machine compiles the tree
# once for both commands instead of twice (a clean release build is ~15 min on 2 cores).
exec cargo run --locked -p ocirl-tools --bin ocirl -- "$@"
