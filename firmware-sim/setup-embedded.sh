#!/usr/bin/env bash
# Install what the Cortex-M tests need (idempotent): the rustup targets and qemu-system-arm.
# Called by the project's ./test.sh; safe to run again.
set -euo pipefail

if command -v rustup >/dev/null 2>&1; then
  installed=$(rustup target list --installed)
  missing=()
  for t in thumbv7m-none-eabi thumbv6m-none-eabi thumbv7em-none-eabihf; do
    grep -qx "$t" <<<"$installed" || missing+=("$t")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "setup-embedded: rustup target add ${missing[*]}"
    rustup target add "${missing[@]}"
  fi
else
  echo "setup-embedded: rustup not found; install the targets thumbv7m-none-eabi, thumbv6m-none-eabi and thumbv7em-none-eabihf for your toolchain" >&2
fi

if ! command -v qemu-system-arm >/dev/null 2>&1; then
  sudo=""
  [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null 2>&1 && sudo="sudo"
  echo "setup-embedded: installing qemu-system-arm (Debian package)"
  $sudo apt-get update
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y --no-install-recommends qemu-system-arm
fi

qemu-system-arm --version | head -n 1
