//! The controller as Cortex-M firmware under QEMU, checked against the host bit for bit.
//!
//! [`run`] does what `firmware-sim qemu` does:
//! 1. loads the blob and records a golden trace of states from closed-loop host runs of its
//!    plant (bas-train's `episode` with the blob's fixed-point controller), plus a few edge
//!    states (zero, saturated readings) — or, with [`QemuOptions::trace`], reads the user's
//!    states from a file in `bas-train act`'s line format and converts them as the firmware's
//!    rule says (saturation, NaN reads as 0);
//! 2. computes the host's decision for every state of the trace in the arithmetic the
//!    firmware runs ([`QemuOptions::arith`]): fixed point (`bas_embedded::Controller::decide`,
//!    the decision `act` makes) or f32 (`bas_embedded::F32Controller::decide`, the same f32
//!    code the firmware runs, on the host's SSE unit); bas-embedded, the same code the
//!    firmware runs;
//! 3. builds the firmware crate (`firmware-sim/firmware`, its own workspace) in release for
//!    the target with the blob embedded (`BAS_POLICY`), in the shared target directory
//!    `target/firmware`;
//! 4. runs it on QEMU (`lm3s6965evb` for thumbv7m, `microbit` for thumbv6m, `mps2-an386`
//!    for thumbv7em-none-eabihf, a Cortex-M4F) with
//!    `-icount shift=10`, the trace fed through semihosting, and reads back every decision's
//!    codes, PWM duty and SysTick ticks;
//! 5. turns ticks into instructions (the firmware times two spin loops of known length), and
//!    reads flash and static RAM from the ELF's program headers; the stack high-water mark
//!    comes from the firmware (painted stack);
//! 6. with [`QemuOptions::codes_out`], writes the firmware's answer for every state in `act`'s
//!    answer format (the firmware's codes, then their physical values), so that
//!    `bas-train act --policy X < FILE` and the file are the same, line for line.
//!
//! Instruction counts are QEMU instructions, not cycles.
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use bas_embedded::num::input_from_f64;
use bas_embedded::pwm::DutyScale;
use bas_embedded::{AnyControllerF32, AnyPolicy, Features, Search};
use bas_train::act::{answer_line, read_states};
use bas_train::eval::load_controller;
use bas_train::plant::Domain;
use serde::Serialize;

mod build;
mod elf;
mod emulator;
mod prereq;
mod protocol;
mod trace;

pub use build::build_firmware;
use build::firmware_features;
pub use elf::elf_footprint;
use emulator::run_qemu;
pub use prereq::{check_prerequisites, firmware_dir, firmware_target_dir};
use protocol::{parse_output, ticks_per_instruction};
use trace::trace_bytes;
pub use trace::{golden_trace, infer_domain};

/// The Cortex-M targets and their QEMU boards.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
pub enum Target {
    /// Cortex-M3 on QEMU's lm3s6965evb.
    #[value(name = "thumbv7m-none-eabi")]
    #[serde(rename = "thumbv7m-none-eabi")]
    Thumbv7m,
    /// Cortex-M0 on QEMU's microbit.
    #[value(name = "thumbv6m-none-eabi")]
    #[serde(rename = "thumbv6m-none-eabi")]
    Thumbv6m,
    /// Cortex-M4F (single-precision FPU) on QEMU's mps2-an386.
    #[value(name = "thumbv7em-none-eabihf")]
    #[serde(rename = "thumbv7em-none-eabihf")]
    Thumbv7em,
}

impl Target {
    /// The rustc target triple.
    pub fn triple(self) -> &'static str {
        match self {
            Target::Thumbv7m => "thumbv7m-none-eabi",
            Target::Thumbv6m => "thumbv6m-none-eabi",
            Target::Thumbv7em => "thumbv7em-none-eabihf",
        }
    }
    /// QEMU's `-machine` and `-cpu`.
    pub fn machine(self) -> (&'static str, &'static str) {
        match self {
            Target::Thumbv7m => ("lm3s6965evb", "cortex-m3"),
            Target::Thumbv6m => ("microbit", "cortex-m0"),
            Target::Thumbv7em => ("mps2-an386", "cortex-m4"),
        }
    }
    /// The SysTick clock (the core's) of the QEMU board where its source says it: mps2-an386
    /// runs at 25 MHz (`SYSCLK_FRQ` in QEMU's hw/arm/mps2.c). The calibration snaps to it.
    pub fn core_clock_hz(self) -> Option<u64> {
        match self {
            Target::Thumbv7em => Some(25_000_000),
            _ => None,
        }
    }
    /// Whether the core has a floating-point unit (what `--arith f32` needs).
    pub fn has_fpu(self) -> bool {
        matches!(self, Target::Thumbv7em)
    }
}

