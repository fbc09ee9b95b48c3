#!/usr/bin/env bash
# Every test of the project, from a clean clone: installs what it needs (rustup targets for
# Cortex-M0/M3, qemu-system-arm), checks formatting, lints (clippy -D warnings, also for the
# no_std crate on Cortex-M), builds bas-embedded for thumbv6m and thumbv7m, checks the docs,
# and runs `cargo test --workspace` (unit, property, end-to-end and QEMU tests).
set -euo pipefail
cd "$(dirname "$0")"

step() { printf '\n==> %s\n' "$*"; }

step "setup: Cortex-M targets and QEMU"
if [ -f firmware-sim/setup-embedded.sh ]; then
  bash firmware-sim/setup-embedded.sh
else
  rustup target add thumbv7m-none-eabi thumbv6m-none-eabi
fi

step "format"
cargo fmt --all --check

step "clippy (host, all targets)"
cargo clippy --workspace --all-targets --quiet -- -D warnings

step "bas-embedded: no_std builds and clippy on Cortex-M"
for t in thumbv7m-none-eabi thumbv6m-none-eabi; do
  cargo build --quiet --release -p bas-embedded --target "$t"
done
cargo clippy --quiet -p bas-embedded --target thumbv7m-none-eabi -- -D warnings
# The feature sets a firmware is built with (one per decision path and kernel).
for f in poly,general-search kernel-thesis,general-search kernel-gaussian,general-search \
         kernel-gaussian kernel-gaussian,factor-tables; do
  cargo clippy --quiet -p bas-embedded --target thumbv6m-none-eabi --no-default-features \
    --features "$f" -- -D warnings
done
if grep -rqs 'extern crate alloc' bas-embedded/src; then echo "bas-embedded must not use alloc"; exit 1; fi

step "docs"
RUSTDOCFLAGS="-D warnings" cargo doc --quiet --no-deps -p bas-embedded -p bas-train

step "tests"
cargo test --workspace
