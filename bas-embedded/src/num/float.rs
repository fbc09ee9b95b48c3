//! The reference instance of [`Arith`] in `f64`: what the trainer optimises.
use crate::kernel::Kernel;

use super::{Arith, COORD_MAX, T_MAX};

/// Reference arithmetic in `f64`: what the trainer optimises.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct F64;

impl Arith for F64 {
    type Input = f64;
    type Coef = f64;
    type Coord = f64;
    type Step = f64;
    type Sq = f64;
    type Feat = f64;
    type Weight = f64;
    type Value = f64;

    fn project(row: &[f64], s: &[f64], offset: f64, limit: f64) -> f64 {
        let x = row.iter().zip(s).fold(offset, |acc, (c, v)| acc + c * v);
        // NaN readings saturate like the fixed-point path (which reads NaN as 0).
        if x.is_nan() {
            0.0_f64.clamp(-limit, limit)
        } else {
            x.clamp(-limit, limit)
        }
    }
    fn point(origin: f64, step: f64, h: u32) -> f64 {
        origin + f64::from(h) * step
    }
    fn sq_dist(a: f64, c: f64) -> f64 {
        let d = a - c;
        (d * d).min(T_MAX)
    }
    fn coord_ok(c: f64) -> bool {
        c.abs() <= COORD_MAX
    }
    fn weight_ok(w: f64, _constant: bool) -> bool {
        w.is_finite()
    }
    fn sq_zero() -> f64 {
        0.0
    }
    fn add_sq(a: f64, b: f64) -> f64 {
        (a + b).min(T_MAX)
    }
    #[inline(always)]
    fn kernel_sum(kernel: Kernel, s: f64, a: f64) -> f64 {
        let t = s + a;
        match kernel {
            Kernel::Thesis => crate::kernel::thesis_f64(t),
            Kernel::Gaussian => libm::exp(-t / 2.0),
        }
    }
    fn one() -> f64 {
        1.0
    }
    fn coord_feat(c: f64) -> f64 {
        c
    }
    fn mul_feat(a: f64, b: f64) -> f64 {
        a * b
    }
    fn zero() -> f64 {
        0.0
    }
    fn mac(acc: f64, w: f64, f: f64) -> f64 {
        acc + w * f
    }
    fn left_mask(left: f64, right: f64) -> u32 {
        if left > right {
            u32::MAX
        } else {
            0
        }
    }
    fn ge_mask(candidate: f64, best: f64) -> u32 {
        if candidate >= best {
            u32::MAX
        } else {
            0
        }
    }
    fn select_value(mask: u32, a: f64, b: f64) -> f64 {
        if mask != 0 {
            a
        } else {
            b
        }
    }
    fn diff(a: f64, b: f64) -> f64 {
        a - b
    }
}
