#!/usr/bin/env bash
# lavapipe's 4 SIMD lanes (raywave's default, host/gpu/lanes.rs) against its 8
# (LP_NATIVE_VECTOR_WIDTH=256) on warm renders of every example scene and on
# `bench rays`, alternated 4, 8, 4, 8 ... so that the machine's drift falls on both.
# Each width has its own Mesa shader cache, filled by one untimed render first, so the
# timed renders measure the code, not the compile. Prints each scene's median render
# time ("total" of the render summary) per width and the ratio 4 lanes / 8 lanes.
#   bash bench/lanes.sh                      (RAYWAVE=target/release/raywave)
# Knobs: ROUNDS (3), SCENES (every scenes/*.toml), WIDTH, HEIGHT (640x480), SPP (16),
# RAYS=0 skips `bench rays`.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${RAYWAVE:-target/release/raywave}
[ -x "$bin" ] || cargo build --release --locked
rounds=${ROUNDS:-3}
scenes=${SCENES:-$(ls scenes/*.toml)}
size=(--width "${WIDTH:-640}" --height "${HEIGHT:-480}" --spp "${SPP:-16}")
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
run() { # width scene -> render ms
  LP_NATIVE_VECTOR_WIDTH=$1 MESA_SHADER_CACHE_DIR="$tmp/mesa$1" XDG_CACHE_HOME="$tmp/xdg$1" \
    "$bin" render "$2" -o "$tmp/out.png" "${size[@]}" 2>&1 | grep -oE "total [0-9.]+ ms" | grep -oE "[0-9.]+"
}
median() { sort -n | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2}'; }
echo "| scene | 4 lanes, median ms | 8 lanes, median ms | 4 / 8 |"
echo "|---|---|---|---|"
for scene in $scenes; do
  run 128 "$scene" >/dev/null
  run 256 "$scene" >/dev/null
  : >"$tmp/t128"
  : >"$tmp/t256"
  for _ in $(seq "$rounds"); do
    run 128 "$scene" >>"$tmp/t128"
    run 256 "$scene" >>"$tmp/t256"
  done
  a=$(median <"$tmp/t128")
  b=$(median <"$tmp/t256")
  echo "| $(basename "$scene") | $a | $b | $(awk -v a="$a" -v b="$b" 'BEGIN {printf "%.2f", a / b}') |"
done
if [ "${RAYS:-1}" != 0 ]; then
  for round in $(seq "$rounds"); do
    for w in 128 256; do
      echo
      echo "== bench rays, LP_NATIVE_VECTOR_WIDTH=$w, round $round"
      LP_NATIVE_VECTOR_WIDTH=$w MESA_SHADER_CACHE_DIR="$tmp/mesa$w" XDG_CACHE_HOME="$tmp/xdg$w" \
        "$bin" bench rays --reps 5 | grep -E "^\| (mesh|---|[0-9])"
    done
  done
fi
