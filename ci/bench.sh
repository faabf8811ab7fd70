#!/usr/bin/env bash
# Benchmark raywave against its peers (see docs/benchmarks.md): Embree on the same meshes
# and rays, and Mitsuba 3 on the Whitted scene.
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
# EXTRAS=0 skips the build, memory and cold-start benchmarks, EMBREE=0 the Embree rounds
# (and the build's Embree rounds: ROUNDS rounds of REPS builds each, Embree's then raywave's
# for each preset in BUILD_PRESETS, comma-separated, default very-fast-build,medium-build),
# RAYWAVE a prebuilt raywave binary used instead of `cargo build --release`,
# BACKENDS the raywave backends raced against Embree, comma-separated (default
# compute,ray-query where the device has VK_KHR_ray_query, else compute): each backend's
# figures are exported and compared with Embree's on the same rays (ray-query's sets are
# named NAME-ray-query), and `bench build` times the driver's acceleration structures
# beside our BVH build.
#
# Mitsuba stage (MITSUBA=0 skips it): bench/mitsuba_bench.py renders scenes/whitted.toml at
# 640x480, 16 spp, with raywave and with Mitsuba 3 (PyPI `mitsuba`, llvm_ad_rgb variant,
# `path` integrator at the matching depth) alternated over ROUNDS rounds of
# MITSUBA_REPS renders each (1), and scores each renderer's image by FLIP (PyPI
# `flip-evaluator`) against its own reference (MITSUBA_REF_SPP 1024, RAYWAVE_REF_SPP 256).
# mitsuba, flip-evaluator and numpy go into the same venv. Mitsuba 3.9's llvm variant aborts
# with Debian 12's LLVM 15, so the stage needs LLVM 19: DRJIT_LIBLLVM_PATH if set, else
# Debian's libllvm19, installed with apt-get when missing and running as root (else the stage
# is skipped with a message). Writes bench-out/whitted.md, bench-out/results/whitted-mitsuba.json
# and the images under bench-out/whitted/.
# Everything goes to bench-out/ (gitignored): data/, results/, bench.log, table.md, whitted.md.
set -euo pipefail
cd "$(dirname "$0")/.."

rounds=${ROUNDS:-3}
reps=${REPS:-3}
tris=${TRIS:-100000,1000000}
mesh=${MESH:-}
rays=${RAYS:-1000000}
extras=${EXTRAS:-1}
embree=${EMBREE:-1}
mitsuba=${MITSUBA:-1}
raywave=${RAYWAVE:-}
build_presets=${BUILD_PRESETS:-very-fast-build,medium-build}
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
if [ "$embree" = 1 ]; then
  "$venv/bin/pip" install --quiet --disable-pip-version-check embreex numpy
  "$venv/bin/python" -c 'import embreex, numpy; print("embreex", embreex.__version__, "numpy", numpy.__version__)'
fi

if [ -z "$raywave" ]; then
  cargo build --release --locked
  raywave=target/release/raywave
fi
echo "raywave $(git rev-parse --short HEAD 2>/dev/null || echo '?')$(git diff --quiet 2>/dev/null || echo ' (uncommitted changes)')"
"$raywave" devices
if [ -z "${BACKENDS:-}" ]; then
  if "$raywave" devices | head -n 1 | grep -q "ray-query"; then backends=compute,ray-query; else backends=compute; fi
else
  backends=$BACKENDS
fi
echo "backends: $backends"
echo "CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $(nproc) cores; load: $(cut -d' ' -f1-3 /proc/loadavg)"

rm -rf "$data" "$results"
mkdir -p "$data" "$results"
for round in $(seq 1 "$rounds"); do
  [ "$embree" = 1 ] || break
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
      "$raywave" bench rays "${input[@]}" --sets "$set" --rays "$rays" --reps "$reps" --backend "$backends" \
        --export "$data" | tail -n "$(echo "$backends" | tr ',' '\n' | wc -l)"
      for backend in ${backends//,/ }; do
        suffix=""; [ "$backend" = compute ] || suffix="-$backend"
        "$venv/bin/python" bench/embree_bench.py run "$data/$name$suffix.json" --reps "$reps" --threads 2 \
          --tag "round $round" --out "$results/$name$suffix-round$round.json"
      done
    done
  done
done

if [ "$embree" = 1 ]; then
  echo
  echo "== raywave vs Embree, $rounds rounds x $reps reps, medians (lowest-highest rep)"
  echo
  "$venv/bin/python" bench/embree_bench.py table "$results"/*.json | tee "$out/table.md"
fi

if [ "$mitsuba" = 1 ]; then
  echo
  echo "== raywave vs Mitsuba 3, Whitted scene"
  llvm=${DRJIT_LIBLLVM_PATH:-}
  for cand in /usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 /usr/lib/x86_64-linux-gnu/libLLVM-19.so.1; do
    if [ -z "$llvm" ] && [ -e "$cand" ]; then llvm=$cand; fi
  done
  if [ -z "$llvm" ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing Debian's libllvm19 (Mitsuba's llvm variant aborts with LLVM 15)"
    apt-get install -y -q libllvm19 >/dev/null
    llvm=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1
  fi
  if [ -z "$llvm" ] || [ ! -e "$llvm" ]; then
    echo "Mitsuba stage skipped: no LLVM 19 (apt-get install libllvm19 as root, or set DRJIT_LIBLLVM_PATH)"
  else
    "$venv/bin/pip" install --quiet --disable-pip-version-check mitsuba flip-evaluator numpy
    DRJIT_LIBLLVM_PATH=$llvm "$venv/bin/python" bench/mitsuba_bench.py --raywave "$raywave" \
      --scene scenes/whitted.toml --width 640 --height 480 --spp 16 --rounds "$rounds" \
      --reps "${MITSUBA_REPS:-1}" --ref-spp-mitsuba "${MITSUBA_REF_SPP:-1024}" \
      --ref-spp-raywave "${RAYWAVE_REF_SPP:-256}" --out "$out"
  fi
fi

if [ "$extras" = 1 ]; then
  if [ "$embree" = 1 ]; then
    echo
    echo "== BVH build of 1M triangles: Embree and raywave's presets ($build_presets), alternated"
    "$raywave" bench rays --tris 1000000 --sets coherent --rays 1024 --reps 1 --export "$data/build" >/dev/null
    for round in $(seq 1 "$rounds"); do
      "$venv/bin/python" bench/embree_bench.py build "$data/build/sphere-1000000-coherent.json" --reps "$reps"
      for preset in ${build_presets//,/ }; do
        echo "$preset: $("$raywave" bench build --tris 1000000 --reps "$reps" --bvh "$preset" | tail -n 1)"
      done
    done
  fi
  echo
  "$raywave" bench build --tris 1000000 --reps 3 --backend "$backends"
  echo
  "$raywave" bench memory --tris "$tris"
  echo
  "$raywave" bench cold-start --runs 5
fi
echo
echo "ci/bench.sh: done in $(($(date +%s) - start)) s; log in $out/bench.log"
