//! Building the firmware for one blob: the cargo features its path needs, one build at a time.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use bas_embedded::AnyController;

use super::*;

/// Serialises firmware builds: they share one target directory and one output path.
static BUILD_LOCK: Mutex<()> = Mutex::new(());

/// A lock file in the firmware target directory, for builds from other processes.
pub(super) struct DirLock(PathBuf);

impl DirLock {
    fn take(dir: &Path) -> Result<DirLock> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let path = dir.join("bas-firmware-build.lock");
        let start = Instant::now();
        loop {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(_) => return Ok(DirLock(path)),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    // A lock older than 20 minutes was left by a killed build.
                    let stale = std::fs::metadata(&path)
                        .and_then(|m| m.modified())
                        .map(|t| t.elapsed().unwrap_or_default() > Duration::from_secs(1200))
                        .unwrap_or(false);
                    if stale || start.elapsed() > Duration::from_secs(1800) {
                        let _ = std::fs::remove_file(&path);
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
                Err(e) => return Err(anyhow!("cannot create {}: {e}", path.display())),
            }
        }
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Cargo features of the firmware for a policy and an arithmetic: its kernel table's (or the
/// polynomials') and its decision path's, so only what it uses is linked; in f32
/// (`arith-f32`) every blob decides by the general search.
pub(super) fn firmware_features(controller: &AnyController<'_>, arith: ArithArg) -> String {
    let kernel = controller.policy().features().cargo_feature();
    match arith {
        ArithArg::Fixed => match controller.path().cargo_feature() {
            // Node tables: the Gaussian's own feature is the path's.
            path if path == kernel => kernel.to_string(),
            path => format!("{kernel},{path}"),
        },
        ArithArg::F32 => format!("arith-f32,{kernel},general-search"),
    }
}

/// Build the firmware for `target` with `blob` embedded; copy the ELF to `out`.
pub fn build_firmware(blob: &Path, features: &str, target: Target, out: &Path) -> Result<()> {
    let _guard = BUILD_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let target_dir = firmware_target_dir();
    let _lock = DirLock::take(&target_dir)?;
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(firmware_dir())
        .args(["build", "--release", "--quiet", "--target", target.triple()])
        .args(["--no-default-features"]);
    if !features.is_empty() {
        cmd.args(["--features", features]);
    }
    // The outer cargo (under `cargo test`) sets variables meant for its own crates.
    for var in [
        "CARGO_BUILD_TARGET",
        "RUSTFLAGS",
        "CARGO_ENCODED_RUSTFLAGS",
        "RUSTC_WRAPPER",
    ] {
        cmd.env_remove(var);
    }
    cmd.env("CARGO_TARGET_DIR", &target_dir)
        .env("BAS_POLICY", blob)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let output = cmd
        .output()
        .context("cannot run cargo to build the firmware")?;
    if !output.status.success() {
        let err = String::from_utf8_lossy(&output.stderr);
        let hint = if err.contains("bas_firmware_panic_path_survived_optimisation") {
            "\nA panic path survived optimisation in the firmware (the panic handler is an \
             undefined symbol on purpose); build with --features semihosting-panic to find it."
        } else {
            ""
        };
        bail!(
            "firmware build for {} failed:\n{}{hint}",
            target.triple(),
            err.lines()
                .rev()
                .take(30)
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect::<Vec<_>>()
                .join("\n")
        );
    }
    let elf = target_dir
        .join(target.triple())
        .join("release")
        .join("bas-firmware");
    std::fs::copy(&elf, out)
        .with_context(|| format!("cannot copy {} to {}", elf.display(), out.display()))?;
    Ok(())
}
