#!/usr/bin/env bash
# The README's figure: the paper's Fig. 8 from `footfall-sim learn --seeds 1`, the untrained
# walk (trial 1) beside the learned one (the policy walked without exploration).
#   bash docs/img/regenerate.sh
# Writes docs/img/fig8-before-seed1.{png,svg} and docs/img/fig8-after-seed1.{png,svg}.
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
ls -l docs/img/fig8-*-seed1.*
