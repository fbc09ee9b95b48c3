//! The controller as Cortex-M firmware under QEMU: the same decisions as the host for every
//! state of a golden trace, the same instruction count for every state, on Cortex-M3
//! (thumbv7m-none-eabi, lm3s6965evb) and Cortex-M0 (thumbv6m-none-eabi, microbit).
//!
//! These tests need `qemu-system-arm` and the two rustup targets; without them they fail and
//! say how to install them (`firmware-sim/setup-embedded.sh`). Every firmware build is a
//! release build whose panic handler is an undefined symbol, so a build that links is a
//! build with no panic path left.
use std::path::PathBuf;
use std::sync::OnceLock;

use bas_embedded::Kernel;
use bas_train::export::export;
use bas_train::plant::Domain;
use bas_train::train::{train_domain, Method, TrainConfig};
use firmware_sim::qemu::{self, QemuOptions, QemuReport, SearchArg, Target};

/// States per trace in these tests (the CLI's default is 1200).
const STATES: usize = 300;

fn require_tools(target: Target) {
    if let Err(e) = qemu::check_prerequisites(target) {
        panic!("cannot run the QEMU tests: {e:#}");
    }
}

/// A blob trained and exported once per test run.
fn blob(domain: Domain, kernel: Kernel, episodes: usize) -> PathBuf {
    let dir = qemu::firmware_target_dir().join("test-blobs");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!(
        "{:?}-{:?}-{episodes}-{}.bas",
        domain,
        kernel,
        std::process::id()
    ));
    if !path.exists() {
        let plant = domain.plant();
        let mut cfg = TrainConfig::thesis(domain, Method::BasLspi);
        cfg.kernel = kernel;
        let model = train_domain(domain, plant.as_ref(), episodes, 1, &cfg, vec![], |_| {})
            .expect("training");
        let (bytes, _) = export(&model).expect("export");
        std::fs::write(&path, bytes).unwrap();
    }
    path
}

fn pendulum() -> &'static PathBuf {
    static B: OnceLock<PathBuf> = OnceLock::new();
    B.get_or_init(|| blob(Domain::Pendulum, Kernel::Thesis, 300))
}

fn pendulum_gaussian() -> &'static PathBuf {
    static B: OnceLock<PathBuf> = OnceLock::new();
    B.get_or_init(|| blob(Domain::Pendulum, Kernel::Gaussian, 300))
}

fn bicycle() -> &'static PathBuf {
    static B: OnceLock<PathBuf> = OnceLock::new();
    B.get_or_init(|| blob(Domain::Bicycle, Kernel::Thesis, 50))
}

fn run(blob: &PathBuf, target: Target) -> QemuReport {
    require_tools(target);
    let mut opts = QemuOptions::new(blob, target);
    opts.states = STATES;
    qemu::run(&opts).unwrap_or_else(|e| panic!("firmware-sim qemu on {target:?}: {e:#}"))
}

fn check(r: &QemuReport) {
    // The exporter gives Gaussian grids their lattice tables: the fast path runs.
    assert_eq!(r.separable, r.kernel == "gaussian", "{r:?}");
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

#[test]
fn pendulum_on_cortex_m3_matches_the_host_in_constant_time() {
    check(&run(pendulum(), Target::Thumbv7m));
}

#[test]
fn pendulum_on_cortex_m0_matches_the_host_in_constant_time() {
    check(&run(pendulum(), Target::Thumbv6m));
}

#[test]
fn bicycle_on_cortex_m3_matches_the_host_in_constant_time() {
    check(&run(bicycle(), Target::Thumbv7m));
}

#[test]
fn bicycle_on_cortex_m0_matches_the_host_in_constant_time() {
    check(&run(bicycle(), Target::Thumbv6m));
}

#[test]
fn gaussian_pendulum_on_cortex_m3_matches_the_host_in_constant_time() {
    check(&run(pendulum_gaussian(), Target::Thumbv7m));
}

#[test]
fn gaussian_pendulum_on_cortex_m0_matches_the_host_in_constant_time() {
    check(&run(pendulum_gaussian(), Target::Thumbv6m));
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

#[test]
fn exhaustive_search_on_cortex_m3_matches_the_host() {
    exhaustive(Target::Thumbv7m);
}

/// 256 leaves per decision, about 780,000 instructions: within SysTick's 24-bit window.
#[test]
fn exhaustive_search_on_cortex_m0_matches_the_host_in_constant_time() {
    exhaustive(Target::Thumbv6m);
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
