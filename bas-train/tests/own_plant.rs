//! Your own plant, end to end through the CLI: log transitions of the pendulum to CSV,
//! train from the CSV with the generated spec, export, run — and compare with the
//! controller trained on the plant directly. Plus what malformed input gets.
use std::path::{Path, PathBuf};
use std::process::Command;

use bas_train::eval::{blob_controller, evaluate, load_controller, EvalReport};
use bas_train::export::load_blob;
use bas_train::plant::Domain;

mod common;
use common::{bin, ok, sample_pendulum, train_logs};

/// A fresh directory for one test.
fn tmp(name: &str) -> PathBuf {
    common::tmp("bas-own", name)
}

/// Runs `cmd`, which must fail without a panic; returns its stderr.
fn fails(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{cmd:?} succeeded");
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn export_and_run(model: &Path) -> (Vec<u8>, EvalReport) {
    let blob = model.with_extension("bas");
    ok(bin().arg("export").arg(model).arg("--out").arg(&blob));
    let (_, bytes) = load_blob(&blob).unwrap();
    let report = {
        let controller = load_controller(&bytes).unwrap();
        let plant = Domain::Pendulum.plant();
        // The README's evaluation: 20 test episodes of 3000 steps, seed 7.
        let ctl = blob_controller(&controller);
        evaluate(plant.as_ref(), &ctl, 20, 7)
    };
    (bytes, report)
}

/// The README's worked example: 500 logged episodes give the controller that 500 episodes
/// of the plant give (the same transitions, the same features, the same learner: the same
/// blob, byte for byte), and a log written with 6 significant digits (as a data logger
/// would) gives one as good.
#[test]
fn logged_pendulum_controller_is_as_good_as_the_direct_one() {
    let dir = tmp("worked");
    let csv = dir.join("pendulum.csv");
    let out = ok(bin()
        .args([
            "sample",
            "--domain",
            "pendulum",
            "--episodes",
            "500",
            "--out",
        ])
        .arg(&csv));
    assert!(out.contains("4543 transitions"), "{out}");
    let spec = dir.join("pendulum.toml");
    assert!(spec.exists(), "sample writes the spec next to the CSV");

    let own = dir.join("own/m.model.json");
    let out = ok(&mut train_logs(&[&csv], &spec, &own));
    assert!(
        out.contains("read 4543 transitions (500 terminal, 500 episodes)")
            && out.contains("every logged value is on the code grid"),
        "{out}"
    );
    let direct = dir.join("direct/d.model.json");
    ok(bin()
        .args([
            "train",
            "--domain",
            "pendulum",
            "--episodes",
            "500",
            "--seed",
            "1",
            // The spec's learner (without --method, train would choose by validation).
            "--method",
            "bas-lspi",
            "--out",
        ])
        .arg(&direct));

    let (own_blob, own_run) = export_and_run(&own);
    let (direct_blob, direct_run) = export_and_run(&direct);
    assert_eq!(
        own_blob, direct_blob,
        "the same data must give the same blob"
    );
    assert_eq!(own_run, direct_run);
    // 19 of the 20 test starts at least: with the ridge chosen from the data, this
    // 500-episode controller falls from one start within 15 steps (its f64 twin as well);
    // the 1,000-episode controllers of seeds 1-5 balance every start.
    assert!(own_run.balanced_fraction >= 0.95, "{own_run:?}");
    assert!(own_run.mean_return >= 2600.0, "{own_run:?}");

    // A log with 6 significant digits: the states move by up to 5e-7 relative, the actions
    // fall off the grid by up to ~1e-5 code steps and are snapped back.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut rounded = String::new();
    for (i, line) in text.lines().enumerate() {
        if i == 0 {
            rounded.push_str(line);
        } else {
            let f: Vec<String> = line
                .split(',')
                .enumerate()
                .map(|(j, x)| match j {
                    0 | 1 | 8 => x.to_string(),
                    _ => format!("{:.6e}", x.parse::<f64>().unwrap()),
                })
                .collect();
            rounded.push_str(&f.join(","));
        }
        rounded.push('\n');
    }
    let rcsv = dir.join("rounded.csv");
    std::fs::write(&rcsv, rounded).unwrap();
    let rmodel = dir.join("rounded/r.model.json");
    let out = ok(&mut train_logs(&[&rcsv], &spec, &rmodel));
    assert!(
        out.contains("logged values were off the code grid and were snapped"),
        "{out}"
    );
    let (_, r) = export_and_run(&rmodel);
    eprintln!(
        "direct: {:.1} ± {:.1}, {:.0} % balanced; 6-digit log: {:.1} ± {:.1}, {:.0} % balanced",
        direct_run.mean_return,
        direct_run.ci95,
        100.0 * direct_run.balanced_fraction,
        r.mean_return,
        r.ci95,
        100.0 * r.balanced_fraction
    );
    // As good: every episode balanced, and the mean return within the two 95 % intervals
    // combined (the episodes share their seeds, so the noise is the same in both runs).
    assert_eq!(r.balanced_fraction, direct_run.balanced_fraction, "{r:?}");
    assert!(
        (r.mean_return - direct_run.mean_return).abs() <= direct_run.ci95 + r.ci95,
        "{r:?} vs {direct_run:?}"
    );
}

fn spec_and_csv(dir: &Path) -> (PathBuf, PathBuf) {
    let csv = dir.join("p.csv");
    ok(sample_pendulum(20, 1).arg("--out").arg(&csv));
    (csv.with_extension("toml"), csv)
}

fn train_fails(data: &Path, spec: &Path, out: &Path) -> String {
    let err = fails(&mut train_logs(&[data], spec, out));
    assert!(!out.exists(), "nothing may be written on failure: {err}");
    let dir = out.parent().unwrap();
    if dir.exists() {
        let left: Vec<_> = std::fs::read_dir(dir).unwrap().collect();
        assert!(left.is_empty(), "{left:?} left behind");
    }
    err
}

#[test]
fn malformed_csv_is_located_and_writes_nothing() {
    let dir = tmp("csv");
    let (spec, csv) = spec_and_csv(&dir);
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let out = dir.join("out/m.model.json");
    let with_line = |n: usize, f: &dyn Fn(&str) -> String| {
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        l[n - 1] = f(lines[n - 1]);
        let p = dir.join("bad.csv");
        std::fs::write(&p, l.join("\n") + "\n").unwrap();
        p
    };
    // Column of field `k` (0-based) of line `n`.
    let col = |n: usize, k: usize| {
        lines[n - 1]
            .split(',')
            .take(k)
            .map(|f| f.len() + 1)
            .sum::<usize>()
            + 1
    };
    let replace_field = |line: &str, k: usize, v: &str| {
        let mut f: Vec<&str> = line.split(',').collect();
        f[k] = v;
        f.join(",")
    };

    // Header: episode,step,theta,theta_dot,force,reward,next_theta,next_theta_dot,terminal
    // (line, field, its new value, what the error must say after `bad.csv:LINE:COLUMN: `).
    let bad_fields = [
        (
            5,
            3,
            "fast",
            "column \"theta_dot\": expected a number, found \"fast\"",
        ),
        (
            7,
            5,
            "NaN",
            "column \"reward\": expected a number, found NaN",
        ),
        (
            3,
            6,
            "",
            "column \"next_theta\": expected a number, the value is missing",
        ),
        (
            6,
            4,
            "75",
            "column \"force\": expected an action in [-50, 50]",
        ),
    ];
    for (n, k, value, message) in bad_fields {
        let bad = with_line(n, &|l| replace_field(l, k, value));
        let err = train_fails(&bad, &spec, &out);
        let at = format!("bad.csv:{n}:{}: {message}", col(n, k));
        assert!(err.contains(&at), "{err}\nexpected: {at}");
    }
    let bad = with_line(4, &|l| l.rsplit_once(',').unwrap().0.to_string());
    let err = train_fails(&bad, &spec, &out);
    assert!(
        err.contains("bad.csv:4:") && err.contains("expected 9 fields (as in the header), found 8"),
        "{err}"
    );
    let bad = with_line(1, &|l| l.replace("reward", "r"));
    let err = train_fails(&bad, &spec, &out);
    assert!(
        err.contains("bad.csv:1:1: expected a column \"reward\" (the reward) in the header"),
        "{err}"
    );
    let err = train_fails(&dir.join("missing.csv"), &spec, &out);
    assert!(
        err.contains("cannot read transitions") && err.contains("missing.csv"),
        "{err}"
    );
}

#[test]
fn malformed_spec_is_located_and_writes_nothing() {
    let dir = tmp("toml");
    let (spec, csv) = spec_and_csv(&dir);
    let text = std::fs::read_to_string(&spec).unwrap();
    let out = dir.join("out/m.model.json");
    let line_of = |needle: &str| text.lines().position(|l| l.starts_with(needle)).unwrap() + 1;
    let bad = |t: String| {
        let p = dir.join("bad.toml");
        std::fs::write(&p, t).unwrap();
        p
    };

    let err = train_fails(&csv, &bad(text.replace("levels = 256", "levels = 1")), &out);
    assert!(
        err.contains(&format!(
            "bad.toml:{}:10: action \"force [N]\": levels: expected 2 to 65536, found 1",
            line_of("levels")
        )),
        "{err}"
    );
    // The older spelling still reads, and is checked.
    let err = train_fails(&csv, &bad(text.replace("levels = 256", "bits = 0")), &out);
    assert!(
        err.contains("action \"force [N]\": bits: expected 1 to 16, found 0"),
        "{err}"
    );
    let err = train_fails(&csv, &bad(text.replace("min = -50.0", "min = 50.0")), &out);
    assert!(
        err.contains(&format!("bad.toml:{}:7:", line_of("max =")))
            && err.contains("expected finite min < max"),
        "{err}"
    );
    let err = train_fails(
        &csv,
        &bad(text.replace("gamma = 0.98", "gamma = 0.98.1")),
        &out,
    );
    assert!(
        err.contains(&format!("bad.toml:{}:", line_of("gamma"))),
        "{err}"
    );
    let err = train_fails(
        &csv,
        &bad(text.replace("formulation = \"v\"", "formulation = \"w\"")),
        &out,
    );
    assert!(
        err.contains(&format!("bad.toml:{}:15:", line_of("formulation")))
            && err.contains("unknown variant `w`, expected `v` or `q`"),
        "{err}"
    );
    let err = train_fails(&csv, &bad(text.replace("gamma = 0.98\n", "")), &out);
    assert!(err.contains("bad.toml:1:1: missing field `gamma`"), "{err}");
    let err = train_fails(
        &csv,
        &bad(text.replace("state_centres = [5]", "state_centres = [5, 5]")),
        &out,
    );
    assert!(
        err.contains("bad.toml:")
            && err.contains("state_centres: expected one entry per state coordinate (1), found 2"),
        "{err}"
    );
    // A spec that names a column the CSV does not have: located in the CSV's header.
    let err = train_fails(
        &csv,
        &bad(text.replace("column = \"theta_dot\"", "column = \"omega\"")),
        &out,
    );
    assert!(
        err.contains(
            "p.csv:1:1: expected a column \"omega\" (state variable \"theta_dot [rad/s]\")"
        ),
        "{err}"
    );
}

/// A plant of your own may keep a built-in plant's name (the spec `sample` wrote, a state
/// added): the export checks fixed point on the training states, not on the built-in
/// plant's closed loop, whose states it cannot read.
#[test]
fn own_plant_with_a_built_in_name_exports() {
    let dir = tmp("renamed");
    let (spec, csv) = spec_and_csv(&dir);
    // A third state: the cart's own clock, say (here the step index), and its next value.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut grown = String::new();
    for (i, line) in text.lines().enumerate() {
        if i == 0 {
            grown.push_str(&format!("{line},clock,next_clock\n"));
        } else {
            let step: f64 = line.split(',').nth(1).unwrap().parse().unwrap();
            grown.push_str(&format!("{line},{},{}\n", step / 10.0, (step + 1.0) / 10.0));
        }
    }
    std::fs::write(&csv, grown).unwrap();
    let text = std::fs::read_to_string(&spec).unwrap();
    assert!(text.contains("name = \"pendulum\""), "{text}");
    let text = text.replacen(
        "[[action]]",
        "[[state]]\nname = \"clock\"\ncolumn = \"clock\"\nnext = \"next_clock\"\n\n[[action]]",
        1,
    );
    std::fs::write(&spec, text).unwrap();
    let model = dir.join("m.model.json");
    ok(&mut train_logs(&[&csv], &spec, &model));
    let out = ok(bin()
        .arg("export")
        .arg(&model)
        .arg("--out")
        .arg(dir.join("m.bas"))
        .arg("--json"));
    let report = out.lines().last().unwrap();
    assert!(report.contains("\"closed_loop_states\":0"), "{report}");
    assert!(report.contains("\"training_states\":"), "{report}");
}
