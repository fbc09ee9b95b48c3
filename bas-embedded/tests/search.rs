#![allow(
    clippy::unwrap_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    clippy::panic
)] // tests fail by panicking
//! The search lands exactly where the thesis says, in f64 and in fixed point alike.
//!
//! A value V(s, a) = -(a - t)² (polynomial features (1, a, a²), weights (-t², 2t, -1)) has its
//! maximum at t; the search must end on the code nearest to t, and on code k exactly when
//! t is code k's value.
use bas_embedded::features::Features;
use bas_embedded::policy::{ActionAxis, StateAxis};
use bas_embedded::{
    num::input_from_f64, ActionSpace, Dimension, Fixed, Policy, PolicyParts, Search, F64,
};
use fixed::types::I16F16;

type P64 = Policy<F64, 1, 1, 8>;
type PFx = Policy<Fixed, 1, 1, 8>;

/// A 1-state, 1-action policy over `levels` codes whose V peaks at action coordinate
/// `t` ∈ [-1, 1].
fn peaked(levels: u32, t: f64, search: Search) -> P64 {
    let max_code = f64::from(levels - 1);
    let terms = [[0u8, 0], [0, 1], [0, 2]]
        .iter()
        .map(|e| e.iter().copied().collect())
        .collect();
    let weights = match search {
        Search::BinaryQ => unreachable!(),
        _ => [-t * t, 2.0 * t, -1.0].into_iter().collect(),
    };
    Policy::from_parts(PolicyParts {
        action: ActionSpace {
            dims: [Dimension::even(-1.0, 1.0, levels)].into_iter().collect(),
            schedule: bas_embedded::action::Schedule::Sequential,
        },
        search,
        state_len: 1,
        state_axes: [StateAxis {
            row: [0.0].into_iter().collect(),
            offset: 0.0,
            limit: 1.0,
        }]
        .into_iter()
        .collect(),
        action_axes: [ActionAxis {
            origin: -1.0,
            step: 2.0 / (2.0 * max_code),
        }]
        .into_iter()
        .collect(),
        features: Features::Poly { terms },
        weights,
        weight_exp: 0,
    })
    .unwrap()
}

/// Every code of every number of levels, powers of two or not (leaves at two depths): a
/// value peaked on code k's value ends the search on k. (A half's search point is the
/// middle of its codes, so the half holding k always has the nearer one.)
#[test]
fn every_code_is_reachable_in_f64_and_fixed_point() {
    for levels in (2..=70u32).chain([255, 256, 1000, 1023, 1025]) {
        let max_code = levels - 1;
        for code in 0..=max_code {
            let t = -1.0 + 2.0 * f64::from(code) / f64::from(max_code);
            let float = peaked(levels, t, Search::BinaryV);
            let fixed = PFx::quantise(&float).unwrap();
            let got_f = float.decide(&[0.0]).unwrap().codes[0];
            let got_x = fixed.decide_general(&[I16F16::ZERO]).unwrap().codes[0];
            assert_eq!(u32::from(got_f), code, "f64, {levels} levels");
            assert_eq!(u32::from(got_x), code, "fixed, {levels} levels");
            let value = float.action().dims[0].value(got_f).unwrap();
            assert!(
                (value - t).abs() < 1e-12,
                "code {code} lands on {value}, not {t}"
            );
        }
    }
}

#[test]
fn the_search_agrees_with_exhaustive_on_a_concave_value() {
    // A concave V has one peak, so binary search and exhaustive search must agree.
    for (i, t) in [-0.93, -0.4, 0.0, 0.11, 0.5, 0.77, 0.999]
        .into_iter()
        .enumerate()
    {
        let levels = 1 << (6 + i % 3);
        let bin = peaked(levels, t, Search::BinaryV);
        let exh = peaked(levels, t, Search::Exhaustive);
        assert_eq!(
            bin.decide(&[0.0]).unwrap(),
            exh.decide(&[0.0]).unwrap(),
            "t = {t}"
        );
        let fx = PFx::quantise(&exh).unwrap();
        assert_eq!(
            fx.decide_general(&[input_from_f64(0.0)]).unwrap(),
            exh.decide(&[0.0]).unwrap()
        );
    }
}

