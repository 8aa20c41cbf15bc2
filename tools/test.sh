#!/usr/bin/env bash
# The whole test suite, as CI runs it (.ci/run calls this script): set-up, formatting, lints,
# the API docs (rustdoc warnings denied: a broken intra-doc link fails), every test of the
# workspace (unit, integration, doc tests), then the Python package built into .venv and its
# tests (pytest: Gymnasium's checker, the Rust VecEnv bit for bit, SB3, RLlib).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
step() { printf '\n==> %s\n' "$*" >&2; }
SECONDS=0
step "set-up"
tools/setup.sh
step "cargo fmt --all --check"
cargo fmt --all --check
step "cargo clippy --workspace --all-targets --locked -- -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings
step "cargo doc --workspace --no-deps --lib --locked (warnings denied)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --lib --locked
step "cargo test --workspace --locked"
cargo test --workspace --locked
step "python package (tools/python/setup.sh)"
tools/python/setup.sh
step "pytest tools/python/tests"
.venv/bin/python -m pytest tools/python/tests -q -p no:cacheprovider
step "all checks passed in ${SECONDS}s"
