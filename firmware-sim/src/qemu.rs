//! The controller as Cortex-M firmware under QEMU, checked against the host bit for bit.
//!
//! [`run`] does what `firmware-sim qemu` does:
//! 1. loads the blob and records a golden trace of states from closed-loop host runs of its
//!    plant (bas-train's `episode` with the blob's fixed-point controller), plus a few edge
//!    states (zero, saturated readings) — or, with [`QemuOptions::trace`], reads the user's
//!    states from a file in `bas-train act`'s line format and converts them as the firmware's
//!    rule says (saturation, NaN reads as 0);
//! 2. computes the host's fixed-point decision for every state of the trace
//!    (`bas_embedded::Controller::decide`, the decision `act` makes; bas-embedded, the same code
//!    the firmware runs);
//! 3. builds the firmware crate (`firmware-sim/firmware`, its own workspace) in release for
//!    the target with the blob embedded (`BAS_POLICY`), in the shared target directory
//!    `target/firmware`;
//! 4. runs it on QEMU (`lm3s6965evb` for thumbv7m, `microbit` for thumbv6m) with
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
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use bas_embedded::num::input_from_f64;
use bas_embedded::pwm::DutyScale;
use bas_embedded::{AnyController, AnyPolicy, DecisionPath, Features, Kernel, Search};
use bas_train::act::{answer_line, read_states};
use bas_train::eval::{closed_loop_states, load_controller};
use bas_train::plant::Domain;
use fixed::types::I16F16;
use serde::Serialize;

/// The two Cortex-M targets and their QEMU boards.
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
}

impl Target {
    /// The rustc target triple.
    pub fn triple(self) -> &'static str {
        match self {
            Target::Thumbv7m => "thumbv7m-none-eabi",
            Target::Thumbv6m => "thumbv6m-none-eabi",
        }
    }
    /// QEMU's `-machine` and `-cpu`.
    pub fn machine(self) -> (&'static str, &'static str) {
        match self {
            Target::Thumbv7m => ("lm3s6965evb", "cortex-m3"),
            Target::Thumbv6m => ("microbit", "cortex-m0"),
        }
    }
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
    /// Plant of the golden trace (with a user's trace: the `--domain` the blob's shape was
    /// checked against, if one was given).
    pub domain: String,
    /// The user's trace file, or none for the golden trace.
    pub trace_file: Option<String>,
    /// Kernel of the RBF features (or "poly").
    pub kernel: String,
    /// Search the firmware ran.
    pub search: String,
    /// The blob's decision path (`General`, `NodeTables`, `Factored`).
    pub decision_path: String,
    /// Decisions made on the target (one per trace state).
    pub decisions: usize,
    /// Decisions whose codes differ from the host's fixed-point decision.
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

/// Where this crate lives (the firmware crate is `firmware/` inside it).
fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The firmware crate.
pub fn firmware_dir() -> PathBuf {
    crate_dir().join("firmware")
}

/// The shared target directory of firmware builds (`target/firmware` of the workspace).
pub fn firmware_target_dir() -> PathBuf {
    crate_dir()
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(crate_dir)
        .join("target")
        .join("firmware")
}

/// Check that QEMU and the rustup target are installed; the error names the fix.
pub fn check_prerequisites(target: Target) -> Result<()> {
    let qemu = Command::new("qemu-system-arm")
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    if !matches!(qemu, Ok(s) if s.success()) {
        bail!(
            "qemu-system-arm is not installed: run firmware-sim/setup-embedded.sh \
             (or `apt-get update && apt-get install -y --no-install-recommends qemu-system-arm`)"
        );
    }
    let rustc = std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into());
    let out = Command::new(&rustc)
        .args(["--print", "target-libdir", "--target", target.triple()])
        .output()
        .with_context(|| format!("cannot run {}", PathBuf::from(&rustc).display()))?;
    let libdir = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    let has_core = std::fs::read_dir(&libdir)
        .map(|d| {
            d.flatten()
                .any(|e| e.file_name().to_string_lossy().starts_with("libcore-"))
        })
        .unwrap_or(false);
    if !out.status.success() || !has_core {
        bail!(
            "the Rust target {t} is not installed: run firmware-sim/setup-embedded.sh \
             (or `rustup target add thumbv7m-none-eabi thumbv6m-none-eabi`)",
            t = target.triple()
        );
    }
    Ok(())
}

