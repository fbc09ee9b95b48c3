//! The controller as Cortex-M firmware under QEMU: the same decisions as the host for every
//! state of a golden trace, the same instruction count for every state, on Cortex-M3
//! (thumbv7m-none-eabi, lm3s6965evb) and Cortex-M0 (thumbv6m-none-eabi, microbit), and on the
//! Cortex-M4F (thumbv7em-none-eabihf, mps2-an386) in both arithmetics, fixed point and f32
//! (each against the host's controller of the same arithmetic); and, for
//! every kind of blob the exporter writes (thesis-kernel, Gaussian-kernel and `--features
//! full` pendulum, bicycle, double integrator), `bas-train act`'s answers equal the
//! firmware's (`firmware-sim qemu --trace --codes-out`) bit for bit on a trace of closed-loop
//! states, saturated and non-finite readings.
//!
//! These tests need `qemu-system-arm` and the two rustup targets; without them they fail and
//! say how to install them (`firmware-sim/setup-embedded.sh`). Every firmware build is a
//! release build whose panic handler is an undefined symbol, so a build that links is a
//! build with no panic path left.
mod common;

use common::json_last;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use bas_embedded::action::Schedule;
use bas_embedded::Kernel;
use bas_train::eval::{blob_controller, episode, episode_rng, load_controller};
use bas_train::export::export;
use bas_train::plant::options::ActionOptions;
use bas_train::plant::Domain;
use bas_train::train::{train_domain, FeatureSet, Method, TrainConfig};
use firmware_sim::qemu::{self, ArithArg, QemuOptions, QemuReport, SearchArg, Target};

/// States per trace in these tests (the CLI's default is 1200).
const STATES: usize = 300;

fn require_tools(target: Target) {
    if let Err(e) = qemu::check_prerequisites(target) {
        panic!("cannot run the QEMU tests: {e:#}");
    }
}

/// A blob trained and exported once per test run.
fn blob(domain: Domain, kernel: Kernel, episodes: usize) -> PathBuf {
    blob_with(domain, kernel, FeatureSet::Thesis, episodes)
}

/// [`blob`] with a feature set.
fn blob_with(domain: Domain, kernel: Kernel, features: FeatureSet, episodes: usize) -> PathBuf {
    blob_grid(domain, kernel, features, episodes, ActionOptions::default())
}

/// `levels` per action variable (none: the thesis's 256), searched in `schedule`.
fn levels(levels: &[u32], schedule: Schedule) -> ActionOptions {
    ActionOptions {
        levels: levels.to_vec(),
        schedule,
        ..ActionOptions::default()
    }
}

/// [`blob_with`] on another action grid.
fn blob_grid(
    domain: Domain,
    kernel: Kernel,
    features: FeatureSet,
    episodes: usize,
    grid: ActionOptions,
) -> PathBuf {
    let dir = qemu::firmware_target_dir().join("test-blobs");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!(
        "{:?}-{:?}-{:?}-{episodes}{}-{}.bas",
        domain,
        kernel,
        features,
        grid.file_suffix(),
        std::process::id()
    ));
    if !path.exists() {
        let plant = grid.apply(domain.plant()).unwrap();
        let mut cfg = TrainConfig::thesis(domain, Method::BasLspi);
        cfg.kernel = kernel;
        cfg.features = features;
        let model = train_domain(domain, plant.as_ref(), episodes, 1, &cfg, vec![], |_| {})
            .expect("training");
        let (bytes, _) = export(&model).expect("export");
        std::fs::write(&path, bytes).unwrap();
    }
    path
}

/// The test blobs, each trained and exported once per test run: `name => expression`.
macro_rules! blobs {
    ($($name:ident => $make:expr;)*) => {
        $(
            fn $name() -> &'static PathBuf {
                static B: OnceLock<PathBuf> = OnceLock::new();
                B.get_or_init(|| $make)
            }
        )*
    };
}

