#!/usr/bin/env bash
# Second round on the VALIDATION split, after bench/val/sweep.sh showed the split-trained model
# moving at 1.36x real joint speed with Jitter 2.2x real at the old cleanup (detail gain 1.5,
# rotations 6 Hz): the gain and the rotation low-pass, with no-tolerance under the same cleanup.
set -euo pipefail
U=${UNBLOCK_BIN:-target/release/unblock}
V="--split validation --clips 300 --seed 0"
D="refine posed=0.85 unposed=0.3"
$U bench $V --out bench/val/gain-1-rot-4 --methods "$D" no-tolerance --detail-gain 1 --rotation-hz 4
$U bench $V --out bench/val/gain-0.7-rot-4 --methods "$D" no-tolerance --detail-gain 0.7 --rotation-hz 4
# Not run in the session that chose the defaults (stopped for time):
$U bench $V --out bench/val/gain-1-rot-3 --methods "$D" no-tolerance --detail-gain 1 --rotation-hz 3 --leg-hz 3
echo SWEEP2 DONE
