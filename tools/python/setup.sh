#!/usr/bin/env bash
# Installs the Python package `ocirl` into the project's .venv: its pinned Python dependencies
# (requirements.txt + constraints.txt: maturin, pytest, Gymnasium, Stable-Baselines3, Ray RLlib,
# from PyPI), then the package itself built from this checkout by maturin (editable: the Python
# sources are used in place, the native module is rebuilt by each run, incrementally).
#
# Idempotent: the dependencies are installed again only when the pins change. Needs the .venv
# of tools/setup.sh (run first by tools/test.sh).
#
# Usage: tools/python/setup.sh [--release]   (--release: an optimised build of every crate, for
#        benchmarks; the default dev build shares the test command's build and optimises the
#        simulator already)
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
VENV="$ROOT/.venv"
MARKER="$VENV/.ocirl-python-deps"
export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_INPUT=1
say() { printf 'ocirl python setup: %s\n' "$*" >&2; }
die() { printf 'ocirl python setup: error: %s\n' "$*" >&2; exit 1; }

profile=()
case "${1:-}" in
  "") ;;
  --release) profile=(--release) ;;
  -h|--help) sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
  *) die "unknown argument '$1' (expected --release or --help)" ;;
esac

[ -x "$VENV/bin/python" ] || die "$VENV does not exist: run tools/setup.sh first"
pins=$(cat "$HERE/requirements.txt" "$HERE/constraints.txt" | sha256sum | cut -d' ' -f1)
if [ -f "$MARKER" ] && [ "$(cat "$MARKER")" = "$pins" ]; then
  say "Python dependencies are installed (pins unchanged)."
else
  say "installing the pinned Python dependencies from PyPI (maturin, pytest, Gymnasium, SB3, Ray RLlib)"
  rm -f "$MARKER"
  "$VENV/bin/python" -m pip install --progress-bar off -q \
    -r "$HERE/requirements.txt" -c "$HERE/constraints.txt" ||
    die "pip could not install the Python dependencies (its message is above)"
  printf '%s' "$pins" >"$MARKER.tmp" && mv "$MARKER.tmp" "$MARKER"
fi

say "building the native module and installing the package (maturin develop ${profile[*]:-})"
cd "$HERE"
VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH" "$VENV/bin/maturin" develop --quiet "${profile[@]}" ||
  die "maturin could not build the package (its message is above)"
"$VENV/bin/python" -c "import ocirl; print('ocirl python setup: ocirl', ocirl.__version__, 'imports')" >&2
