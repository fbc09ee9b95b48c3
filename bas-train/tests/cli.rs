//! The command-line contract of `bas-train`, as a user types it.
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Stdio;

mod common;
use common::{bin, ok};

/// A fresh directory for one test.
fn tmp(name: &str) -> PathBuf {
    common::tmp("bas-cli", name)
}

fn train_export(dir: &Path) -> PathBuf {
    train_export_with(
        dir,
        "pendulum",
        &["--domain", "pendulum", "--episodes", "1000", "--seed", "1"],
    )
}

/// `train ARGS --out DIR/NAME.model.json`, then `export` to `DIR/NAME.bas`; the blob.
fn train_export_with(dir: &Path, name: &str, args: &[&str]) -> PathBuf {
    let model = dir.join(format!("{name}.model.json"));
    let blob = dir.join(format!("{name}.bas"));
    ok(bin().arg("train").args(args).arg("--out").arg(&model));
    let out = ok(bin().arg("export").arg(&model).arg("--out").arg(&blob));
    assert!(
        out.contains("bytes") && out.contains("training states"),
        "{out}"
    );
    blob
}

#[test]
fn train_export_inspect_act() {
    let dir = tmp("spine");
    let blob = train_export(&dir);
    let text = ok(bin().arg("inspect").arg(&blob));
    for want in [
        "CRC-32 ok",
        "256 levels (codes 0 to 255)",
        "8 comparisons per decision",
        "31 features",
        "V-value",
    ] {
        assert!(text.contains(want), "inspect lacks {want:?}:\n{text}");
    }
    let (ok, lines) = act(&blob, "0 0\n0.1, 0.3\nbanana 1\n\n0.05 0.1 9\n-0.1\t-0.3\n");
    assert!(!ok, "bad lines must give a non-zero exit status at EOF");
    assert_eq!(lines.len(), 6, "one answer per input line: {lines:?}");
    for i in [0, 1, 5] {
        let f: Vec<&str> = lines[i].split_whitespace().collect();
        assert_eq!(f.len(), 2, "{}", lines[i]);
        let code: u16 = f[0].parse().unwrap();
        let value: f64 = f[1].parse().unwrap();
        assert!(code <= 255);
        assert!(
            (value - (-50.0 + 100.0 * f64::from(code) / 255.0)).abs() < 1e-5,
            "{}",
            lines[i]
        );
    }
    assert!(
        lines[2].starts_with("error line 3: field 1"),
        "{}",
        lines[2]
    );
    assert!(lines[3].starts_with("error line 4"), "{}", lines[3]);
    assert!(
        lines[4].starts_with("error line 5: expected 2 numbers, got 3"),
        "{}",
        lines[4]
    );
    // The policy pushes the cart under the lean (θ̈ falls with u): a pendulum falling to
    // positive angles gets a positive force, one falling the other way a negative one.
    let push = |line: &str| {
        line.split_whitespace()
            .nth(1)
            .unwrap()
            .parse::<f64>()
            .unwrap()
    };
    assert!(push(&lines[1]) > 0.0 && push(&lines[5]) < 0.0, "{lines:?}");

    // Every number is a reading, as on the firmware: NaN reads as 0, ±inf and anything beyond
    // ±32768 saturate to the I16F16 extremes, subnormals round to 0; each gets an action.
    let (status, lines) = act(
        &blob,
        "NaN nan\n0 0\ninf -inf\n1e308 -1e308\n40000, -40000\n32767.9999847412109375 -32768\n\
         5e-324 -5e-324\ninfinity 1e400\n32768 32768\nnan 0.3\n0 0.3\n-inf NaN\n-32768 0\n",
    );
    assert!(status, "non-finite readings are not errors: {lines:?}");
    assert_eq!(lines.len(), 13, "{lines:?}");
    for l in &lines {
        let f: Vec<&str> = l.split_whitespace().collect();
        assert!(f.len() == 2 && f[0].parse::<u16>().unwrap() <= 255, "{l}");
    }
    for (a, b, why) in [
        (0, 1, "NaN reads as 0"),
        (2, 5, "±inf saturate"),
        (3, 5, "±1e308 saturate"),
        (4, 5, "beyond ±32768 saturates"),
        (6, 1, "subnormals round to 0"),
        (7, 8, "infinity and 1e400 saturate"),
        (9, 10, "NaN reads as 0 beside a finite reading"),
        (11, 12, "-inf saturates, NaN reads as 0"),
    ] {
        assert_eq!(lines[a], lines[b], "{why}: {lines:?}");
    }
    // Still an error: a field that is not a number, or the wrong count, and only that line.
    let (status, lines) = act(&blob, "nan\n0 0\nnan x\n");
    assert!(!status);
    assert!(
        lines[0].starts_with("error line 1: expected 2 numbers, got 1"),
        "{lines:?}"
    );
    assert!(!lines[1].starts_with("error"), "{lines:?}");
    assert!(
        lines[2].starts_with("error line 3: field 2: \"x\" is not a number"),
        "{lines:?}"
    );
}

