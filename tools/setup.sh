#!/usr/bin/env bash
# Installs what ocirl needs besides the Rust toolchain: PyTorch 2.15.0 (the libtorch that tch 0.27
# links against) from PyPI into the project-local virtual environment `.venv`, and the link
# `.venv/libtorch` that `.cargo/config.toml` points LIBTORCH at.
#
# Idempotent: a second run checks the install and says there is nothing to do. An interrupted run
# leaves no completion marker, so the next run detects it and rebuilds the environment from
# scratch. A wrong torch version in `.venv` is replaced. Nothing is downloaded from anywhere but
# PyPI (pip's configured index).
#
# Usage: tools/setup.sh [--check | --force]   (see --help)
set -euo pipefail

TORCH_VERSION="2.15.0"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# OCIRL_VENV relocates the environment (the tests use it on scratch folders); .cargo/config.toml
# expects the default, $ROOT/.venv.
VENV="${OCIRL_VENV:-$ROOT/.venv}"
MARKER="$VENV/.ocirl-setup-complete"
LINK="$VENV/libtorch"
export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_INPUT=1

say() { printf 'ocirl setup: %s\n' "$*" >&2; }
die() { printf 'ocirl setup: error: %s\n' "$*" >&2; exit 1; }

force=0 check=0
for arg in "$@"; do
  case "$arg" in
    --force) force=1 ;;
    --check) check=1 ;;
    -h|--help)
      cat <<'USAGE'
Usage: tools/setup.sh [--check | --force]
Installs PyTorch 2.15.0 from PyPI into .venv for tch, idempotently.
  --check   only report the state of .venv (exit 0 when complete, 1 otherwise)
  --force   rebuild .venv even if it looks complete
USAGE
      exit 0 ;;
    *) die "unknown argument '$arg' (expected --check, --force or --help)" ;;
  esac
done

# The torch version found in $VENV, read from the wheel's version.py without importing torch
# (which takes seconds); empty when there is none.
found_torch_version() {
  local file
  file=$(ls "$VENV"/lib/python3*/site-packages/torch/version.py 2>/dev/null | head -n 1)
  [ -n "$file" ] && sed -n "s/^__version__ = '\([0-9.]*\).*/\1/p" "$file" | head -n 1
}

# One word for the state of $VENV: complete | missing | incomplete | wrong-version.
# Complete means the marker (written last) names this version, the link resolves to libtorch,
# and the installed wheel agrees.
diagnose() {
  [ -d "$VENV" ] || { echo missing; return; }
  local found
  found=$(found_torch_version)
  if [ -n "$found" ] && [ "$found" != "$TORCH_VERSION" ]; then echo wrong-version; return; fi
  if [ -f "$MARKER" ] && [ "$(cat "$MARKER")" = "torch==$TORCH_VERSION" ] &&
     [ -f "$LINK/lib/libtorch_cpu.so" ] && [ "$found" = "$TORCH_VERSION" ]; then
    echo complete
  else
    echo incomplete
  fi
}

state=$(diagnose)
if [ "$check" = 1 ]; then
  case "$state" in
    complete) say "PyTorch $TORCH_VERSION is installed in $VENV."; exit 0 ;;
    missing) say "$VENV does not exist: run tools/setup.sh."; exit 1 ;;
    incomplete) say "$VENV is incomplete (an interrupted or failed set-up): run tools/setup.sh to redo it."; exit 1 ;;
    wrong-version) say "$VENV holds torch $(found_torch_version), but ocirl needs $TORCH_VERSION: run tools/setup.sh to replace it."; exit 1 ;;
  esac
fi
if [ "$force" = 0 ] && [ "$state" = complete ]; then
  say "PyTorch $TORCH_VERSION is already installed in .venv; nothing to do."
  exit 0
fi

command -v python3 >/dev/null 2>&1 ||
  die "python3 was not found. Install Python 3 with venv and pip (Debian/Ubuntu: apt-get install python3 python3-venv python3-pip), then rerun."