/// The arithmetic the firmware decides in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ArithArg {
    /// Fixed point (`bas_embedded::Controller`): every core.
    #[default]
    Fixed,
    /// IEEE single precision (`bas_embedded::F32Controller`): a core with an FPU.
    F32,
}

/// Which search the firmware runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SearchArg {
    /// The blob's own search (binary action search for `bas-train` blobs).
    Blob,
    /// The same policy maximised over every action (the exhaustive comparison).
    Exhaustive,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct QemuOptions {
    /// The blob.
    pub policy: PathBuf,
    /// The target.
    pub target: Target,
    /// The plant the trace comes from (default: inferred from the blob's shape).
    pub domain: Option<Domain>,
    /// States in the trace (closed-loop states plus the edge states).
    pub states: usize,
    /// Seed of the closed-loop episodes.
    pub seed: u64,
    /// Search override.
    pub search: SearchArg,
    /// The arithmetic of the firmware (and of the host's reference decisions).
    pub arith: ArithArg,
    /// Give up on QEMU after this long.
    pub timeout: Duration,
    /// The user's states (one per line, as `bas-train act` reads them) instead of the golden
    /// trace; `states` and `seed` are then unused.
    pub trace: Option<PathBuf>,
    /// Where to write the firmware's answers, one line per state in `act`'s format.
    pub codes_out: Option<PathBuf>,
}

impl QemuOptions {
    /// The defaults of `firmware-sim qemu`.
    pub fn new(policy: impl Into<PathBuf>, target: Target) -> Self {
        QemuOptions {
            policy: policy.into(),
            target,
            domain: None,
            states: 1200,
            seed: 7,
            search: SearchArg::Blob,
            arith: ArithArg::Fixed,
            timeout: Duration::from_secs(300),
            trace: None,
            codes_out: None,
        }
    }
}

/// The JSON object `firmware-sim qemu --json` prints as its last line.
#[derive(Clone, Debug, Serialize)]
pub struct QemuReport {
    /// Target triple.
    pub target: Target,
    /// QEMU machine.
    pub machine: &'static str,
    /// The arithmetic the firmware decided in (`fixed` or `f32`).
    pub arith: ArithArg,
    /// Plant of the golden trace (with a user's trace: the `--domain` the blob's shape was
    /// checked against, if one was given).
    pub domain: String,
    /// The user's trace file, or none for the golden trace.
    pub trace_file: Option<String>,
    /// Kernel of the RBF features (or "poly").
    pub kernel: String,
    /// Search the firmware ran.
    pub search: String,
    /// The path the firmware's decisions took (`General`, `NodeTables`, `Factored`; an f32
    /// controller decides every blob by `General`).
    pub decision_path: String,
    /// Decisions made on the target (one per trace state).
    pub decisions: usize,
    /// Decisions whose codes differ from the host's decision in the same arithmetic.
    pub mismatches: usize,
    /// Decisions whose PWM duty differs from the host's scaling of the host's codes.
    pub pwm_mismatches: usize,
    /// Fewest QEMU instructions of a decision.
    pub instructions_min: u64,
    /// Most QEMU instructions of a decision.
    pub instructions_max: u64,
    /// Mean QEMU instructions per decision.
    pub instructions_mean: f64,
    /// QEMU instructions of `Policy::from_blob` (CRC, decode, validation), once at start-up.
    pub load_instructions: u64,
    /// Flash: vector table, code, read-only data (the blob and the kernel table) and the
    /// initial values of `.data`.
    pub flash_bytes: u64,
    /// Static RAM: `.data`, `.bss`, `.uninit` (the decoded policy lives here).
    pub static_ram_bytes: u64,
    /// Stack high-water mark of the whole run (start-up, loading, decisions).
    pub stack_bytes: u64,
    /// Stack high-water mark of the decision loop alone.
    pub stack_decide_bytes: u64,
    /// Blob bytes.
    pub blob_bytes: usize,
    /// SysTick ticks per instruction (from the firmware's calibration).
    pub ticks_per_instruction: f64,
    /// Wall-clock seconds of the firmware build.
    pub build_seconds: f64,
    /// Wall-clock seconds of the QEMU run.
    pub qemu_seconds: f64,
    /// The firmware ELF that ran.
    pub elf: String,
}

