//! Training binary-action-search controllers (Pazis & Lagoudakis) on the host.
//!
//! The data flows one way: [`plant`] → [`data`] (transitions) → [`tree`] (one sample per
//! level) → [`learn`] (LSPI, FQI) → [`model`] (f64, JSON) → [`export`] (the blob that
//! `bas-embedded` loads). [`eval`] runs any controller in closed loop against a plant.
//! The feature map and the search themselves live in `bas-embedded` and are used here
//! with `f64`, so trainer and controller cannot drift apart. [`act`] is the line format of
//! the hardware-in-the-loop interface (`bas-train act`, `firmware-sim qemu --trace`);
//! [`import`] brings a user's own plant in (a TOML spec and a CSV log). [`study`] holds what
//! measures the pipeline: the chapter-6 experiments, the benchmark, the reference controllers.

pub mod act;
pub mod baseline;
pub mod data;
pub mod eval;
pub mod explore;
pub mod export;
pub mod import;
pub mod learn;
pub mod model;
pub mod online;
pub mod plant;
pub mod select;
pub mod study;
pub mod train;
pub mod tree;
pub mod visits;

use std::path::Path;

use anyhow::{Context, Result};

/// Write `bytes` to `path` through a temporary file and a rename, so a failure never leaves
/// a half-written file behind (and never replaces a good one).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create directory {}", dir.display()))?;
        }
    }
    let tmp = path.with_extension(format!(
        "{}.tmp{}",
        path.extension().and_then(|e| e.to_str()).unwrap_or(""),
        std::process::id()
    ));
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot move {} to {}", tmp.display(), path.display()))?;
    Ok(())
}