/// The plant a blob was made for, from its shape.
pub fn infer_domain(policy: &AnyPolicy) -> Domain {
    match (
        policy.state_len(),
        policy.action().dims.len(),
        matches!(policy.features(), Features::Poly { .. }),
    ) {
        (4, _, _) => Domain::Bicycle,
        (2, 1, true) => Domain::DoubleIntegrator,
        _ => Domain::Pendulum,
    }
}

/// A golden trace: fixed-point states from closed-loop host runs of the blob's own
/// controller, `n` in all, the last few of them edge states.
pub fn golden_trace(
    controller: &AnyController<'_>,
    domain: Domain,
    n: usize,
    seed: u64,
) -> Vec<Vec<I16F16>> {
    let width = controller.state_len();
    let mut edges: Vec<Vec<I16F16>> = vec![
        vec![I16F16::ZERO; width],
        vec![I16F16::MAX; width],
        vec![I16F16::MIN; width],
        (0..width)
            .map(|i| if i % 2 == 0 { I16F16::MAX } else { I16F16::MIN })
            .collect(),
        (0..width)
            .map(|i| I16F16::from_bits(1 << (i % 4)))
            .collect(),
    ];
    edges.truncate(n);
    let want = n - edges.len();
    // Several episodes, so that the trace covers several starts: each gives at most a
    // quarter of it (an episode that balances would otherwise fill it alone).
    let mut trace: Vec<Vec<I16F16>> = closed_loop_states(controller, domain, want, seed, 4)
        .iter()
        .map(|s| s.iter().map(|&x| input_from_f64(x)).collect())
        .collect();
    trace.extend(edges);
    trace
}

/// The trace file the firmware reads: count, width, then the states' raw I16F16 bits.
fn trace_bytes(trace: &[Vec<I16F16>], width: usize) -> Vec<u8> {
    let mut b = Vec::with_capacity(8 + trace.len() * width * 4);
    b.extend_from_slice(&(trace.len() as u32).to_le_bytes());
    b.extend_from_slice(&(width as u32).to_le_bytes());
    for s in trace {
        for x in s {
            b.extend_from_slice(&x.to_bits().to_le_bytes());
        }
    }
    b
}

/// Serialises firmware builds: they share one target directory and one output path.
static BUILD_LOCK: Mutex<()> = Mutex::new(());

/// A lock file in the firmware target directory, for builds from other processes.
struct DirLock(PathBuf);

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

