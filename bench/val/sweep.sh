#!/usr/bin/env bash
# Issue 26's A/B rows, all on the VALIDATION split (never the test split): every default of
# `unblock detail` is chosen from these files. Run from the repository root after
# `cargo build --release`; each command writes bench/val/NAME.md and NAME.json.
set -euo pipefail
U=${UNBLOCK_BIN:-target/release/unblock}
V="--split validation --clips 300 --seed 0"
D="refine posed=0.85 unposed=0.3"
# Tolerances (posed / unposed), U alone, R without tolerance, the spline (always run).
$U bench $V --out bench/val/tolerances --methods "$D" "refine posed=0.85 unposed=0.5" "refine posed=0.85 unposed=0.7" \
  "refine posed=0.95 unposed=0.3" "refine posed=1 unposed=0.3" "refine posed=1 unposed=0.5" "refine posed=0.7 unposed=0.3" \
  "refine c=0.85" "refine c=0.5" no-tolerance prior
# When to refine: the interval N (events = 50 / N) and U's search range for f_k*.
for n in 1 2 10 25; do $U bench $V --out bench/val/refine-every-$n --methods "$D" --refine-every $n; done
for s in 0 5 20; do $U bench $V --out bench/val/search-$s --methods "$D" --search-frames $s; done
# Cleanup levers: the detail gain, and the foot lock (the legs' speed with the lock off).
$U bench $V --out bench/val/gain-1 --methods "$D" no-tolerance --detail-gain 1
$U bench $V --out bench/val/no-foot-lock --methods "$D" no-tolerance --no-foot-lock
echo SWEEP DONE
