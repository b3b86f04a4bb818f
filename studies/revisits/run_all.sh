#!/usr/bin/env bash
# Issue 42's revisits (docs/notebook.md, "Pre-registration of the revisits") and issue 43's L2-init
# arm over the sequence ("L2-init, another arm"), one sweep each, in this order. Run it from a
# checkout of the commit that closes issue 41, in the background; given again, each sweep skips
# its finished runs and resumes the others from their checkpoints. A sweep copied back from its
# committed snapshot (`cp -r results/X sweeps/X`) keeps its finished runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
SEQ=(--config configs/minatar_sequence.yaml --orders latin --no-progress)
REV=(--set num_visits=3 --design configs/designs/minatar_revisits.yaml)
SEEDS=0,1,2,3,4,5,6,7
sweep() {
  echo "[$(date +%T)] $1: start"
  nice -n 5 bin/sweep "${SEQ[@]}" "${@:2}" --sweep-dir "sweeps/$1"
  echo "[$(date +%T)] $1: done"
}
# from-scratch A2C, one visit: the revisits' reference, and the check of results/sequence's digits
sweep revisits_a2c --methods a2c --seeds "$SEEDS"
sweep sequence_l2 --methods l2-init --seeds "$SEEDS"
sweep revisits "${REV[@]}" --methods finetune,online-ewc,progress-compress,tapd-v1 --seeds "$SEEDS" \
  --set online-ewc:ewc_lambda=60 --set online-ewc:ewc_start=150000
# the reference arm, if the budget leaves time
sweep revisits_prognets "${REV[@]}" --methods progressive-nets --seeds 0,1,2,3