/// Build, run and compare; see the module docs.
pub fn run(opts: &QemuOptions) -> Result<QemuReport> {
    if opts.arith == ArithArg::F32 && !opts.target.has_fpu() {
        bail!(
            "--arith f32 needs a core with an FPU (--target thumbv7em-none-eabihf): on {} every \
             f32 operation would be a library call, neither fast nor constant-time",
            opts.target.triple()
        );
    }
    check_prerequisites(opts.target)?;
    let bytes = std::fs::read(&opts.policy)
        .with_context(|| format!("cannot read policy blob {}", opts.policy.display()))?;
    let policy =
        AnyPolicy::from_blob(&bytes).map_err(|e| anyhow!("{}: {e}", opts.policy.display()))?;
    // A user's trace needs no plant (the blob may be for their own); the golden trace does.
    let domain = match (opts.domain, &opts.trace) {
        (Some(d), _) => Some(d),
        (None, None) => Some(infer_domain(&policy)),
        (None, Some(_)) => None,
    };
    if let Some(plant) = domain.map(|d| d.plant()) {
        if usize::from(policy.state_len()) != plant.state_names().len()
            || policy.action().dims.len() != plant.action_variables().len()
        {
            bail!(
                "{}: the blob takes {} state variables and {} action dimensions, the {} plant has {} and {}",
                opts.policy.display(),
                policy.state_len(),
                policy.action().dims.len(),
                plant.name(),
                plant.state_names().len(),
                plant.action_variables().len()
            );
        }
    }
    let trace = match (&opts.trace, domain) {
        // The user's readings, converted as the firmware's rule says.
        (Some(path), _) => read_states(path, usize::from(policy.state_len()))?
            .iter()
            .map(|s| s.iter().map(|&x| input_from_f64(x)).collect())
            .collect(),
        (None, Some(domain)) => {
            if opts.states < 1 {
                bail!("--states must be at least 1");
            }
            // The trace comes from the blob's own closed loop, whatever search the firmware
            // runs.
            golden_trace(&load_controller(&bytes)?, domain, opts.states, opts.seed)
        }
        (None, None) => bail!("no trace: give a plant or a trace file"),
    };
    prune_old_runs(&firmware_target_dir().join("runs"));
    let run_dir = firmware_target_dir().join("runs").join(format!(
        "{}-{}-{}",
        std::process::id(),
        opts.target.triple(),
        RUN_COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("cannot create {}", run_dir.display()))?;
    let blob_path = run_dir.join("policy.bas");
    let blob = match opts.search {
        SearchArg::Blob => bytes.clone(),
        SearchArg::Exhaustive => {
            let mut parts = policy.clone().into_parts();
            parts.search = Search::Exhaustive;
            let exhaustive = AnyPolicy::from_parts(parts)
                .map_err(|e| anyhow!("cannot search the policy exhaustively: {e}"))?;
            let mut buf = vec![0u8; 64 * 1024];
            let n = exhaustive
                .to_blob(&mut buf)
                .map_err(|e| anyhow!("cannot write the exhaustive blob: {e}"))?;
            buf.truncate(n);
            buf
        }
    };
    std::fs::write(&blob_path, &blob)?;
    std::fs::write(
        run_dir.join("trace.bin"),
        trace_bytes(&trace, usize::from(policy.state_len())),
    )?;
    // The host's decisions, from the blob the firmware embeds, through the same
    // `Controller` the firmware loads it into (in place): check that this gives the very
    // policy the by-value decoder `Policy::from_blob` gives.
    let host = load_controller(&blob)?;
    let by_value = AnyPolicy::from_blob(&blob).map_err(|e| anyhow!("{e}"))?;
    if host.policy() != &by_value {
        bail!("the in-place and the by-value decoders load different policies from the blob");
    }
    // In f32: the host's f32 controller, the same code as the firmware's.
    let host_f32 = match opts.arith {
        ArithArg::Fixed => None,
        ArithArg::F32 => Some(AnyControllerF32::from_blob(&blob).map_err(|e| anyhow!("{e}"))?),
    };
    let expected: Vec<Vec<u16>> = trace
        .iter()
        .map(|s| {
            match &host_f32 {
                None => host.decide(s),
                Some(c) => c.decide(s),
            }
            .map(|a| a.codes.to_vec())
            .map_err(|e| anyhow!("the host refuses a trace state: {e}"))
        })
        .collect::<Result<_>>()?;
    let decision_path = host_f32.as_ref().map_or(host.path(), |c| c.path());

    let elf = run_dir.join("bas-firmware.elf");
    let t0 = Instant::now();
    build_firmware(
        &blob_path,
        &firmware_features(&host, opts.arith),
        opts.target,
        &elf,
    )?;
    let build_seconds = t0.elapsed().as_secs_f64();
    let (flash_bytes, static_ram_bytes) = elf_footprint(&std::fs::read(&elf)?)?;

    let t0 = Instant::now();
    let text = run_qemu(&elf, &run_dir, opts.target, opts.timeout)?;
    let qemu_seconds = t0.elapsed().as_secs_f64();
    std::fs::write(run_dir.join("qemu.out"), &text)?;
    let out = parse_output(&text, host.action_space().dims.len())?;
    if out.end != Some(trace.len()) || out.decisions.len() != trace.len() {
        bail!(
            "the firmware made {} decisions of {} (end line {:?})",
            out.decisions.len(),
            trace.len(),
            out.end
        );
    }
    if let Some(path) = &opts.codes_out {
        let mut text = String::new();
        for (codes, _, _) in &out.decisions {
            text.push_str(&answer_line(&host, codes));
            text.push('\n');
        }
        bas_train::write_atomic(path, text.as_bytes())?;
    }
    let ratio = ticks_per_instruction(&out.cal, opts.target.core_clock_hz())?;
    let empty = out.cal[0] as f64;
    let instr = |ticks: u64| ((ticks as f64 - empty) / ratio).round().max(0.0) as u64;
    let counts: Vec<u64> = out.decisions.iter().map(|d| instr(d.2)).collect();
    let dim0 = host.action_space().dims.first().copied();
    let scale = dim0.map(|d| DutyScale::new(4000, &d));
    let mut mismatches = 0;
    let mut pwm_mismatches = 0;
    for ((codes, duty, _), want) in out.decisions.iter().zip(&expected) {
        mismatches += usize::from(codes != want);
        let want_duty = scale.map(|s| s.duty(want.first().copied().unwrap_or(0)));
        pwm_mismatches += usize::from(Some(*duty) != want_duty);
    }
    Ok(QemuReport {
        target: opts.target,
        machine: opts.target.machine().0,
        arith: opts.arith,
        domain: domain
            .map_or("(none: the user's trace)", |d| d.plant().name())
            .to_string(),
        trace_file: opts.trace.as_ref().map(|p| p.display().to_string()),
        kernel: match &host.policy().features() {
            Features::Rbf { kernel, .. } => format!("{kernel:?}").to_lowercase(),
            Features::Poly { .. } => "poly".into(),
        },
        search: format!("{:?}", host.policy().search()).to_lowercase(),
        decision_path: format!("{decision_path:?}"),
        decisions: out.decisions.len(),
        mismatches,
        pwm_mismatches,
        instructions_min: counts.iter().copied().min().unwrap_or(0),
        instructions_max: counts.iter().copied().max().unwrap_or(0),
        instructions_mean: counts.iter().sum::<u64>() as f64 / counts.len().max(1) as f64,
        load_instructions: instr(out.load_ticks),
        flash_bytes,
        static_ram_bytes,
        stack_bytes: out.stack,
        stack_decide_bytes: out.stack_decide,
        blob_bytes: blob.len(),
        ticks_per_instruction: ratio,
        build_seconds,
        qemu_seconds,
        elf: elf.display().to_string(),
    })
}

static RUN_COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// Remove run directories (trace, blob, ELF, QEMU output) older than a day.
fn prune_old_runs(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let old = e
            .metadata()
            .and_then(|m| m.modified())
            .map(|t| t.elapsed().unwrap_or_default() > Duration::from_secs(24 * 3600))
            .unwrap_or(false);
        if old {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}
