//! Helpers of the integration tests that run the `bas-train` binary.
use std::path::PathBuf;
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
