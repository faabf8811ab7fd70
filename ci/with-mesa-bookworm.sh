#!/usr/bin/env bash
# Run a command on Debian 12's own lavapipe (Mesa 22.3.x, Vulkan 1.3) instead of the
# backported one that ci/setup.sh installs: raywave must work on both. The old driver is
# unpacked under target/mesa-bookworm and selected with VK_DRIVER_FILES; nothing is
# installed. Outside Debian 12 the command runs unchanged.
# Usage: ci/with-mesa-bookworm.sh COMMAND [ARGS...]
set -euo pipefail
cd "$(dirname "$0")/.."
codename=$(. /etc/os-release 2>/dev/null && echo "${VERSION_CODENAME:-}")
if [ "$codename" != bookworm ]; then
  echo "ci/with-mesa-bookworm.sh: not Debian 12, running on the installed driver" >&2
  exec "$@"
fi
dir="$PWD/target/mesa-bookworm"
icd="$dir/lvp_icd.json"
if [ ! -f "$icd" ]; then
  rm -rf "$dir" && mkdir -p "$dir"
  (cd "$dir" && apt-get download -qq mesa-vulkan-drivers/bookworm 2>/dev/null && dpkg -x mesa-vulkan-drivers_*.deb root)
  lib=$(find "$dir/root" -name libvulkan_lvp.so | head -n 1)
  printf '{ "file_format_version": "1.0.0", "ICD": { "library_path": "%s", "api_version": "1.3.0" } }\n' "$lib" >"$icd"
fi
export VK_DRIVER_FILES="$icd" VK_ICD_FILENAMES="$icd"
echo "ci/with-mesa-bookworm.sh: $(target/debug/raywave devices 2>/dev/null || echo 'device list unavailable')" >&2
exec "$@"
