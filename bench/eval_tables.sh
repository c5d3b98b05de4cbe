#!/usr/bin/env bash
# Closed-loop tables of issue 5: pick_place, 50 paired seeds per cell, every method under every
# disturbance (hours of CPU on 2 cores are fine here; the tests run a few seeds).
#   bash bench/eval_tables.sh [EPISODES] [JOBS]
# Writes bench/.eval/pick_place/{tables.md,success.csv,episodes.csv,eval.json}.
set -euo pipefail
cd "$(dirname "$0")/.."
episodes="${1:-50}"
jobs="${2:-2}"
.venv/bin/actfovea eval --task pick_place --episodes "$episodes" --jobs "$jobs" \
  --disturb clean,overlay,delay,drift,freeze \
  --methods base,actfovea,clip-smooth,short-horizon,timestamp-hold \
  --ablate threat-typing,recovery-bank,candidate-expansion,action-verification,hold-safe-fail \
  --fovea dynamic,contact-only,static \
  -o bench/.eval/pick_place