/// `bas-train act --policy BLOB` on `input`: whether it succeeded, and its answer lines.
fn act(blob: &Path, input: &str) -> (bool, Vec<String>) {
    act_with(blob, &[], input)
}

fn act_with(blob: &Path, extra: &[&str], input: &str) -> (bool, Vec<String>) {
    let mut child = bin()
        .args(["act", "--policy"])
        .arg(blob)
        .args(extra)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let lines = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    (out.status.success(), lines)
}

#[test]
fn bad_files_give_clear_errors_and_write_nothing() {
    let dir = tmp("bad");
    let missing = dir.join("nope.model.json");
    let out = bin()
        .arg("export")
        .arg(&missing)
        .arg("--out")
        .arg(dir.join("x.bas"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nope.model.json") && !err.contains("panicked"),
        "{err}"
    );
    assert!(!dir.join("x.bas").exists());

    std::fs::write(dir.join("junk.bas"), b"BASC but not really").unwrap();
    let out = bin()
        .arg("inspect")
        .arg(dir.join("junk.bas"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("junk.bas") && !err.contains("panicked"),
        "{err}"
    );

    std::fs::write(dir.join("bad.model.json"), b"{\"format\": 3}").unwrap();
    let out = bin()
        .arg("export")
        .arg(dir.join("bad.model.json"))
        .arg("--out")
        .arg(dir.join("y.bas"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("bad.model.json") && err.contains("line 1"),
        "{err}"
    );
    assert!(!dir.join("y.bas").exists());
}

/// The main job ships the project's map on the firmware's fast path, and it balances near
/// the optimum (2,948 on these test episodes; seed 1 earns 2,947.5, the thesis's map 2,828),
/// under the bound it prints.
#[test]
fn demo_runs_on_defaults() {
    let dir = tmp("demo");
    let out = ok(bin().arg("demo").arg("--out").arg(&dir));
    assert!(out.contains("100 % of episodes balanced"), "{out}");
    assert!(out.contains("decision path NodeTables"), "{out}");
    // The number the output prints after `label`.
    let number_after = |label: &str| -> f64 {
        out.split(label)
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|r| r.parse().ok())
            .unwrap_or_else(|| panic!("no number after {label:?} in: {out}"))
    };
    let reward = number_after("mean total reward ");
    assert!(reward > 2_900.0, "{reward}: {out}");
    // No controller earns more than the bound in expectation; 20 episodes' mean spreads by
    // about 0.5, so a return 2 above it would mean a wrong reward or noise.
    let most = number_after("the most any controller can earn against this noise: ");
    assert!(
        reward <= most + 2.0 && most < 2_950.0,
        "{reward} vs {most}: {out}"
    );
    for f in [
        "pendulum.model.json",
        "pendulum.bas",
        "pendulum-episode.svg",
    ] {
        assert!(dir.join(f).metadata().unwrap().len() > 100, "{f}");
    }
    let svg = std::fs::read_to_string(dir.join("pendulum-episode.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("force [N]"));
}

/// `--steps` is the online learner's budget, and only its: each without the other is a clear
/// error that writes nothing; together they train and say so.
#[test]
fn online_lspi_takes_an_interaction_budget() {
    let d = tmp("online");
    let out = d.join("m.json");
    let fails = |args: &[&str], want: &str| {
        let o = common::bin().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote the model");
    };
    let o = out.to_str().unwrap();
    fails(
        &[
            "train",
            "--domain",
            "pendulum",
            "--method",
            "online-lspi",
            "--out",
            o,
        ],
        "needs its interaction budget, --steps N",
    );
    fails(
        &[
            "train", "--domain", "pendulum", "--steps", "500", "--out", o,
        ],
        "--steps is the interaction budget of --method online-lspi",
    );
    let s = common::ok(common::bin().args([
        "train",
        "--domain",
        "pendulum",
        "--method",
        "online-lspi",
        "--steps",
        "600",
        "--out",
        o,
    ]));
    assert!(
        s.contains("trained online-lspi on pendulum") && s.contains("600 transitions"),
        "{s}"
    );
}

/// The loop of improving a controller on a plant: random log, train, export; the blob's
/// exploring answers (`act --explore`), the built-in plant driven by them (`sample --policy
/// --explore`); train on both logs together.
#[test]
fn exploring_answers_and_several_logs() {
    let d = tmp("explore");
    let r1 = d.join("r1.csv");
    let spec = d.join("r1.toml");
    ok(bin()
        .args([
            "sample",
            "--domain",
            "pendulum",
            "--episodes",
            "100",
            "--out",
        ])
        .arg(&r1));
    let m1 = d.join("m1.json");
    let b1 = d.join("b1.bas");
    ok(&mut common::train_logs(&[&r1], &spec, &m1));
    ok(bin().arg("export").arg(&m1).arg("--out").arg(&b1));
    // ε = 0 answers as the firmware does; ε = 1 explores, marks what it changed, and the
    // same seed gives the same answers.
    let states: String = (0..40)
        .map(|i| format!("{} {}\n", 0.01 * i as f64 - 0.2, 0.3 - 0.015 * i as f64))
        .collect();
    let (_, plain) = act(&b1, &states);
    let (_, zero) = act_with(&b1, &["--explore", "0"], &states);
    assert_eq!(plain, zero);
    let (good, wild) = act_with(&b1, &["--explore", "1", "--seed", "5"], &states);
    let (_, again) = act_with(&b1, &["--explore", "1", "--seed", "5"], &states);
    assert!(good && wild == again);
    let marked = wild.iter().filter(|l| l.ends_with(" explored")).count();
    assert!(marked >= 30, "{wild:?}");
    for (w, p) in wild.iter().zip(&plain) {
        let code: u32 = w.split(' ').next().unwrap().parse().unwrap();
        assert!(code < 256);
        assert_eq!(
            w.ends_with(" explored"),
            w.split(' ').next() != p.split(' ').next(),
            "{w} / {p}"
        );
    }
    let o = bin()
        .args(["act", "--explore", "2", "--policy"])
        .arg(&b1)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a probability from 0 to 1"));
    // The plant driven by the exploring blob, then both logs together.
    let r2 = d.join("r2.csv");
    let s = ok(common::sample_pendulum(2, 2)
        .args(["--explore", "0.05", "--policy"])
        .arg(&b1)
        .arg("--out")
        .arg(&r2)
        .arg("--spec-out")
        .arg(d.join("r2.toml")));
    assert!(s.contains("exploring with ε = 0.05"), "{s}");
    let m2 = d.join("m2.json");
    let s = ok(&mut common::train_logs(&[&r1, &r2], &spec, &m2));
    for r in [&r1, &r2] {
        assert!(s.contains(&format!("{}: read ", r.display())), "{s}");
    }
    let n = |m: &Path| -> u64 {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(m).unwrap()).unwrap();
        v["provenance"]["transitions"].as_u64().unwrap()
    };
    assert!(n(&m2) > n(&m1), "both logs learn together");
    // A missing log is named, and nothing is written.
    let m3 = d.join("m3.json");
    let o = common::train_logs(&[r1.clone(), d.join("nope.csv")], &spec, &m3)
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("nope.csv"));
    assert!(!m3.exists());
}

/// `--levels` and `--schedule`: the grid reaches the blob and every tool's answer; bad
/// counts are refused with the option named, nothing written.
#[test]
fn levels_and_schedules_on_the_command_line() {
    let dir = tmp("levels");
    let grid = [
        "--domain",
        "pendulum",
        "--episodes",
        "100",
        "--levels",
        "1000",
    ];
    let blob = train_export_with(&dir, "p1000", &grid);
    let text = ok(bin().arg("inspect").arg(&blob));
    for want in [
        "1000 levels (codes 0 to 999)",
        "10 comparisons per decision",
    ] {
        assert!(text.contains(want), "inspect lacks {want:?}:\n{text}");
    }
    let (fine, lines) = act(&blob, "0.05 0.1\n-0.3 0.2\n0 0\nnan inf\n");
    assert!(fine);
    for l in &lines {
        let f: Vec<&str> = l.split_whitespace().collect();
        let k: u16 = f[0].parse().unwrap();
        let v: f64 = f[1].parse().unwrap();
        assert!(
            k <= 999 && (v - (-50.0 + 100.0 * f64::from(k) / 999.0)).abs() < 1e-5,
            "{l}"
        );
    }

    // Listed values: `act` answers them, `inspect` lists them.
    let five = [
        "--domain",
        "pendulum",
        "--episodes",
        "100",
        "--values=-50,-12,0,12,50",
    ];
    let blob = train_export_with(&dir, "p5", &five);
    let text = ok(bin().arg("inspect").arg(&blob));
    for want in [
        "5 levels (codes 0 to 4)",
        "3 comparisons",
        "listed values -50, -12, 0, 12, 50",
    ] {
        assert!(text.contains(want), "inspect lacks {want:?}:\n{text}");
    }
    let (fine, lines) = act(&blob, "0.05 0.1\n-0.3 0.2\n0 0\nnan inf\n0.4 2\n-0.4 -2\n");
    assert!(fine);
    for l in &lines {
        let f: Vec<&str> = l.split_whitespace().collect();
        let k: usize = f[0].parse().unwrap();
        let v: f64 = f[1].parse().unwrap();
        assert_eq!(v, [-50.0, -12.0, 0.0, 12.0, 50.0][k], "{l}");
    }
    // A named spacing: the values are the rule's.
    let cubic = [
        "--domain",
        "pendulum",
        "--episodes",
        "100",
        "--levels",
        "255",
        "--spacing",
        "cubic",
    ];
    let blob = train_export_with(&dir, "pcubic", &cubic);
    assert!(ok(bin().arg("inspect").arg(&blob)).contains("cubic spacing"));
    let (_, lines) = act(&blob, "0.05 0.1\n-0.3 0.2\n0 0\n");
    for l in &lines {
        let f: Vec<&str> = l.split_whitespace().collect();
        let k: f64 = f[0].parse().unwrap();
        let v: f64 = f[1].parse().unwrap();
        let s = 2.0 * k / 254.0 - 1.0;
        assert!((v - 50.0 * (s + s * s * s) / 2.0).abs() < 1e-5, "{l}");
    }

    let bike = [
        "--domain",
        "bicycle",
        "--episodes",
        "5",
        "--levels",
        "3600,256",
    ];
    let bike_blob = train_export_with(
        &dir,
        "bike",
        &[&bike[..], &["--schedule", "interleaved"]].concat(),
    );
    let text = ok(bin().arg("inspect").arg(&bike_blob));
    for want in [
        "3600 levels",
        "256 levels",
        "20 comparisons per decision, schedule Interleaved",
    ] {
        assert!(text.contains(want), "inspect lacks {want:?}:\n{text}");
    }

    for (args, want) in [
        (
            vec!["--levels", "1"],
            "--levels: expected 2 to 65536, found 1",
        ),
        (
            vec!["--levels", "65537"],
            "--levels: expected 2 to 65536, found 65537",
        ),
        (
            vec!["--levels", "5,5"],
            "--levels: 2 given for the pendulum plant's 1 action variables",
        ),
        (
            vec!["--values=-50,12,0,50"],
            "--values: list 1: values: not strictly increasing: entry 2 (0) after 12",
        ),
        (
            vec!["--values=-50,nan,50"],
            "--values: list 1: values: entry 1 is NaN, not a finite number",
        ),
        (
            vec!["--values=7"],
            "--values: list 1: values: expected 2 to 65536 values, found 1",
        ),
        (
            vec!["--values=-1,x"],
            "--values: list 1, entry 1: \"x\" is not a number",
        ),
        (
            vec!["--values=-1,1;-2,2"],
            "--values: 2 list(s) for the pendulum plant's 1 action variables",
        ),
        (
            vec!["--values=-1,1", "--levels", "5"],
            "--values lists every level: give no --levels or --spacing with it",
        ),
        (
            vec!["--spacing", "zigzag"],
            "expected `even`, `cubic` or `logarithmic`",
        ),
        (
            vec!["--schedule", "zigzag"],
            "expected `sequential` or `interleaved`",
        ),
    ] {
        let out_path = dir.join("bad.model.json");
        let out = bin()
            .args(["train", "--domain", "pendulum", "--episodes", "5"])
            .args(&args)
            .arg("--out")
            .arg(&out_path)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(want),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
        assert!(!out_path.exists());
    }
}

/// Without `--method`, `train` trains both batch learners on the same episodes and keeps the
/// one that does better on validation episodes, and says so (on the terminal and in the
/// model); a named learner is the one used, with no validation.
#[test]
fn train_without_method_chooses_by_validation() {
    let dir = tmp("chosen-learner");
    let m = dir.join("m.model.json");
    for domain in ["pendulum", "bicycle", "double-integrator"] {
        let out = ok(bin()
            .args([
                "train",
                "--domain",
                domain,
                "--episodes",
                "5",
                "--seed",
                "2",
                "--out",
            ])
            .arg(&m));
        let chose = out
            .lines()
            .find_map(|l| l.strip_prefix("chose "))
            .unwrap_or_else(|| panic!("{domain}: no choice reported:\n{out}"));
        let method = chose.split_whitespace().next().unwrap();
        assert!(["bas-lspi", "bas-fqi"].contains(&method), "{chose}");
        assert!(
            chose.contains("seed 4294967298")
                && chose.contains("bas-lspi ")
                && chose.contains("bas-fqi "),
            "{chose}"
        );
        assert!(
            out.contains(&format!("trained {method} on {domain}")),
            "{out}"
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&m).unwrap()).unwrap();
        assert_eq!(v["provenance"]["method"], method);
        let options = v["provenance"]["options"].as_array().unwrap();
        assert!(
            options.iter().any(|o| o
                .as_str()
                .unwrap()
                .starts_with("learner=chosen by validation")),
            "{options:?}"
        );
    }
    for method in ["bas-lspi", "bas-fqi"] {
        let out = ok(bin()
            .args([
                "train",
                "--domain",
                "pendulum",
                "--episodes",
                "5",
                "--method",
                method,
                "--out",
            ])
            .arg(&m));
        assert!(!out.lines().any(|l| l.starts_with("chose ")), "{out}");
        assert!(
            out.contains(&format!("trained {method} on pendulum")),
            "{out}"
        );
    }
}
