#!/usr/bin/env bash
# What A2CfDoC's trust check measures when the Explorer hardly moves: five 60k-step A2CfDoC
# runs from one pre-trained network (training seed 0, town1, the paper's check: beta 300 over
# 10,000-step windows), the Explorer at learning rate 1e-5 or 1e-12 (too small to move its
# weights), both agents sampling (the paper), both driving their mean action, or the Expert
# drawing the Explorer's noise (`doc.common_noise`). Each run's
# checks.csv lands in OUT/NAME; docs/issue13-blocked.md's "What the trust check measures" table is
# R_Explorer - R_Expert from them. 3 min 14 s on 2 cores with the build done (d396a99),
# every checks.csv byte for byte the committed one.
#   tools/results/ablate-rl/twin-checks/run.sh [OUT]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../../../.." && pwd)"
OUT="$(realpath -m "${1:-reproduce-twin-checks}")"
CONFIG="$ROOT/tools/results/ablate-rl/low-lr/config.toml"
cd "$ROOT"
# The demonstrations and seed 0's pre-training of the low-lr ablation (the same stages).
for stage in collect train/pretrain-s0; do
  tools/run.sh reproduce --profile ablate --config "$CONFIG" --out "$OUT" --stage "$stage"
done
run() {
  local name=$1
  shift
  tools/run.sh train --algo a2cfdoc --town town1 --demos "$OUT/demos" --quiet \
    --set seed=0 --set fd.pretrain_updates=20000 --set per.capacity=400000 \
    --set fd.pretrained="$OUT/runs/pretrain-s0" --set env_steps=60000 \
    --set log.eval_episodes=0 "$@" --out "$OUT/$name"
  echo "$name: R_Explorer - R_Expert at each check:" \
    $(awk -F, 'NR > 1 { printf "%d ", $2 - $3 }' "$OUT/$name/checks.csv")
}
run lr1e-5-sampling --set a2c.lr=1e-5
run lr1e-5-mean --set a2c.lr=1e-5 --set a2c.stochastic=false --set doc.expert_stochastic=false
run twins-sampling --set a2c.lr=1e-12
run twins-mean --set a2c.lr=1e-12 --set a2c.stochastic=false --set doc.expert_stochastic=false
run twins-common-noise --set a2c.lr=1e-12 --set doc.common_noise=true
