#!/usr/bin/env bash
# Every test of the project, from a clean clone: installs what it needs (rustup targets for
# Cortex-M0/M3/M4F, qemu-system-arm), checks formatting, lints (clippy -D warnings, also for
# the no_std crate on Cortex-M), builds bas-embedded for thumbv6m, thumbv7m and (with its f32
# arithmetic) thumbv7em-none-eabihf, builds and lints the board crates (boards/*/: Raspberry
# Pi Pico, STM32F103 blue pill) and prints each ELF's flash and RAM, checks the docs, and
# runs `cargo test --workspace` (unit, property, end-to-end and QEMU tests).
set -euo pipefail
cd "$(dirname "$0")"

step() { printf '\n==> %s\n' "$*"; }

step "setup: Cortex-M targets and QEMU"
if [ -f firmware-sim/setup-embedded.sh ]; then
  bash firmware-sim/setup-embedded.sh
else
  rustup target add thumbv7m-none-eabi thumbv6m-none-eabi thumbv7em-none-eabihf
fi

step "format"
cargo fmt --all --check

step "clippy (host, all targets)"
cargo clippy --workspace --all-targets --quiet -- -D warnings

step "bas-embedded: no_std builds and clippy on Cortex-M"
for t in thumbv7m-none-eabi thumbv6m-none-eabi; do
  cargo build --quiet --release -p bas-embedded --target "$t"
  # The A/B policy store and its update protocol (feature `store`, off by default).
  cargo build --quiet --release -p bas-embedded --target "$t" --features store
  cargo clippy --quiet -p bas-embedded --target "$t" --no-default-features --features store \
    -- -D warnings
done
cargo clippy --quiet -p bas-embedded --target thumbv7m-none-eabi -- -D warnings
# The Cortex-M4F (FPU): bas-embedded with its f32 arithmetic, also with only what an f32
# firmware enables (arith-f32: general search, one kernel).
cargo build --quiet --release -p bas-embedded --target thumbv7em-none-eabihf --features f32
cargo clippy --quiet -p bas-embedded --target thumbv7em-none-eabihf --features f32 -- -D warnings
for f in f32,poly,general-search f32,kernel-thesis,general-search f32,kernel-gaussian,general-search; do
  cargo clippy --quiet -p bas-embedded --target thumbv7em-none-eabihf --no-default-features \
    --features "$f" -- -D warnings
done
# The feature sets a firmware is built with (one per decision path and kernel).
for f in poly,general-search kernel-thesis,general-search kernel-gaussian,general-search \
         kernel-gaussian kernel-gaussian,factor-tables; do
  cargo clippy --quiet -p bas-embedded --target thumbv6m-none-eabi --no-default-features \
    --features "$f" -- -D warnings
done
if grep -rqs 'extern crate alloc' bas-embedded/src; then echo "bas-embedded must not use alloc"; exit 1; fi

step "board crates: release builds, format, flash and RAM of each ELF"
# Each boards/*/ crate is its own workspace for one chip (the target in its .cargo/config.toml)
# and embeds the default blob boards/pendulum.bas (BAS_POLICY unset). build.rs and src/rig.rs
# are shared by every board crate (boards/build.rs, boards/rig.rs).
boards=(boards/*/)
# One target directory for all of them: the host-side build dependencies compile once.
export CARGO_TARGET_DIR="$PWD/target/boards"
if command -v llvm-size >/dev/null 2>&1; then elfsize=llvm-size; else elfsize=size; fi
sizes=()
for d in "${boards[@]}"; do
  triple=$(grep -o 'thumbv[0-9a-z.-]*' "$d.cargo/config.toml" | head -n 1)
  pkg=$(sed -n 's/^name = "\(.*\)"/\1/p' "${d}Cargo.toml" | head -n 1)
  start=$SECONDS
  (cd "$d" && env -u BAS_POLICY -u BAS_PERIOD_MS cargo build --release --quiet)
  built=$((SECONDS - start))
  (cd "$d" && cargo fmt --check)
  elf="${CARGO_TARGET_DIR:-${d}target}/$triple/release/$pkg"
  # Berkeley sizes: text (code, read-only data, vector table), data, bss (with .uninit).
  read -r text data bss _ < <("$elfsize" "$elf" | awk 'NR == 2')
  sizes+=("$(printf '%-18s %-20s flash %6d B (text+data)   RAM %6d B (data+bss)   build %3d s' \
    "${d%/}" "$triple" $((text + data)) $((data + bss)) "$built")")
done
printf '%s\n' "${sizes[@]}"
unset CARGO_TARGET_DIR
# The shared build script is include!d, so each crate's `cargo fmt` does not see it.
rustfmt --check --edition 2021 boards/build.rs

step "docs"
RUSTDOCFLAGS="-D warnings" cargo doc --quiet --no-deps -p bas-embedded -p bas-train \
  --features bas-embedded/store
RUSTDOCFLAGS="-D warnings" cargo doc --quiet --no-deps -p bas-embedded --features f32

step "tests"
cargo test --workspace