blobs! {
    pendulum => blob(Domain::Pendulum, Kernel::Thesis, 300);
    pendulum_gaussian => blob(Domain::Pendulum, Kernel::Gaussian, 300);
    pendulum_full => blob_with(Domain::Pendulum, Kernel::Gaussian, FeatureSet::Full, 300);
    double_integrator => blob(Domain::DoubleIntegrator, Kernel::Thesis, 300);
    double_integrator_full =>
        blob_with(Domain::DoubleIntegrator, Kernel::Thesis, FeatureSet::Full, 300);
    bicycle => blob(Domain::Bicycle, Kernel::Thesis, 50);
    // Action spaces that are not 2^N codes: leaves at two depths, and the interleaved
    // schedule.
    pendulum_1000_levels => blob_grid(Domain::Pendulum, Kernel::Thesis, FeatureSet::Thesis, 300,
        levels(&[1000], Schedule::Sequential));
    pendulum_gaussian_1000_levels => blob_grid(Domain::Pendulum, Kernel::Gaussian,
        FeatureSet::Thesis, 300, levels(&[1000], Schedule::Sequential));
    pendulum_gaussian_1001_levels => blob_grid(Domain::Pendulum, Kernel::Gaussian,
        FeatureSet::Thesis, 300, levels(&[1001], Schedule::Sequential));
    bicycle_interleaved_3600_by_256 => blob_grid(Domain::Bicycle, Kernel::Thesis,
        FeatureSet::Thesis, 50, levels(&[3600, 256], Schedule::Interleaved));
    // Listed values: the blob carries them after the policy.
    pendulum_five_values => blob_grid(Domain::Pendulum, Kernel::Thesis, FeatureSet::Thesis, 300,
        ActionOptions { values: Some("-50,-12,0,12,50".into()), ..ActionOptions::default() });
}

fn run(blob: &PathBuf, target: Target) -> QemuReport {
    require_tools(target);
    let mut opts = QemuOptions::new(blob, target);
    opts.states = STATES;
    let r = qemu::run(&opts).unwrap_or_else(|e| panic!("firmware-sim qemu on {target:?}: {e:#}"));
    check_budgets(&r, blob);
    r
}

/// The budgets of every firmware: 1 KiB of static RAM, 1 KiB of stack, and for action
/// grids of up to 256 levels a dimension 16 KiB of flash (finer grids' tables grow with
/// their levels; their flash is reported in the README). An unloaded controller must be all
/// zeros, in `.bss`, or its image takes flash too.
fn check_budgets(r: &QemuReport, blob: &Path) {
    assert!(r.static_ram_bytes <= 1024, "static RAM over 1 KiB: {r:?}");
    assert!(r.stack_bytes <= 1024, "stack over 1 KiB: {r:?}");
    let bytes = std::fs::read(blob).unwrap();
    let c = load_controller(&bytes).unwrap();
    if c.action_space().dims.iter().all(|d| d.levels <= 256) {
        assert!(r.flash_bytes <= 16 * 1024, "flash over 16 KiB: {r:?}");
    }
}

fn check(r: &QemuReport) {
    // The exporter gives Gaussian grids their tables: the fast path runs.
    assert_eq!(
        r.decision_path != "General",
        r.kernel == "gaussian",
        "{r:?}"
    );
    check_any_path(r);
}

/// [`check`] without the exporter's rule for the path (a Gaussian grid whose tables cannot
/// be made decides by the general search).
fn check_any_path(r: &QemuReport) {
    assert_eq!(r.decisions, STATES, "{r:?}");
    assert_eq!(r.mismatches, 0, "decisions differ from the host: {r:?}");
    assert_eq!(r.pwm_mismatches, 0, "PWM duty differs from the host: {r:?}");
    assert_eq!(
        r.instructions_min, r.instructions_max,
        "instruction count depends on the state: {r:?}"
    );
    assert!(r.instructions_min > 100, "implausible count: {r:?}");
    // The release firmware's panic handler is an undefined symbol: it linked, so no panic
    // path survived; the semihosting panic handler (a debugging feature) is not in it.
    let elf = std::fs::read(&r.elf).unwrap();
    assert!(
        !elf.windows(9).any(|w| w == b"err panic"),
        "the firmware was built with the semihosting panic handler"
    );
}

