#!/usr/bin/env bash
# Benchmark raywave against Embree on the same meshes and rays (see docs/benchmarks.md).
#
# Builds raywave in release, installs embreex and numpy into a throwaway venv under
# bench-out/.venv, then for ROUNDS rounds alternates, per (mesh, ray set): raywave's
# throughput (`raywave bench rays --export`, which also writes the mesh, the rays and
# raywave's hits) and bench/embree_bench.py tracing the exported rays with Embree on two
# Python threads. Prints a side-by-side table of medians with the ratio raywave/Embree and
# the hit-for-hit agreement, then raywave's BVH build, memory and cold-start figures.
#
# Knobs (environment): ROUNDS (3), REPS timed reps per set and round (3),
# TRIS comma-separated triangle counts (100000,1000000), RAYS per set (1000000),
# MESH a mesh file (OBJ, PLY or glTF) raced instead of the UV spheres (fitted into the
# unit sphere the rays aim at; raywave exports it, so Embree traces the same triangles),
# EXTRAS=0 skips the build, memory and cold-start benchmarks.
# Everything goes to bench-out/ (gitignored): data/, results/, bench.log, table.md.
set -euo pipefail
cd "$(dirname "$0")/.."

rounds=${ROUNDS:-3}
reps=${REPS:-3}
tris=${TRIS:-100000,1000000}
mesh=${MESH:-}
rays=${RAYS:-1000000}
extras=${EXTRAS:-1}
out=bench-out
data=$out/data
results=$out/results
venv=$out/.venv

mkdir -p "$out"
exec > >(tee "$out/bench.log") 2>&1
start=$(date +%s)

if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check embreex numpy
"$venv/bin/python" -c 'import embreex, numpy; print("embreex", embreex.__version__, "numpy", numpy.__version__)'

cargo build --release --locked
raywave=target/release/raywave
echo "raywave $(git rev-parse --short HEAD 2>/dev/null || echo '?')$(git diff --quiet 2>/dev/null || echo ' (uncommitted changes)')"
"$raywave" devices
echo "CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $(nproc) cores; load: $(cut -d' ' -f1-3 /proc/loadavg)"

rm -rf "$data" "$results"
mkdir -p "$data" "$results"
for round in $(seq 1 "$rounds"); do
  echo "== round $round of $rounds"
  if [ -n "$mesh" ]; then
    # The export's name: host/measure/bench.rs mesh_export_name.
    stem=$(basename "$mesh"); stem=${stem%.*}
    workloads=("mesh-$(printf '%s' "$stem" | tr -c 'A-Za-z0-9_-' '_')")
  else
    workloads=()
    for n in ${tris//,/ }; do workloads+=("sphere-$n"); done
  fi
  for workload in "${workloads[@]}"; do
    if [ -n "$mesh" ]; then input=(--mesh "$mesh"); else input=(--tris "${workload#sphere-}"); fi
    for set in coherent incoherent; do
      name=$workload-$set
      "$raywave" bench rays "${input[@]}" --sets "$set" --rays "$rays" --reps "$reps" --export "$data" | tail -n 1
      "$venv/bin/python" bench/embree_bench.py run "$data/$name.json" --reps "$reps" --threads 2 \
        --tag "round $round" --out "$results/$name-round$round.json"
    done
  done
done

echo
echo "== raywave vs Embree, $rounds rounds x $reps reps, medians (lowest-highest rep)"
echo
"$venv/bin/python" bench/embree_bench.py table "$results"/*.json | tee "$out/table.md"

if [ "$extras" = 1 ]; then
  echo
  "$raywave" bench build --tris 1000000 --reps 3
  echo
  "$raywave" bench memory --tris "$tris"
  echo
  "$raywave" bench cold-start --runs 5
fi
echo
echo "ci/bench.sh: done in $(($(date +%s) - start)) s; log in $out/bench.log"
