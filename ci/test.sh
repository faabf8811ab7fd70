#!/usr/bin/env bash
# Set up (ci/setup.sh) and run the whole test suite on lavapipe with the Khronos
# validation layer on: any validation error fails the test that caused it. Then the
# Python package's tests (ci/python.sh: built into target/pyenv, pytest python/tests).
# The GPU tests then run once more on Debian 12's own, older lavapipe (Mesa 22.3).
set -euo pipefail
cd "$(dirname "$0")/.."
bash ci/setup.sh
export RAYWAVE_VALIDATION=1
# Shader caches of earlier runs must not hide a compile error.
export RAYWAVE_NO_CACHE=1
cargo fmt --check
cargo test --locked -- --test-threads=2
echo "== the Python package: build into target/pyenv, pytest python/tests"
bash ci/python.sh
echo "== the GPU tests again on Debian 12's lavapipe"
# One test at a time: in one of about twenty runs, Mesa 22.3.6 crashed (SIGSEGV) in the
# query tests with two test threads each driving its own Vulkan device at once; it never
# did in a dozen serial runs, and Mesa 25 never did.
# The scene fuzzer (tests/fuzz.rs) is CPU only: the first pass ran its 15,000 cases.
RAYWAVE_FUZZ_CASES=500 bash ci/with-mesa-bookworm.sh cargo test --locked --tests -- --test-threads=1
