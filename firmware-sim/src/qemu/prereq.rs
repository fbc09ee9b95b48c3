//! Where the firmware crate and its target directory are, and what a run needs installed.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{bail, Context, Result};

use super::*;

/// Where this crate lives (the firmware crate is `firmware/` inside it).
pub(super) fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The firmware crate.
pub fn firmware_dir() -> PathBuf {
    crate_dir().join("firmware")
}

/// The shared target directory of firmware builds (`target/firmware` of the workspace).
pub fn firmware_target_dir() -> PathBuf {
    crate_dir()
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(crate_dir)
        .join("target")
        .join("firmware")
}

/// Check that QEMU and the rustup target are installed; the error names the fix.
pub fn check_prerequisites(target: Target) -> Result<()> {
    let qemu = Command::new("qemu-system-arm")
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    if !matches!(qemu, Ok(s) if s.success()) {
        bail!(
            "qemu-system-arm is not installed: run firmware-sim/setup-embedded.sh \
             (or `apt-get update && apt-get install -y --no-install-recommends qemu-system-arm`)"
        );
    }
    let rustc = std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into());
    let out = Command::new(&rustc)
        .args(["--print", "target-libdir", "--target", target.triple()])
        .output()
        .with_context(|| format!("cannot run {}", PathBuf::from(&rustc).display()))?;
    let libdir = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    let has_core = std::fs::read_dir(&libdir)
        .map(|d| {
            d.flatten()
                .any(|e| e.file_name().to_string_lossy().starts_with("libcore-"))
        })
        .unwrap_or(false);
    if !out.status.success() || !has_core {
        bail!(
            "the Rust target {t} is not installed: run firmware-sim/setup-embedded.sh \
             (or `rustup target add thumbv7m-none-eabi thumbv6m-none-eabi thumbv7em-none-eabihf`)",
            t = target.triple()
        );
    }
    Ok(())
}
