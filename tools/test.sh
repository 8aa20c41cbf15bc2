#!/usr/bin/env bash
# The whole test suite, as CI runs it (.ci/run calls this script): set-up, formatting, lints,
# then every test of the workspace (unit, integration, doc tests).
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
step "cargo test --workspace --locked"
cargo test --workspace --locked
step "all checks passed in ${SECONDS}s"
