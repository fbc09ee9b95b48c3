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
//! Gaussian): thesis k(t) = exp(-√t / 2), Gaussian k(t) = exp(-t / 2) (the Gaussian is
//! evaluated as a power of two, see `EXP2` below; the rest of this is the thesis kernel's
//! table). The argument is the
//! raw sum t of two Q8.24 squared distances, a u32 (t < 256). The table is indexed like a
//! small float: with c = leading zeros of (t | 1) and u = t << c (top bit at 31), entry
//! `c · 32 + 64 - (u >> 26)` is the node at the start of the segment and the entry before it
//! the node at its end (the table runs from large t to small, so that the address is one
//! add and one subtract of shifted registers); every octave [2^e, 2^(e+1)) LSB has 32
//! segments, and below 2^6 LSB each raw value has its own node. That resolves the thesis
//! kernel's infinite slope at t = 0 without a runtime sqrt. Values are Q2.30 (u32) rounded to
//! 25 fraction bits (so that a segment's difference fits 19 bits once shifted down: the
//! Cortex-M0's interpolation); the f32 path reads a Q10.22 copy (`THESIS_F32`), whose nodes
//! are exact in f32.
use std::fmt::Write as _;
use std::{env, fs, path::Path};

/// Fraction bits of a squared distance (Q8.24).
const T_FRAC: u32 = 24;
/// Segments per octave = 2^SEG_BITS.
const SEG_BITS: u32 = 5;
/// Entries: 32 octaves of 32 from t = 2^32 down, then t = 0 (entries 1025..1056).
const LEN: usize = 32 * 32 + 32 + 1;
/// Nodes of the f64 twin's thesis table: raw t = 0 … 63, then 32 per octave from 2^6 to
/// 2^32 (26 octaves), and 2^32 itself.
const F64_NODES: usize = 64 + 26 * 32 + 1;

/// The raw t (LSB, may be fractional below 2^6) of entry `idx`.
fn node(idx: usize) -> f64 {
    if idx > 1024 {
        return 0.0; // entry 1056 is t = 0; 1025..1055 only ever serve as its (unweighted) end
    }
    // idx = c · 32 + 64 - i with c the leading zeros (−1 for t = 2^32) and i the top 6 bits.
    let c = (idx as i32 - 1).div_euclid(32);
    let i = 64 - (idx as i32 - 32 * c);
    f64::from(i) * 2f64.powi(31 - c - SEG_BITS as i32)
}

/// A kernel table: `k` at every node (k ≤ 1), rounded to `frac` fraction bits and stored in
/// `Q(32 - frac - shift).(frac + shift)`: shifted up by `shift`.
fn table(name: &str, frac: u32, shift: u32, k: impl Fn(f64) -> f64, out: &mut String) {
    let (int, all) = (32 - frac - shift, frac + shift);
    writeln!(
        out,
        "/// Kernel `{name}` at the table's nodes to {frac} fraction bits, Q{int}.{all}."
    )
    .unwrap();
    writeln!(out, "pub static {name}: [u32; {LEN}] = [").unwrap();
    for i in 0..LEN {
        let t = node(i) / f64::from(1u32 << T_FRAC);
        let v = ((k(t) * f64::from(1u32 << frac)).round() as u64) << shift;
        write!(out, "{v},").unwrap();
        if i % 8 == 7 {
            out.push('\n');
        }
    }
    writeln!(out, "];").unwrap();
}

fn main() {
    let mut out = String::new();
    writeln!(out, "/// Entries of a kernel table.").unwrap();
    writeln!(out, "pub const LEN: usize = {LEN};").unwrap();
    let thesis = |t: f64| (-t.sqrt() / 2.0).exp();
    table("THESIS", 25, 5, thesis, &mut out);
    table("THESIS_F32", 22, 0, thesis, &mut out);
    // The Gaussian needs no float-like index (it has no singular slope): exp(-t/2) =
    // 2^-(t·log2(e)/2), an integer shift and 2^-f for f in [0, 1), 128 interpolated segments.
    writeln!(out, "/// 2^(-i/128) for i = 0..=128, Q10.22.").unwrap();
    write!(out, "pub static EXP2: [u32; 129] = [").unwrap();
    for i in 0..=128u32 {
        let v = (2f64.powf(-f64::from(i) / 128.0) * f64::from(1u32 << 22)).round() as u64;
        write!(out, "{v},").unwrap();
    }
    writeln!(out, "];").unwrap();
    // Leading zeros of a byte (the last step of the Cortex-M0 bit scan); 7 for 0, so that
    // t = 0 normalises like (0 | 1).leading_zeros() = 31.
    writeln!(
        out,
        "/// Leading zeros of every byte value (7 for 0: see num.rs)."
    )
    .unwrap();
    write!(out, "pub static CLZ8: [u8; 256] = [").unwrap();
    for b in 0u32..256 {
        write!(out, "{},", (b as u8).leading_zeros().min(7)).unwrap();
    }
    writeln!(out, "];").unwrap();
    // The f64 twin's thesis kernel at the same nodes, ascending (raw t = 0..64, then 32 per
    // octave up to 2^32): computed with libm, as the firmware's crate computes every other
    // f64 value, and printed in the shortest form that reads back to the same bits.
    writeln!(
        out,
        "/// exp(-√t / 2) at the f64 twin's {F64_NODES} nodes, ascending (see kernel.rs)."
    )
    .unwrap();
    write!(out, "pub static THESIS_F64: [f64; {F64_NODES}] = [").unwrap();
    for i in 0..F64_NODES {
        let raw = if i < 64 {
            i as f64
        } else {
            let (octave, j) = ((i - 64) / 32, (i - 64) % 32);
            ((32 + j) as f64) * 2f64.powi(octave as i32 + 1)
        };
        let v = libm::exp(-libm::sqrt(raw / f64::from(1u32 << T_FRAC)) / 2.0);
        write!(out, "{v:?},").unwrap();
    }
    writeln!(out, "];").unwrap();
    let dest = Path::new(&env::var("OUT_DIR").unwrap()).join("kernel_tables.rs");
    fs::write(dest, out).unwrap();
    // The architecture, named as the cortex-m crate names it: ARMv6-M (Cortex-M0/M0+/M1)
    // and ARMv8-M Baseline (Cortex-M23) have no CLZ, no long multiply and no conditional
    // execution, so they take the branch-free forms written for them.
    println!("cargo:rustc-check-cfg=cfg(armv6m)");
    println!("cargo:rustc-check-cfg=cfg(armv8m_base)");
    let target = env::var("TARGET").unwrap_or_default();
    if target.starts_with("thumbv6m") {
        println!("cargo:rustc-cfg=armv6m");
    } else if target.starts_with("thumbv8m.base") {
        println!("cargo:rustc-cfg=armv8m_base");
    }
    println!("cargo:rerun-if-changed=build.rs");
}
