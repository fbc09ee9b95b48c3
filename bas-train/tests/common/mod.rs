//! Helpers of the integration tests that run the `bas-train` binary.
use std::path::{Path, PathBuf};
use std::process::Command;

/// The `bas-train` binary of this build.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bas-train"))
}

/// A fresh, empty directory `<temp>/<prefix>-<pid>-<name>`.
pub fn tmp(prefix: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `cmd`, which must succeed; returns its stdout.
pub fn ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// `bas-train sample --domain pendulum --episodes N --seed S`, to which a test adds the rest.
#[allow(dead_code)] // not every test file samples
pub fn sample_pendulum(episodes: usize, seed: u64) -> Command {
    let mut c = bin();
    c.args(["sample", "--domain", "pendulum", "--episodes"])
        .arg(episodes.to_string())
        .arg("--seed")
        .arg(seed.to_string());
    c
}

/// `bas-train train --data LOGS... --spec SPEC --out OUT`.
#[allow(dead_code)] // not every test file trains from logs
pub fn train_logs<P: AsRef<std::ffi::OsStr>>(logs: &[P], spec: &Path, out: &Path) -> Command {
    let mut c = bin();
    c.args(["train", "--data"])
        .args(logs)
        .arg("--spec")
        .arg(spec)
        .arg("--out")
        .arg(out);
    c
}
