//! `firmware-sim run --json`: the closed loop's contract.
mod common;

use common::json_last;
use std::process::Command;

#[test]
fn run_prints_the_summary_as_json_last() {
    let dir = std::env::temp_dir().join(format!("fs-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let blob = dir.join("p.bas");
    // Trained through the library: the same code the bas-train CLI runs.
    let b = common::pendulum_blob(bas_embedded::Kernel::Thesis, 300, 2);
    std::fs::write(&blob, b).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(["run", "--policy"])
        .arg(&blob)
        .args([
            "--domain",
            "pendulum",
            "--episodes",
            "3",
            "--seed",
            "7",
            "--json",
        ])
        .output()
        .unwrap();
    let (text, v) = json_last(out);
    for k in [
        "episodes",
        "mean_return",
        "ci95",
        "mean_steps",
        "balanced_fraction",
        "decisions_per_second",
    ] {
        assert!(v.get(k).is_some(), "missing {k} in {text}");
    }
    assert_eq!(v["episodes"], 3);
    // Chatter: one mean |Δu| per action dimension, in newtons for the pendulum.
    let chatter = v["chatter"].as_array().expect("chatter");
    assert_eq!(chatter.len(), 1, "{text}");
    let c = chatter[0].as_f64().unwrap();
    assert!(c.is_finite() && (0.0..=100.0).contains(&c), "{text}");

    // A blob for another plant is refused with a sentence, not a panic.
    let out = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(["run", "--policy"])
        .arg(&blob)
        .args(["--domain", "bicycle", "--episodes", "1", "--json"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("state variables") && !err.contains("panicked"),
        "{err}"
    );
}
