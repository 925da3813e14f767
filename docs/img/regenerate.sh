#!/usr/bin/env bash
# The README's figures: the paper's Fig. 8 from `footfall-sim learn --seeds 1`, the untrained
# walk (trial 1) beside the learned one (the policy walked without exploration); and channels of
# the flight recorder's log of a simulated walk of the learned policy, `footfall-sim plot`.
#   bash docs/img/regenerate.sh
# Writes docs/img/fig8-before-seed1.{png,svg}, docs/img/fig8-after-seed1.{png,svg} and
# docs/img/walk-log.png.
set -euo pipefail
cd "$(dirname "$0")/../.."

out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

cargo run --release -p footfall-sim -- learn --seeds 1 --no-robustness --out "$out"

for stage in before after; do
  for ext in png svg; do
    cp "$out/fig8-$stage-seed1.$ext" "docs/img/fig8-$stage-seed1.$ext"
  done
done
sim() { cargo run --release -q -p footfall-sim -- "$@"; }
sim simulate host-sim/scenarios/five-link-learned.toml -o "$out/walk.csv" --log "$out/walk.mcap"
sim plot "$out/walk.mcap" -c phase_rad -c estimate.knee_r.1,truth.joints.knee_r.1 \
  -c estimate.knee_r.0,truth.joints.knee_r.0,target_rad.knee_r -c torque_nm.hip_r,torque_nm.knee_r \
  --from 2s --to 3.6s -o docs/img/walk-log.png \
  --title "a logged simulated walk: phase, the right knee's velocity and angle (estimate, truth, target), torques"

ls -l docs/img/fig8-*-seed1.* docs/img/walk-log.png
