#!/usr/bin/env bash
# Issue 41's held-out diagnosis (docs/notebook.md, "Pre-registration of the held-out diagnosis"):
# P&C over the sequence at seeds 400-403, one sweep an arm, in the registered order. Run it from a
# checkout of the pre-registration's commit, in the background; given again, each sweep skips its
# finished runs and resumes the others from their checkpoints.
set -euo pipefail
cd "$(dirname "$0")/../.."
S=(--config configs/minatar_sequence.yaml --orders latin --methods progress-compress
   --seeds 400,401,402,403 --no-progress)
arm() {
  local name=$1
  shift
  echo "[$(date +%T)] arm $name: start"
  nice -n 5 bin/sweep "${S[@]}" "$@" --sweep-dir "sweeps/kb_$name"
  echo "[$(date +%T)] arm $name: done"
}
arm a
arm b --set ewc_lambda=0
arm c --set fisher_norm=l2 --set ewc_lambda=100 --set ewc_lambda=400 --set ewc_lambda=1600
arm d --set fisher_norm=minmax --set ewc_lambda=3 --set ewc_lambda=12 --set ewc_lambda=48
arm e --set ewc_gamma=0
# (f) and (g) cut by the registered order, before either started: 16.5 min a run two at a time on
# the host that ran the others, past the 5 h budget (docs/notebook.md, "The held-out diagnosis as
# it ran")
# arm f --set ewc_gamma=1
# arm g --set compress_as_progress=true
