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
# Usage: tools/setup.sh [--force]     (--force rebuilds .venv even if it looks complete)
set -euo pipefail

TORCH_VERSION="2.15.0"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
MARKER="$VENV/.ocirl-setup-complete"
LINK="$VENV/libtorch"
export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_INPUT=1

say() { printf 'ocirl setup: %s\n' "$*" >&2; }
die() { printf 'ocirl setup: error: %s\n' "$*" >&2; exit 1; }

force=0
for arg in "$@"; do
  case "$arg" in
    --force) force=1 ;;
    -h|--help) sed -n '2,13p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) die "unknown argument '$arg' (expected --force or --help)" ;;
  esac
done

# The install is complete when the marker names this torch version and the link resolves to a
# libtorch whose version file agrees. Reading version.py avoids importing torch (seconds).
install_is_complete() {
  [ -f "$MARKER" ] && [ "$(cat "$MARKER")" = "torch==$TORCH_VERSION" ] || return 1
  [ -f "$LINK/lib/libtorch_cpu.so" ] || return 1
  grep -q "^__version__ = '$TORCH_VERSION" "$LINK/version.py" 2>/dev/null
}

if [ "$force" = 0 ] && install_is_complete; then
  say "PyTorch $TORCH_VERSION is already installed in .venv; nothing to do."
  exit 0
fi

command -v python3 >/dev/null 2>&1 ||
  die "python3 was not found. Install Python 3 with venv and pip (Debian/Ubuntu: apt-get install python3 python3-venv python3-pip), then rerun."
[ -w "$ROOT" ] ||
  die "the checkout $ROOT is not writable, so .venv cannot be created there. Clone ocirl somewhere writable (or make it writable) and rerun."

# Serialise concurrent set-ups (two terminals, or cargo and a script at once).
exec 9>"$ROOT/.venv.lock" 2>/dev/null || die "cannot create $ROOT/.venv.lock (is the checkout writable?)"
if command -v flock >/dev/null 2>&1; then
  flock 9
  if [ "$force" = 0 ] && install_is_complete; then
    say "PyTorch $TORCH_VERSION was installed by a concurrent set-up; nothing to do."
    exit 0
  fi
fi

if [ -d "$VENV" ]; then
  if [ "$force" = 1 ]; then
    say "--force: removing .venv and installing again."
    rm -rf "$VENV"
  elif [ ! -f "$MARKER" ]; then
    say "found an incomplete .venv (an interrupted or failed set-up): removing it and installing again."
    rm -rf "$VENV"
  else
    say "found $(cat "$MARKER") in .venv, but ocirl needs torch==$TORCH_VERSION: replacing it."
    rm -f "$MARKER"
  fi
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
  die "pip could not install torch==$TORCH_VERSION. Check that PyPI is reachable (network, proxy, PIP_INDEX_URL) and that there is about 6 GB free disk, then rerun; the partial .venv will be redone."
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