parent=$(dirname "$VENV")
[ -w "$parent" ] ||
  die "$parent is not writable, so $VENV cannot be created there. Clone ocirl somewhere writable (or make it writable) and rerun."

# Serialise concurrent set-ups (two terminals, or a script and CI at once).
# (The braces keep `2>/dev/null` from applying to the rest of the script, as it would on a bare exec.)
{ exec 9>"$VENV.lock"; } 2>/dev/null || die "cannot create $VENV.lock (is $parent writable?)"
if ! command -v flock >/dev/null 2>&1; then
  say "flock is not installed (util-linux): not guarding against a concurrent set-up."
else
  flock -n 9 || { say "another set-up of $VENV is running; waiting for it to finish."; flock 9; }
  state=$(diagnose)
  if [ "$force" = 0 ] && [ "$state" = complete ]; then
    say "PyTorch $TORCH_VERSION was installed by a concurrent set-up; nothing to do."
    exit 0
  fi
fi

if [ "$force" = 1 ] && [ -d "$VENV" ]; then
  say "--force: removing $VENV and installing again."
  rm -rf "$VENV"
else
  case "$state" in
    incomplete)
      say "found an incomplete $VENV (an interrupted or failed set-up): removing it and installing again."
      rm -rf "$VENV" ;;
    wrong-version)
      say "found torch $(found_torch_version) in $VENV, but ocirl needs $TORCH_VERSION: replacing it."
      rm -f "$MARKER" ;;
  esac
fi

if [ ! -x "$VENV/bin/python" ]; then
  say "creating the virtual environment .venv"
  if ! python3 -m venv "$VENV" 2>/tmp/ocirl-venv-$$.log; then
    cat /tmp/ocirl-venv-$$.log >&2; rm -f /tmp/ocirl-venv-$$.log
    rm -rf "$VENV"
    die "python3 -m venv failed. Install the venv module (Debian/Ubuntu: apt-get install python3-venv), then rerun."
  fi
  rm -f /tmp/ocirl-venv-$$.log
fi
"$VENV/bin/python" -m pip --version >/dev/null 2>&1 ||
  die "pip is missing from .venv. Install pip for Python 3 (Debian/Ubuntu: apt-get install python3-pip python3-venv), then rerun."

say "installing torch==$TORCH_VERSION from PyPI into .venv (about 5 GB installed; a minute or two with a warm pip cache)"
if ! "$VENV/bin/python" -m pip install --progress-bar off "torch==$TORCH_VERSION"; then
  die "pip could not install torch==$TORCH_VERSION (its own message is above). Usual causes: PyPI unreachable (network, proxy, PIP_INDEX_URL), less than about 6 GB free disk, or no torch $TORCH_VERSION wheel for $("$VENV/bin/python" -c 'import sys; print("Python %d.%d" % sys.version_info[:2])' 2>/dev/null || echo 'this Python') on this platform. Fix that and rerun; the partial .venv will be redone."
fi

torch_dir="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"] + "/torch")')"
installed="$("$VENV/bin/python" -c 'import torch; print(torch.__version__.split("+")[0])')" ||
  die "torch was installed but does not import; run tools/setup.sh --force."
[ "$installed" = "$TORCH_VERSION" ] ||
  die "pip installed torch $installed, but ocirl needs $TORCH_VERSION; run tools/setup.sh --force."
[ -f "$torch_dir/lib/libtorch_cpu.so" ] ||
  die "the torch wheel has no lib/libtorch_cpu.so under $torch_dir; run tools/setup.sh --force."

ln -sfn "$torch_dir" "$LINK"
# Written last and atomically: its presence means every step above finished.
printf 'torch==%s' "$TORCH_VERSION" >"$MARKER.tmp" && mv "$MARKER.tmp" "$MARKER"
say "PyTorch $TORCH_VERSION installed; LIBTORCH -> $LINK (set in .cargo/config.toml)."
