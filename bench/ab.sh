#!/usr/bin/env bash
# Two raywave binaries (BEFORE and AFTER, e.g. release builds of two commits) on the same
# benchmarks, in turn: before, after, before, after, so that the machine's drift falls on
# both. Writes OUT/{rays,shapes,whitted}-{before,after}-ROUND.txt.
#   BEFORE=/path/raywave AFTER=target/release/raywave bash bench/ab.sh
set -euo pipefail
cd "$(dirname "$0")/.."
: "${BEFORE:?BEFORE=path of the first binary}" "${AFTER:?AFTER=path of the second}"
out=${OUT:-bench-out/ab}
rounds=${ROUNDS:-2}
mkdir -p "$out"
export RAYWAVE_NO_CACHE=1
for round in $(seq "$rounds"); do
  for which in before after; do
    if [ "$which" = before ]; then bin=$BEFORE; else bin=$AFTER; fi
    echo "== round $round: $which ($bin)"
    "$bin" bench rays --tris 100000 --rays 250000 --reps 5 > "$out/rays-$which-$round.txt" 2>&1
    "$bin" bench shapes --rays 250000 --reps 3 > "$out/shapes-$which-$round.txt" 2>&1
    "$bin" bench whitted --spp 4 --depths 10 --reps 3 > "$out/whitted-$which-$round.txt" 2>&1
  done
done
echo "wrote $out"
