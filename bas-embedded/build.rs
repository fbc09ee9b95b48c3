#![allow(
    clippy::unwrap_used,
    clippy::arithmetic_side_effects,
    clippy::indexing_slicing,
    clippy::panic
)]
//! Generates the kernel tables (the pattern of quartiq's idsp: tables computed on the host
//! in f64, written to OUT_DIR and `include!`d, tested against f64 over a grid).
//!
//! Both RBF kernels are functions of the squared distance t = r² alone (in kernel units,
//! i.e. after the coordinates were divided by σ² for the thesis kernel or σ for the
//! Gaussian): thesis k(t) = exp(-√t / 2), Gaussian k(t) = exp(-t / 2). The table is indexed
//! like a small float: below 2^6 LSB every raw value has its own entry, above it each octave
//! [2^e, 2^(e+1)) has SEGMENTS linearly interpolated segments. That resolves the thesis
//! kernel's infinite slope at t = 0 without a runtime sqrt.
use std::fmt::Write as _;
use std::{env, fs, path::Path};

/// Fraction bits of the squared distance t (Q8.24, t < 128).
const T_FRAC: u32 = 24;
/// Segments per octave = 2^SEG_BITS.
const SEG_BITS: u32 = 5;
/// Fraction bits of a kernel value (Q2.30).
const K_FRAC: u32 = 30;

fn node(idx: u64) -> u64 {
    let seg = 1u64 << SEG_BITS;
    if idx < 2 * seg {
        idx
    } else {
        let s = idx / seg - 1;
        (seg + idx % seg) << s
    }
}

fn table(name: &str, k: impl Fn(f64) -> f64, out: &mut String) {
    let seg = 1u64 << SEG_BITS;
    // Top bit of t is at most 30 (t < 2^31): last index = seg*(30 - SEG_BITS) + 2*seg - 1, plus one.
    let len = seg * (30 - u64::from(SEG_BITS)) + 2 * seg + 1;
    writeln!(out, "/// Kernel `{name}` at the table's nodes, Q2.30.").unwrap();
    writeln!(out, "pub static {name}: [i32; {len}] = [").unwrap();
    for i in 0..len {
        let t = node(i) as f64 / f64::from(1u32 << T_FRAC);
        let v = (k(t) * f64::from(1u32 << K_FRAC)).round() as i64;
        write!(out, "{v},").unwrap();
        if i % 8 == 7 {
            out.push('\n');
        }
    }
    writeln!(out, "];").unwrap();
}

fn main() {
    let mut out = String::new();
    writeln!(out, "/// Segment bits per octave of the kernel tables.").unwrap();
    writeln!(out, "pub const SEG_BITS: u32 = {SEG_BITS};").unwrap();
    table("THESIS", |t| (-t.sqrt() / 2.0).exp(), &mut out);
    table("GAUSSIAN", |t| (-t / 2.0).exp(), &mut out);
    let dest = Path::new(&env::var("OUT_DIR").unwrap()).join("kernel_tables.rs");
    fs::write(dest, out).unwrap();
    // Cortex-M0 (ARMv6-M) has no CLZ instruction: use the branch-free bit scan there.
    println!("cargo:rustc-check-cfg=cfg(has_clz)");
    let target = env::var("TARGET").unwrap_or_default();
    if !target.starts_with("thumbv6m") {
        println!("cargo:rustc-cfg=has_clz");
    }
    println!("cargo:rerun-if-changed=build.rs");
}
