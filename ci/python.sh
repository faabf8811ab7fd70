#!/usr/bin/env bash
# Build the Python package (python/: PyO3 + maturin, abi3 for CPython >= 3.9) into a
# virtual environment under target/pyenv and run its tests (python/tests) with pytest.
# Run by ci/test.sh after ci/setup.sh (which installs python3-venv); standalone:
#   bash ci/python.sh [PYTEST ARGS...]
# PYTHON names the interpreter (default python3). The package builds in the debug
# profile into the root's target directory: the first build compiles most dependencies a
# second time all the same (PyO3's macros need other features of syn, and the change
# spreads), minutes; later builds are incremental.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
python=${PYTHON:-python3}
venv="$root/target/pyenv"
start=$(date +%s)

if ! "$python" -c "import venv, ensurepip" 2>/dev/null; then
  echo "ci/python.sh: $python has no venv/ensurepip: on Debian, apt-get install python3-venv (ci/setup.sh does)" >&2
  exit 1
fi
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --disable-pip-version-check maturin numpy pytest mypy
# embreex has wheels for CPython 3.8-3.13 on x86-64 Linux; without one its tests skip.
if ! "$venv/bin/python" -m pip install -q --disable-pip-version-check embreex; then
  echo "ci/python.sh: embreex did not install for $("$venv/bin/python" -V): the Embree tests will be skipped"
fi

# Ray (raywave.distributed, python/tests/test_distributed.py): wheels for CPython 3.9-3.13
# on x86-64 and arm64 Linux; without one the distributed tests skip.
if ! "$venv/bin/python" -m pip install -q --disable-pip-version-check "ray>=2.9"; then
  echo "ci/python.sh: ray did not install for $("$venv/bin/python" -V): the distributed tests will be skipped"
fi

export CARGO_TARGET_DIR="$root/target"
# The command line the tests compare against, bit for bit: the one ci/test.sh's cargo test
# has just built (building it again here would compile a second set of dependencies);
# standalone, built when missing (RAYWAVE_BIN names another).
cli="${RAYWAVE_BIN:-$root/target/debug/raywave}"
if [ ! -x "$cli" ]; then
  cargo build --locked --bin raywave
fi
echo "ci/python.sh: comparing against $cli ($(date -r "$cli" '+%F %T'))"
(
  cd python
  VIRTUAL_ENV="$venv" PATH="$venv/bin:$PATH" maturin develop --locked --quiet
)
echo "ci/python.sh: built and installed in $(( $(date +%s) - start )) s"
RAYWAVE_BIN="$cli" "$venv/bin/python" -m pytest python/tests -q -p no:cacheprovider "$@"
echo "ci/python.sh: $(( $(date +%s) - start )) s in all"