/// Cargo features of the firmware for a policy: only the kernel table (and the feature family)
/// it uses is linked.
fn firmware_features(controller: &AnyController<'_>) -> &'static str {
    let general = match controller.path() {
        DecisionPath::NodeTables => return "kernel-gaussian",
        DecisionPath::Factored => return "kernel-gaussian,factor-tables",
        _ => true,
    };
    match (&controller.policy().features(), general) {
        (
            Features::Rbf {
                kernel: Kernel::Thesis,
                ..
            },
            _,
        ) => "kernel-thesis,general-search",
        (
            Features::Rbf {
                kernel: Kernel::Gaussian,
                ..
            },
            _,
        ) => "kernel-gaussian,general-search",
        // Polynomial features read no kernel table: none is linked.
        _ => "poly,general-search",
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

/// Flash and static RAM of an ELF32 (little endian) from its loadable segments.
pub fn elf_footprint(elf: &[u8]) -> Result<(u64, u64)> {
    let u16_at = |o: usize| -> Result<u64> {
        let b = elf.get(o..o + 2).ok_or_else(|| anyhow!("ELF truncated"))?;
        Ok(u64::from(u16::from_le_bytes([b[0], b[1]])))
    };
    let u32_at = |o: usize| -> Result<u64> {
        let b = elf.get(o..o + 4).ok_or_else(|| anyhow!("ELF truncated"))?;
        Ok(u64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
    };
    if elf.get(0..5) != Some(b"\x7fELF\x01") {
        bail!("not an ELF32 file");
    }
    let phoff = u32_at(0x1C)? as usize;
    let phentsize = u16_at(0x2A)? as usize;
    let phnum = u16_at(0x2C)? as usize;
    let (mut flash, mut ram) = (0, 0);
    for i in 0..phnum {
        let p = phoff + i * phentsize;
        if u32_at(p)? != 1 {
            continue; // not PT_LOAD
        }
        let (vaddr, paddr, filesz, memsz) = (
            u32_at(p + 8)?,
            u32_at(p + 12)?,
            u32_at(p + 16)?,
            u32_at(p + 20)?,
        );
        if paddr < 0x2000_0000 {
            flash += filesz;
        }
        if vaddr >= 0x2000_0000 {
            ram += memsz;
        }
    }
    Ok((flash, ram))
}

/// What the firmware printed.
#[derive(Debug, Default)]
struct FirmwareOutput {
    cal: Vec<u64>,
    load_ticks: u64,
    decisions: Vec<(Vec<u16>, u16, u64)>,
    stack: u64,
    stack_decide: u64,
    end: Option<usize>,
}

fn parse_output(text: &str, dims: usize) -> Result<FirmwareOutput> {
    let mut out = FirmwareOutput::default();
    for line in text.lines() {
        let mut f = line.split_whitespace();
        let tag = f.next().unwrap_or("");
        // Numbers in hexadecimal (the firmware links no division routine to print decimal).
        let nums: Vec<u64> = f.filter_map(|x| u64::from_str_radix(x, 16).ok()).collect();
        match tag {
            "cal" if nums.len() == 4 => out.cal = nums,
            "load" if nums.len() == 1 => out.load_ticks = nums[0],
            "d" if nums.len() == dims + 2 => out.decisions.push((
                nums[..dims].iter().map(|&c| c as u16).collect(),
                nums[dims] as u16,
                nums[dims + 1],
            )),
            "mem" if nums.len() == 2 => {
                out.stack = nums[0];
                out.stack_decide = nums[1];
            }
            "end" if nums.len() == 1 => out.end = Some(nums[0] as usize),
            "err" => bail!("the firmware reported an error: {line}"),
            _ => {}
        }
    }
    if out.cal.len() != 4 {
        bail!("the firmware printed no calibration line; its output:\n{text}");
    }
    Ok(out)
}

/// Run QEMU on `elf` in `dir` (which holds `trace.bin`); returns its standard output.
fn run_qemu(elf: &Path, dir: &Path, target: Target, timeout: Duration) -> Result<String> {
    let (machine, cpu) = target.machine();
    let mut child = Command::new("qemu-system-arm")
        .current_dir(dir)
        .args(["-cpu", cpu, "-machine", machine, "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .args(["-icount", "shift=10", "-monitor", "none", "-serial", "none"])
        .arg("-kernel")
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("cannot start qemu-system-arm")?;
    let mut stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow!("no QEMU stdout"))?;
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stdout.read_to_string(&mut s);
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait()? {
            break st;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            bail!("QEMU did not finish within {} s", timeout.as_secs());
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let text = reader.join().unwrap_or_default();
    if !status.success() {
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        bail!(
            "QEMU exited with {status}; the firmware printed:\n{}\n{err}",
            text.lines().rev().take(5).collect::<Vec<_>>().join("\n")
        );
    }
    Ok(text)
}

/// Ticks per instruction: the calibration's ratio, snapped to a whole-kHz SysTick clock
/// (each instruction is 1.024 µs of virtual time with `-icount shift=10`) when it is within
/// 0.1 % of one, so that every count is exact.
fn ticks_per_instruction(cal: &[u64]) -> Result<f64> {
    let (short, long, instr) = (cal[1] as f64, cal[2] as f64, cal[3] as f64);
    if long <= short || instr <= 0.0 {
        bail!("the firmware's calibration is inconsistent: {cal:?}");
    }
    let raw = (long - short) / instr;
    let khz = (raw / 1.024e-3).round();
    let snapped = khz * 1.024e-3;
    Ok(if (snapped - raw).abs() < raw * 1e-3 {
        snapped
    } else {
        raw
    })
}

/// Build, run and compare; see the module docs.
pub fn run(opts: &QemuOptions) -> Result<QemuReport> {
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
    let expected: Vec<Vec<u16>> = trace
        .iter()
        .map(|s| {
            host.decide(s)
                .map(|a| a.codes.to_vec())
                .map_err(|e| anyhow!("the host refuses a trace state: {e}"))
        })
        .collect::<Result<_>>()?;

    let elf = run_dir.join("bas-firmware.elf");
    let t0 = Instant::now();
    build_firmware(&blob_path, firmware_features(&host), opts.target, &elf)?;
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
    let ratio = ticks_per_instruction(&out.cal)?;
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
        domain: domain
            .map_or("(none: the user's trace)", |d| d.plant().name())
            .to_string(),
        trace_file: opts.trace.as_ref().map(|p| p.display().to_string()),
        kernel: match &host.policy().features() {
            Features::Rbf { kernel, .. } => format!("{kernel:?}").to_lowercase(),
            Features::Poly { .. } => "poly".into(),
        },
        search: format!("{:?}", host.policy().search()).to_lowercase(),
        decision_path: format!("{:?}", host.path()),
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