fn exhaustive(target: Target) {
    require_tools(target);
    let mut opts = QemuOptions::new(pendulum(), target);
    opts.states = 20;
    opts.search = SearchArg::Exhaustive;
    let r = qemu::run(&opts).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(r.search, "exhaustive");
    assert_eq!(r.decisions, 20);
    assert_eq!(r.mismatches, 0, "{r:?}");
    assert_eq!(r.instructions_min, r.instructions_max, "{r:?}");
}

/// Two tests per case, `…::on_cortex_m3` and `…::on_cortex_m0`: `|t| body` with t the target.
macro_rules! on_both_cores {
    ($($(#[$doc:meta])* $name:ident => |$t:ident| $body:expr;)*) => {
        $(
            $(#[$doc])*
            mod $name {
                use super::*;
                #[test]
                fn on_cortex_m3() {
                    let $t = Target::Thumbv7m;
                    $body;
                }
                #[test]
                fn on_cortex_m0() {
                    let $t = Target::Thumbv6m;
                    $body;
                }
            }
        )*
    };
}

on_both_cores! {
    pendulum_matches_the_host_in_constant_time => |t| check(&run(pendulum(), t));
    bicycle_matches_the_host_in_constant_time => |t| check(&run(bicycle(), t));
    gaussian_pendulum_matches_the_host_in_constant_time =>
        |t| check(&run(pendulum_gaussian(), t));
    /// 256 leaves per decision (on the M0 about 780,000 instructions: within SysTick's 24-bit
    /// window).
    exhaustive_search_matches_the_host_in_constant_time => |t| exhaustive(t);
    /// 1,000 levels: 10 comparisons, shallow leaves compare with themselves.
    pendulum_with_1000_levels_matches_the_host_in_constant_time =>
        |t| check(&run(pendulum_1000_levels(), t));
    /// 1,001 levels through the tables (the action centres on the lattice): the top levels
    /// from node tables, the rest factored.
    gaussian_pendulum_with_1001_levels_matches_the_host_in_constant_time =>
        |t| {
            let r = run(pendulum_gaussian_1001_levels(), t);
            assert_eq!(r.decision_path, "Factored", "{r:?}");
            check(&r);
        };
    /// 1,000 levels put the centres off the lattice and every level's node tables do not
    /// fit: the general Gaussian search, in constant time on both cores too.
    gaussian_pendulum_with_1000_levels_matches_the_host_in_constant_time =>
        |t| {
            let r = run(pendulum_gaussian_1000_levels(), t);
            assert_eq!(r.decision_path, "General", "{r:?}");
            check_any_path(&r);
        };
    /// 3,600 × 256 levels (a 20 kHz timer's compare values), interleaved: 20 comparisons.
    interleaved_bicycle_matches_the_host_in_constant_time =>
        |t| check(&run(bicycle_interleaved_3600_by_256(), t));
    /// Five listed values (−50, −12, 0, 12, 50 N): the firmware loads the values section
    /// and `act`'s answers (codes and values) are the firmware's, line for line.
    pendulum_with_five_listed_values_matches_act_and_the_host =>
        |t| {
            let blob = pendulum_five_values();
            check(&run(blob, t));
            act_equals_firmware(blob, Domain::Pendulum, t);
            let act = act_output(blob, &trace_file(blob, Domain::Pendulum));
            for line in act.lines() {
                let v: f64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
                assert!([-50.0, -12.0, 0.0, 12.0, 50.0].contains(&v), "{line}");
            }
        };
}

#[test]
fn footprint_is_read_from_the_elf() {
    // A minimal ELF32 with one flash segment (filesz 100) and one RAM segment (memsz 40).
    let mut elf = vec![0u8; 52 + 2 * 32];
    elf[..5].copy_from_slice(b"\x7fELF\x01");
    elf[0x1C..0x20].copy_from_slice(&52u32.to_le_bytes());
    elf[0x2A..0x2C].copy_from_slice(&32u16.to_le_bytes());
    elf[0x2C..0x2E].copy_from_slice(&2u16.to_le_bytes());
    let ph = |e: &mut Vec<u8>, at: usize, vaddr: u32, paddr: u32, filesz: u32, memsz: u32| {
        e[at..at + 4].copy_from_slice(&1u32.to_le_bytes());
        e[at + 8..at + 12].copy_from_slice(&vaddr.to_le_bytes());
        e[at + 12..at + 16].copy_from_slice(&paddr.to_le_bytes());
        e[at + 16..at + 20].copy_from_slice(&filesz.to_le_bytes());
        e[at + 20..at + 24].copy_from_slice(&memsz.to_le_bytes());
    };
    ph(&mut elf, 52, 0, 0, 100, 100);
    ph(&mut elf, 84, 0x2000_0000, 0x2000_0000, 0, 40);
    assert_eq!(qemu::elf_footprint(&elf).unwrap(), (100, 40));
    assert!(qemu::elf_footprint(b"not an elf").is_err());
}

/// Readings a sensor may give that the controller was not trained on, spelt as a user might.
const ODD_READINGS: [&str; 16] = [
    "NaN",
    "nan",
    "inf",
    "-inf",
    "infinity",
    "-Infinity",
    "1e308",
    "-1e308",
    "1e400",
    "5e-324",
    "-5e-324",
    "32768",
    "-32768.0001",
    "32768.5",
    "-32769",
    "32767.99999",
];

/// Closed-loop states in the plant's units: test episodes of the blob's controller as the
/// firmware runs it (tables and all), at most a quarter of `n` from each episode.
fn closed_loop_states(blob: &Path, domain: Domain, n: usize) -> Vec<Vec<f64>> {
    let bytes = std::fs::read(blob).unwrap();
    let controller = load_controller(&bytes).unwrap();
    let ctl = blob_controller(&controller);
    let plant = domain.plant();
    let mut states = Vec::new();
    let mut i = 0;
    while states.len() < n && i < 1000 {
        let horizon = plant.test_horizon().min(n.div_ceil(4));
        let _ = episode(plant.as_ref(), &ctl, &mut episode_rng(7, i), horizon, |s| {
            if states.len() < n {
                states.push(s.to_vec());
            }
        });
        i += 1;
    }
    states
}

/// Closed-loop states per trace file.
const CLOSED_LOOP: usize = 240;

/// A trace file (once per blob and test run): `CLOSED_LOOP` closed-loop states, then every
/// odd reading in every coordinate (the others from a closed-loop state) and in all of them;
/// spaces and commas, as `act` reads them. Both targets' tests of a blob may write it at
/// once: each writes its own temporary file and renames it (the contents are the same).
fn trace_file(blob: &Path, domain: Domain) -> PathBuf {
    let path = blob.with_extension("trace.txt");
    if path.exists() {
        return path;
    }
    let states = closed_loop_states(blob, domain, CLOSED_LOOP);
    assert_eq!(
        states.len(),
        CLOSED_LOOP,
        "{domain:?}: too few closed-loop states"
    );
    let mut lines: Vec<String> = states
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let f: Vec<String> = s.iter().map(|x| x.to_string()).collect();
            f.join(if k % 3 == 0 { ", " } else { " " })
        })
        .collect();
    let base = &states[CLOSED_LOOP / 2];
    for odd in ODD_READINGS {
        for i in 0..base.len() {
            let f: Vec<String> = (0..base.len())
                .map(|j| {
                    if j == i {
                        odd.to_string()
                    } else {
                        base[j].to_string()
                    }
                })
                .collect();
            lines.push(f.join(" "));
        }
        lines.push(vec![odd; base.len()].join(","));
    }
    static WRITERS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = WRITERS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = path.with_extension(format!("trace.tmp{n}"));
    std::fs::write(&tmp, lines.join("\n") + "\n").unwrap();
    std::fs::rename(&tmp, &path).unwrap();
    path
}

/// What `bas-train act --policy BLOB < TRACE` prints (the very function the command runs).
fn act_output(blob: &Path, trace: &Path) -> String {
    let bytes = std::fs::read(blob).unwrap();
    let controller = load_controller(&bytes).unwrap();
    let input = std::io::BufReader::new(std::fs::File::open(trace).unwrap());
    let mut out = Vec::new();
    let ok = bas_train::act::act(&controller, input, &mut out, None).unwrap();
    assert!(ok, "act refused a line of {}", trace.display());
    String::from_utf8(out).unwrap()
}

/// The firmware over the trace with `--codes-out`: its answers equal `act`'s, bit for bit.
fn act_equals_firmware(blob: &Path, domain: Domain, target: Target) -> QemuReport {
    require_tools(target);
    let trace = trace_file(blob, domain);
    let codes_out = trace.with_extension(format!("{}.codes", target.triple()));
    let mut opts = QemuOptions::new(blob, target);
    opts.trace = Some(trace.clone());
    opts.codes_out = Some(codes_out.clone());
    let r = qemu::run(&opts).unwrap_or_else(|e| panic!("firmware-sim qemu on {target:?}: {e:#}"));
    check_act(&r, blob, &trace, &codes_out);
    r
}

fn check_act(r: &QemuReport, blob: &Path, trace: &Path, codes_out: &Path) {
    let want = act_output(blob, trace);
    let got = std::fs::read_to_string(codes_out).unwrap();
    let states = want.lines().count();
    println!(
        "{} {} ({} kernel, decision path {}): {} states, {} mismatches, {}..{} instructions",
        r.domain,
        r.target.triple(),
        r.kernel,
        r.decision_path,
        r.decisions,
        r.mismatches,
        r.instructions_min,
        r.instructions_max
    );
    assert_eq!(r.decisions, states, "{r:?}");
    assert_eq!(got.lines().count(), states, "one answer per state");
    for (k, (a, b)) in want.lines().zip(got.lines()).enumerate() {
        assert_eq!(
            a,
            b,
            "state {} of {}: act and the firmware differ",
            k + 1,
            trace.display()
        );
    }
    assert_eq!(want, got);
    assert_eq!(r.mismatches, 0, "{r:?}");
    assert_eq!(r.pwm_mismatches, 0, "{r:?}");
}

/// Through the command line: `firmware-sim qemu --trace --codes-out --json`.
#[test]
fn act_equals_the_firmware_thesis_pendulum_on_cortex_m3_via_the_cli() {
    require_tools(Target::Thumbv7m);
    let blob = pendulum();
    let trace = trace_file(blob, Domain::Pendulum);
    let codes_out = trace.with_extension("cli.codes");
    let out = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args([
            "qemu",
            "--target",
            "thumbv7m-none-eabi",
            "--json",
            "--policy",
        ])
        .arg(blob)
        .arg("--trace")
        .arg(&trace)
        .arg("--codes-out")
        .arg(&codes_out)
        .output()
        .unwrap();
    let (text, v) = json_last(out);
    assert_eq!(v["mismatches"], 0, "{text}");
    assert_eq!(v["trace_file"], trace.display().to_string(), "{text}");
    let want = act_output(blob, &trace);
    assert_eq!(v["decisions"], want.lines().count(), "{text}");
    assert_eq!(want, std::fs::read_to_string(&codes_out).unwrap());
}

#[test]
fn act_equals_the_firmware_thesis_pendulum_on_cortex_m0() {
    act_equals_firmware(pendulum(), Domain::Pendulum, Target::Thumbv6m);
}

on_both_cores! {
    act_equals_the_firmware_gaussian_pendulum => |t| {
        let r = act_equals_firmware(pendulum_gaussian(), Domain::Pendulum, t);
        assert_eq!(r.decision_path, "NodeTables", "the fast path ran: {r:?}");
    };
    act_equals_the_firmware_full_pendulum =>
        |t| act_equals_firmware(pendulum_full(), Domain::Pendulum, t);
    act_equals_the_firmware_bicycle => |t| act_equals_firmware(bicycle(), Domain::Bicycle, t);
    act_equals_the_firmware_double_integrator =>
        |t| act_equals_firmware(double_integrator(), Domain::DoubleIntegrator, t);
    /// Seventeen monomials a block (`--features full`): the same path, more terms, within
    /// the budgets and in constant time.
    act_equals_the_firmware_full_double_integrator => |t| {
        check(&run(double_integrator_full(), t));
        act_equals_firmware(double_integrator_full(), Domain::DoubleIntegrator, t);
    };
}

/// A line `act` would refuse: an error naming file:line and the field, nothing run or written.
#[test]
fn a_bad_trace_line_is_an_error_naming_file_line_and_field() {
    require_tools(Target::Thumbv7m);
    let blob = pendulum();
    let trace = blob.with_extension("bad-trace.txt");
    std::fs::write(&trace, "0 0\nnan -inf\n0.1 banana\n").unwrap();
    let codes_out = blob.with_extension("bad.codes");
    let _ = std::fs::remove_file(&codes_out);
    // The firmware over the trace on the M3: its stderr and whether it succeeded.
    let run = || {
        let out = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
            .args(["qemu", "--target", "thumbv7m-none-eabi", "--policy"])
            .arg(blob)
            .arg("--trace")
            .arg(&trace)
            .arg("--codes-out")
            .arg(&codes_out)
            .output()
            .unwrap();
        (
            String::from_utf8_lossy(&out.stderr).into_owned(),
            out.status.success(),
        )
    };
    let (err, ok) = run();
    let at = format!("{}:3: field 2: \"banana\" is not a number", trace.display());
    assert!(
        !ok && err.contains(&at) && !err.contains("panicked"),
        "{err}"
    );
    assert!(!codes_out.exists(), "a codes file was written");
    std::fs::write(&trace, "0 0\n0 0 0\n").unwrap();
    let (err, ok) = run();
    let at = format!("{}:2: expected 2 numbers, got 3", trace.display());
    assert!(!ok && err.contains(&at), "{err}");
    assert!(!codes_out.exists(), "a codes file was written");
}

/// The firmware on the Cortex-M4F (mps2-an386) in `arith`, over the golden trace.
fn run_m4f(blob: &PathBuf, arith: ArithArg) -> QemuReport {
    require_tools(Target::Thumbv7em);
    let mut opts = QemuOptions::new(blob, Target::Thumbv7em);
    opts.states = STATES;
    opts.arith = arith;
    qemu::run(&opts).unwrap_or_else(|e| panic!("firmware-sim qemu on the M4F ({arith:?}): {e:#}"))
}

/// What every M4F run must show: every decision and duty the host's (in the same
/// arithmetic), one instruction count for every state, the board and arithmetic reported.
fn check_m4f(r: &QemuReport, arith: ArithArg) {
    println!(
        "M4F {:?} {} ({}): {} decisions, {} mismatches, {}..{} instructions, flash {} B, \
         static RAM {} B, stack {} B",
        r.arith,
        r.kernel,
        r.decision_path,
        r.decisions,
        r.mismatches,
        r.instructions_min,
        r.instructions_max,
        r.flash_bytes,
        r.static_ram_bytes,
        r.stack_bytes
    );
    assert_eq!(r.machine, "mps2-an386", "{r:?}");
    assert_eq!(r.arith, arith, "{r:?}");
    assert_eq!(r.decisions, STATES, "{r:?}");
    assert_eq!(r.mismatches, 0, "decisions differ from the host: {r:?}");
    assert_eq!(r.pwm_mismatches, 0, "PWM duty differs from the host: {r:?}");
    assert_eq!(
        r.instructions_min, r.instructions_max,
        "instruction count depends on the state: {r:?}"
    );
    assert!(r.instructions_min > 100, "implausible count: {r:?}");
    // The calibration snapped to the board's 25 MHz clock: exact counts.
    assert_eq!(r.ticks_per_instruction, 25.6, "{r:?}");
    if arith == ArithArg::F32 {
        assert_eq!(
            r.decision_path, "General",
            "f32 decides by the general search: {r:?}"
        );
    }
}

/// Both arithmetics of the thesis pendulum on the Cortex-M4F, in one test (the README's
/// comparison): bit for bit against the host, constant time.
#[test]
fn pendulum_on_cortex_m4f_fixed_and_f32() {
    let fixed = run_m4f(pendulum(), ArithArg::Fixed);
    check_m4f(&fixed, ArithArg::Fixed);
    let single = run_m4f(pendulum(), ArithArg::F32);
    check_m4f(&single, ArithArg::F32);
}

/// A Gaussian blob with node tables: fixed point takes them, f32 the general search.
#[test]
fn gaussian_pendulum_on_cortex_m4f_fixed_and_f32() {
    let fixed = run_m4f(pendulum_gaussian(), ArithArg::Fixed);
    check_m4f(&fixed, ArithArg::Fixed);
    assert_eq!(fixed.decision_path, "NodeTables", "{fixed:?}");
    check_m4f(&run_m4f(pendulum_gaussian(), ArithArg::F32), ArithArg::F32);
}

/// Two action dimensions and polynomial features in f32 on the Cortex-M4F.
#[test]
fn bicycle_and_double_integrator_on_cortex_m4f_in_f32() {
    check_m4f(&run_m4f(bicycle(), ArithArg::F32), ArithArg::F32);
    check_m4f(&run_m4f(double_integrator(), ArithArg::F32), ArithArg::F32);
}

/// The exhaustive search in f32 (256 leaves, the later of equal maxima wins by a mask).
#[test]
fn exhaustive_search_on_cortex_m4f_in_f32() {
    require_tools(Target::Thumbv7em);
    let mut opts = QemuOptions::new(pendulum(), Target::Thumbv7em);
    opts.states = 20;
    opts.search = SearchArg::Exhaustive;
    opts.arith = ArithArg::F32;
    let r = qemu::run(&opts).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!((r.decisions, r.mismatches), (20, 0), "{r:?}");
    assert_eq!(r.instructions_min, r.instructions_max, "{r:?}");
}

/// `--arith f32` on a core without an FPU is refused, naming the target that has one.
#[test]
fn f32_on_a_core_without_fpu_is_refused() {
    let mut opts = QemuOptions::new(pendulum(), Target::Thumbv7m);
    opts.arith = ArithArg::F32;
    let e = qemu::run(&opts).unwrap_err().to_string();
    assert!(e.contains("thumbv7em-none-eabihf"), "{e}");
}

/// The acceptance check through the command line: `--target thumbv7em-none-eabihf --arith
/// fixed|f32 --json`, the last line's fields.
#[test]
fn cortex_m4f_via_the_cli() {
    require_tools(Target::Thumbv7em);
    for arith in ["fixed", "f32"] {
        let out = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
            .args([
                "qemu",
                "--target",
                "thumbv7em-none-eabihf",
                "--arith",
                arith,
            ])
            .args(["--states", "100", "--json", "--policy"])
            .arg(pendulum())
            .output()
            .unwrap();
        let (text, v) = json_last(out);
        assert_eq!(v["machine"], "mps2-an386", "{text}");
        assert_eq!(v["arith"], arith, "{text}");
        assert_eq!(v["decisions"], 100, "{text}");
        assert_eq!(v["mismatches"], 0, "{text}");
        assert_eq!(v["instructions_min"], v["instructions_max"], "{text}");
    }
}
