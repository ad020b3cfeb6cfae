#!/usr/bin/env bash
# Third round on the VALIDATION split (issue 26, second session), for the model resumed from
# 7000 to 20,000 steps (models/default now; models/default-train is its checkpoint; the rows were
# run from runs/r20k, a copy of the same weights).
#
# Rows differ by code as well as by flags. "before" is the previous commit's binary (8c59ae3).
# The others are this commit's binary built with bench/val/sweep3-switches.patch, whose
# environment switches turn this commit's refinement changes back off one at a time:
#   EXP_NO_INPLACE=1  U's proposal blended as predicted, not put in the key's place first
#   EXP_STEP_PINS=0   end keys not pinned on every step's x̂₀ (only on the finished window)
#   EXP_PREPIN=0      end keys not pinned on the sampled window before the cleanup (only after)
#   EXP_PIN_EASE=N    the pins' ease in model frames (this commit: 20)
# The cleanup flags are given in full because this round changed their defaults (root path 2 ->
# 1 Hz, detail gain 0.7 -> 1). The last row, "defaults", is the plain binary: what `detail` does.
#
#   git worktree add /tmp/before 8c59ae3 && (cd /tmp/before && cargo build --release)
#   git worktree add /tmp/switches HEAD && (cd /tmp/switches && git apply bench/val/sweep3-switches.patch && cargo build --release)
#   BEFORE_BIN=/tmp/before/target/release/unblock SWITCHES_BIN=/tmp/switches/target/release/unblock bash bench/val/sweep3.sh
#
# A separate U (r20k-u: models/default with u/ = runs/u-ft's ema/, a --cond-drop 1 fine-tune of
# the 20,000-step checkpoint to step 23,000):
#   cp -r models/default-train runs/u-ft
#   unblock train --out runs/u-ft --steps 23000 --lr 1e-3 --resume --batch 64 --cond-drop 1 --jerk-weight 1.0 --checkpoint-every 250 --threads 1
#   mkdir -p runs/r20k-u/u && cp models/default/* runs/r20k-u/ && cp runs/u-ft/ema/* runs/r20k-u/u/
set -euo pipefail
U=${UNBLOCK_BIN:-target/release/unblock}
S=${SWITCHES_BIN:-/tmp/switches/target/release/unblock}
BEFORE=${BEFORE_BIN:-/tmp/before/target/release/unblock}
V="--split validation --clips 300 --seed 0 --threads ${THREADS:-2} --model models/default"
D="refine posed=0.85 unposed=0.3"
OLD="--root-path-hz 2 --detail-gain 0.7"
$BEFORE bench $V --out bench/val/r20k-before --methods "$D"
EXP_STEP_PINS=0 EXP_PREPIN=0 EXP_PIN_EASE=10 $S bench $V $OLD --out bench/val/r20k-in-place-only --methods "$D"
EXP_STEP_PINS=0 EXP_NO_INPLACE=1 EXP_PIN_EASE=10 $S bench $V $OLD --out bench/val/r20k-pre-pin-only --methods "$D"
EXP_STEP_PINS=0 EXP_PIN_EASE=10 $S bench $V $OLD --out bench/val/r20k --methods "$D" no-tolerance prior
EXP_STEP_PINS=0 EXP_PIN_EASE=10 $S bench $V --root-path-hz 2 --detail-gain 1 --out bench/val/r20k-gain-1 --methods "$D"
EXP_STEP_PINS=0 EXP_PIN_EASE=10 $S bench $V --root-path-hz 1.5 --detail-gain 0.7 --out bench/val/r20k-root-1.5 --methods "$D"
EXP_STEP_PINS=0 EXP_PIN_EASE=20 $S bench $V $OLD --out bench/val/r20k-pin-ease-20 --methods "$D"
EXP_STEP_PINS=0 EXP_PIN_EASE=10 $S bench ${V/models\/default/runs\/r20k-u} $OLD --out bench/val/r20k-u --methods "$D" prior
EXP_PIN_EASE=10 $S bench $V $OLD --out bench/val/r20k-impute --methods "$D"
EXP_PIN_EASE=10 $S bench $V --root-path-hz 1.5 --detail-gain 0.7 --out bench/val/r20k-impute-root-1.5 --methods "$D"
EXP_PIN_EASE=20 $S bench $V --root-path-hz 1.5 --detail-gain 0.7 --out bench/val/r20k-impute-root-1.5-ease-20 --methods "$D"
EXP_PIN_EASE=10 $S bench $V --root-path-hz 1 --detail-gain 0.7 --out bench/val/r20k-impute-root-1 --methods "$D"
EXP_PIN_EASE=20 $S bench $V --root-path-hz 1 --detail-gain 0.7 --out bench/val/r20k-impute-root-1-ease-20 --methods "$D"
EXP_PIN_EASE=20 $S bench $V --root-path-hz 1 --detail-gain 1 --out bench/val/r20k-impute-root-1-ease-20-gain-1 --methods "$D"
$U bench $V --out bench/val/defaults --methods "$D" no-tolerance prior
echo SWEEP3 DONE
