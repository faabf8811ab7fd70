#!/usr/bin/env bash
# Install what raywave needs on Debian 12 (or a later Debian/Ubuntu): the Vulkan loader,
# Mesa's lavapipe (software Vulkan on the CPU), the Khronos validation layer, and a C++
# compiler for nv-flip (FLIP: `raywave tradeoff` and the golden tests). On Debian 12
# lavapipe comes from bookworm-backports (Mesa 25: Vulkan 1.4, faster BVH traversal than
# the default 22.3.6).
# Idempotent; run as root (or with sudo available).
set -euo pipefail
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO=sudo; fi
export DEBIAN_FRONTEND=noninteractive

# procps: `kill`, with which tests/reliability.rs signals a render. python3-venv and
# python3-pip: the virtual environment ci/python.sh builds the Python package in.
packages="libvulkan1 vulkan-tools vulkan-validationlayers gcc g++ ca-certificates procps python3 python3-venv python3-pip"
codename=$(. /etc/os-release 2>/dev/null && echo "${VERSION_CODENAME:-}")

if [ "$codename" = bookworm ]; then
  if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
    echo "deb http://deb.debian.org/debian bookworm-backports main" | $SUDO tee /etc/apt/sources.list.d/raywave-backports.list >/dev/null
  fi
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers >/dev/null
else
  $SUDO apt-get update -qq
  packages="$packages mesa-vulkan-drivers"
fi
# shellcheck disable=SC2086
$SUDO apt-get install -y -qq $packages >/dev/null

if ! command -v cargo >/dev/null; then
  echo "ci/setup.sh: cargo not found: install Rust (https://rustup.rs) first" >&2
  exit 1
fi
echo "ci/setup.sh: Vulkan devices:"
vulkaninfo --summary 2>/dev/null | grep -E "deviceName|driverInfo|apiVersion" | sed 's/^/  /' || true
