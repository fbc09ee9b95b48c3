//! Improving a controller on a plant from logs of its own exploring runs, as the README's
//! loop does it, with the pendulum standing in for the user's plant: log, train, export,
//! run with exploration, log again, train on every log.
use std::path::{Path, PathBuf};

use bas_train::eval::{blob_controller, evaluate, load_controller};
use bas_train::plant::Domain;

mod common;
use common::{bin, ok};

/// The mean return of a blob's fixed-point controller over `episodes` test episodes, and the
/// fraction balanced.
fn score(blob: &Path, episodes: usize) -> (f64, f64) {
    let bytes = std::fs::read(blob).unwrap();
    let controller = load_controller(&bytes).unwrap();
    let plant = Domain::Pendulum.plant();
    let r = evaluate(plant.as_ref(), &blob_controller(&controller), episodes, 7);
    (r.mean_return, r.balanced_fraction)
}

/// `train --data LOGS --spec SPEC`, then `export`: the blob.
fn train(dir: &Path, round: usize, logs: &[PathBuf], spec: &Path) -> PathBuf {
    let model = dir.join(format!("m{round}.json"));
    let blob = dir.join(format!("b{round}.bas"));
    let said = ok(&mut common::train_logs(logs, spec, &model));
    // The recipe's mirror images and map, said as the provenance records them.
    let n: usize = logs
        .iter()
        .map(|l| std::fs::read_to_string(l).unwrap().lines().count() - 1)
        .sum();
    let how = format!(
        "  fit=first-file ({}); mirror=on ({n} mirror images)",
        logs[0].display()
    );
    assert!(said.contains(&how), "{said}");
    // Every round of this seed balances on the plant, and the check on the logs says so.
    assert!(
        said.contains("pre-flight check on a linear model of the logs")
            && said.contains("keeps the state within the logged range in all 20 episodes"),
        "{said}"
    );
    ok(bin().arg("export").arg(&model).arg("--out").arg(&blob));
    blob
}

/// From 10 random episodes (seed 2: 83 transitions) and the spec `sample --features full`
/// writes, three rounds of 10 episodes exploring with ε = 0.5 each: the last controller
/// balances every test episode and earns at least 2,850 and 50 more than the first.
/// Measured (these 10 test episodes): 2,777 at round 1, 2,930 at round 4; over seeds 1–5
/// (20 test episodes, the README's table) round 1's 2,777–2,912 (mean 2,850) become
/// 2,907–2,939 (mean 2,928) at round 4. The loop is sensitive to every bit (seed 3's round 2
/// falls at once and its round 3 recovers), so the bars leave room: 80 and 100 here.
#[test]
fn the_loop_improves_a_controller_from_ten_random_episodes() {
    let dir = common::tmp("bas-improve", "loop");
    let r1 = dir.join("r1.csv");
    let spec = dir.join("r1.toml");
    let s = ok(common::sample_pendulum(10, 2)
        .args(["--features", "full", "--out"])
        .arg(&r1));
    assert!(s.contains("83 transitions"), "{s}");
    let text = std::fs::read_to_string(&spec).unwrap();
    for want in [
        "method = \"bas-fqi\"",
        "mirror = true",
        "fit = \"first-file\"",
    ] {
        assert!(text.contains(want), "the spec lacks {want}:\n{text}");
    }
    let mut logs = vec![r1];
    let mut blob = train(&dir, 1, &logs, &spec);
    let (first, _) = score(&blob, 10);
    for round in 1..=3 {
        let log = dir.join(format!("r{}.csv", round + 1));
        ok(common::sample_pendulum(10, 200 + round as u64 + 1)
            .args(["--explore", "0.5", "--policy"])
            .arg(&blob)
            .arg("--out")
            .arg(&log)
            .arg("--spec-out")
            .arg(dir.join("exploring.toml")));
        logs.push(log);
        blob = train(&dir, round + 1, &logs, &spec);
    }
    let (last, balanced) = score(&blob, 10);
    assert_eq!(balanced, 1.0, "round 4: {last}");
    assert!(
        last >= 2850.0 && last >= first + 50.0,
        "round 1 {first}, round 4 {last}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