#[test]
fn ties_go_right() {
    // A flat V: every comparison ties, so the search goes right every time: the largest code.
    // Below a shallow leaf the leaf compares with itself, a tie that keeps it.
    for levels in [256, 1000, 5, 3] {
        let mut parts = peaked(levels, 0.0, Search::BinaryV).into_parts();
        parts.weights = [1.0, 0.0, 0.0].into_iter().collect();
        let p = Policy::from_parts(parts).unwrap();
        let top = (levels - 1) as u16;
        assert_eq!(p.decide(&[0.0]).unwrap().codes[0], top);
        assert_eq!(
            PFx::quantise(&p)
                .unwrap()
                .decide_general(&[I16F16::ZERO])
                .unwrap()
                .codes[0],
            top
        );
    }
}

#[test]
fn wrong_state_length_is_an_error_not_a_panic() {
    let p = PFx::quantise(&peaked(16, 0.2, Search::BinaryV)).unwrap();
    assert_eq!(
        p.decide_general(&[]),
        Err(bas_embedded::Error::StateLength {
            expected: 1,
            got: 0
        })
    );
}

#[test]
fn weights_at_power_of_two_boundaries_quantise() {
    // The blob-wide exponent must leave every weight within its bound (the constant
    // feature's 28 bits, the others' 23) even where log2 rounds at a power of two, and it is
    // the largest that does: the bound is met with less than a factor of 2 to spare.
    for k in -30..60 {
        for eps in [-1e-15, 0.0, 1e-15, 1e-9] {
            let big = 2f64.powi(k) * (1.0 + eps);
            for (weights, constant_rules) in [
                ([0.25 * big, big, -0.5 * big], false),
                ([64.0 * big, -0.5 * big, big], true),
            ] {
                let mut parts = peaked(16, 0.2, Search::BinaryV).into_parts();
                parts.weights = weights.into_iter().collect();
                let p = Policy::from_parts(parts).unwrap();
                let q = PFx::quantise(&p).unwrap_or_else(|e| panic!("2^{k}·(1{eps:+e}): {e}"));
                let raw: Vec<u32> = q.weights().iter().map(|w| w.unsigned_abs()).collect();
                assert!(raw[0] <= 1 << 28 && raw[1..].iter().all(|&w| w <= 1 << 23));
                let tight = if constant_rules {
                    raw[0] > 1 << 27
                } else {
                    raw[1] > 1 << 22
                };
                assert!(tight, "2^{k}·(1{eps:+e}): {raw:?} leaves a bit unused");
            }
        }
    }
}

#[test]
fn weights_beyond_their_bound_are_refused() {
    // What the Cortex-M0's products by halves compute exactly: 2^23 raw, the constant
    // feature's 2^28. A blob beyond either is refused on loading, naming the field.
    let q = PFx::quantise(&peaked(16, 0.2, Search::BinaryV)).unwrap();
    for (i, bound) in [(0usize, 1i32 << 28), (1, 1 << 23)] {
        for (raw, ok) in [
            (bound, true),
            (-bound, true),
            (bound + 1, false),
            (-bound - 1, false),
        ] {
            let mut parts = q.clone().into_parts();
            parts.weights[i] = raw;
            match Policy::from_parts(parts) {
                Ok(_) => assert!(ok, "weight {i} = {raw} accepted"),
                Err(bas_embedded::Error::Invalid(m)) => {
                    assert!(!ok && m.starts_with("weights:"), "weight {i} = {raw}: {m}")
                }
                Err(e) => panic!("weight {i} = {raw}: {e}"),
            }
        }
    }
}
