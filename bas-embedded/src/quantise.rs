//! From the trainer's `f64` policy to the microcontroller's fixed point.
//!
//! Every field is rounded to nearest; the weights get one blob-wide exponent chosen so the
//! largest weight uses 23 bits (the constant feature's may use 28). Anything that would not fit its format is refused with the
//! field's name rather than wrapped.
use fixed::types::{I12F20, I24F40, I8F24};

use crate::error::Error;
use crate::features::Features;
use crate::num::{weight_raw_max, Fixed, F64};
use crate::policy::{ActionAxis, Policy, StateAxis};

fn fit<T: fixed::traits::Fixed>(x: f64, field: &'static str) -> Result<T, Error> {
    if !x.is_finite() {
        return Err(Error::Invalid(field));
    }
    T::checked_from_num(x).ok_or(Error::Invalid(field))
}

/// The raw bound of weight `i` of `p`.
fn raw_max<A: crate::num::Arith, const S: usize, const D: usize, const F: usize>(
    p: &Policy<A, S, D, F>,
    i: usize,
) -> i32 {
    weight_raw_max(p.is_constant_weight(i))
}

/// The largest exponent e (within ±100) with round(w · 2^e) ≤ `max`, for w > 0.
fn largest_exp(w: f64, max: i32) -> i32 {
    let mut exp = (libm::floor(libm::log2(f64::from(max) / w)) as i32).clamp(-100, 100);
    // log2 may round either way at a power of two, and the raw weight is rounded too: step
    // down until the weight fits, then up while it still does.
    let fits = |e: i32| libm::round(w * libm::exp2(f64::from(e))) <= f64::from(max);
    while exp > -100 && !fits(exp) {
        exp = exp.saturating_sub(1);
    }
    while exp < 100 && fits(exp.saturating_add(1)) {
        exp = exp.saturating_add(1);
    }
    exp
}

impl<const S: usize, const D: usize, const F: usize> Policy<Fixed, S, D, F> {
    /// Quantise a trained `f64` policy.
    pub fn quantise(p: &Policy<F64, S, D, F>) -> Result<Self, Error> {
        p.validate()?;
        let mut state_axes = heapless::Vec::new();
        for a in &p.state_axes {
            let mut row = heapless::Vec::new();
            for c in &a.row {
                row.push(fit::<I12F20>(
                    *c,
                    "state_axes.row: coefficient beyond ±2048",
                )?)
                .map_err(|_| Error::Invalid("state_axes.row"))?;
            }
            if !(a.limit > 0.0 && a.limit <= 64.0) {
                return Err(Error::Invalid("state_axes.limit: not in (0, 64]"));
            }
            let axis = StateAxis {
                row,
                offset: fit::<I8F24>(a.offset.clamp(-100.0, 100.0), "state_axes.offset")?,
                limit: fit::<I8F24>(a.limit, "state_axes.limit")?,
            };
            state_axes
                .push(axis)
                .map_err(|_| Error::Invalid("state_axes"))?;
        }
        let mut action_axes = heapless::Vec::new();
        for (a, d) in p.action_axes.iter().zip(p.action.dims.iter()) {
            let last = a.origin + a.step * f64::from(2 * u32::from(d.max_code()));
            if a.origin.abs() > 64.0 || last.abs() > 64.0 {
                return Err(Error::Invalid("action_axes: coordinates beyond ±64"));
            }
            let axis = ActionAxis {
                origin: fit::<I8F24>(a.origin, "action_axes.origin")?,
                step: fit::<I24F40>(a.step, "action_axes.step")?,
            };
            action_axes
                .push(axis)
                .map_err(|_| Error::Invalid("action_axes"))?;
        }
        let features = match &p.features {
            Features::Rbf { kernel, centres } => {
                let mut out = heapless::Vec::new();
                for axis in centres {
                    let mut cs = heapless::Vec::new();
                    for c in axis {
                        cs.push(fit::<I8F24>(*c, "features.centres")?)
                            .map_err(|_| Error::Invalid("features.centres"))?;
                    }
                    out.push(cs)
                        .map_err(|_| Error::Invalid("features.centres"))?;
                }
                Features::Rbf {
                    kernel: *kernel,
                    centres: out,
                }
            }
            Features::Poly { terms } => {
                if p.state_axes.iter().any(|a| a.limit > 1.25) {
                    return Err(Error::Invalid(
                        "state_axes.limit: polynomial features need ≤ 1.25",
                    ));
                }
                Features::Poly {
                    terms: terms.clone(),
                }
            }
        };
        // One exponent for the blob: the largest with every weight within its bound, the
        // constant feature's weights within 2^28, the others within 2^23 (0 when every
        // weight is 0).
        let mut exp: Option<i32> = None;
        for (i, w) in p.weights.iter().enumerate() {
            if !w.is_finite() {
                return Err(Error::Invalid("weights: not finite"));
            }
            if *w != 0.0 {
                let e = largest_exp(w.abs(), raw_max(p, i));
                exp = Some(exp.map_or(e, |x| x.min(e)));
            }
        }
        let exp = exp.unwrap_or(0);
        let scale = libm::exp2(f64::from(exp));
        let mut weights = heapless::Vec::new();
        for (i, w) in p.weights.iter().enumerate() {
            let raw = libm::round(w * scale);
            if raw.abs() > f64::from(raw_max(p, i)) {
                return Err(Error::Invalid("weights: scaling overflow"));
            }
            weights
                .push(raw as i32)
                .map_err(|_| Error::Invalid("weights"))?;
        }
        let q = Policy {
            action: p.action.clone(),
            search: p.search,
            state_len: p.state_len,
            state_axes,
            action_axes,
            features,
            weights,
            weight_exp: i8::try_from(exp)
                .map_err(|_| Error::Invalid("weights: exponent beyond ±127"))?,
        };
        q.validate()?;
        Ok(q)
    }

    /// The fixed-point policy read back as `f64` numbers (what the blob really holds).
    pub fn dequantise(&self) -> Policy<F64, S, D, F> {
        let scale = libm::exp2(-f64::from(self.weight_exp));
        Policy {
            action: self.action.clone(),
            search: self.search,
            state_len: self.state_len,
            state_axes: self
                .state_axes
                .iter()
                .map(|a| StateAxis {
                    row: a.row.iter().map(|c| c.to_num()).collect(),
                    offset: a.offset.to_num(),
                    limit: a.limit.to_num(),
                })
                .collect(),
            action_axes: self
                .action_axes
                .iter()
                .map(|a| ActionAxis {
                    origin: a.origin.to_num(),
                    step: a.step.to_num(),
                })
                .collect(),
            features: match &self.features {
                Features::Rbf { kernel, centres } => Features::Rbf {
                    kernel: *kernel,
                    centres: centres
                        .iter()
                        .map(|cs| cs.iter().map(|c| c.to_num()).collect())
                        .collect(),
                },
                Features::Poly { terms } => Features::Poly {
                    terms: terms.clone(),
                },
            },
            weights: self.weights.iter().map(|w| f64::from(*w) * scale).collect(),
            weight_exp: 0,
        }
    }
}
