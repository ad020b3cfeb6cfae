#!/usr/bin/env bash
# The reported numbers (issue 26): the TEST split, never tuned on, at `unblock detail`'s defaults
# (chosen on validation, bench/val/), then the paper's raw form with every cleanup stage off.
set -euo pipefail
U=${UNBLOCK_BIN:-target/release/unblock}
T="--threads ${THREADS:-2}"
$U bench --split test --clips 300 --seed 0 $T --out bench/table1
$U bench --split test --clips 300 --seed 0 $T --out bench/table1-raw --methods "refine c=0.5" no-tolerance \
  --root-path-hz 0 --rotation-hz 0 --trunk-hz 0 --key-soften-hz 0 --detail-gain 1 --no-foot-lock --leg-hz 0
echo TEST DONE
