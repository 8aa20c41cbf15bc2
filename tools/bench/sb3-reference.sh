#!/usr/bin/env bash
# ocirl's A2C against Stable-Baselines3's A2C on the same network, batch and thread count, in
# one run on this machine (see tools/bench/sb3_a2c.py for what SB3 runs):
#   tools/bench/sb3-reference.sh [--steps N] [--set KEY=VALUE ...]
# Installs the pinned SB3 (requirements-sb3.txt) into the project venv on first use.
# --set overrides apply to ocirl's config; a2c.num_envs and a2c.n_steps are passed on to SB3.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
tools/setup.sh >/dev/null
PY=.venv/bin/python
if ! "$PY" -c "import stable_baselines3" 2>/dev/null; then
  echo "installing Stable-Baselines3 (pinned) into .venv ..." >&2
  "$PY" -m pip install --quiet -r tools/bench/requirements-sb3.txt
fi
STEPS=40000
SETS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --steps) STEPS="$2"; shift 2 ;;
    --set) SETS+=(--set "$2"); shift 2 ;;
    *) echo "unknown argument: $1 (see the header of $0)" >&2; exit 2 ;;
  esac
done
cargo build --locked -q -p ocirl-tools --bin ocirl
OURS=$(target/debug/ocirl bench train --algo a2c --steps "$STEPS" --json "${SETS[@]}")
"$PY" - "$OURS" "$STEPS" <<'PYEOF'
import json, subprocess, sys
ours = json.loads(sys.argv[1])
a2c = ours["learners"][0]
cfg = ours["config"]
theirs = json.loads(subprocess.check_output([
    sys.executable, "tools/bench/sb3_a2c.py", "--steps", sys.argv[2],
    "--num-envs", str(cfg["num_envs"]), "--n-steps", str(cfg["n_steps"]),
    "--obs-dim", str(cfg["obs_dim"]), "--threads", str(ours["matmul"]["threads"]),
    "--width", str(cfg["width"]),
]))
ratio = a2c["env_steps_per_s"] / theirs["env_steps_per_s"]
print(f"A2C, {cfg['num_envs']} envs x {cfg['n_steps']} steps, MLP {cfg['width']}, "
      f"{theirs['threads']} torch thread(s):")
print(f"  ocirl (town1, the simulator included) {a2c['env_steps_per_s']:>9.0f} env steps/s")
print(f"  SB3 {theirs['sb3_version']} (an env that costs nothing)  {theirs['env_steps_per_s']:>9.0f} env steps/s")
print(f"  ratio {ratio:.2f}x")
print(json.dumps({"ocirl_env_steps_per_s": a2c["env_steps_per_s"],
                  "sb3_env_steps_per_s": theirs["env_steps_per_s"], "ratio": ratio}))
PYEOF
