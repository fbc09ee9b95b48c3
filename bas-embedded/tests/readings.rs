//! Every reading gives a defined action: NaN, ±∞, values far outside the trained range and
//! the integer extremes of I16F16 never panic, always give codes within each dimension's
//! range, and follow the documented rule (crate docs, "Readings the controller was not
//! trained on"): a reading saturates to the nearest representable one (NaN reads as 0), and
//! each state coordinate saturates at the blob's limit — so a far-out reading acts like the
//! saturated one.
// Tests may panic and index: that is how they fail.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    clippy::too_many_arguments
)]
use std::sync::OnceLock;

use bas_embedded::features::Features;
use bas_embedded::num::{input_from_f32, input_from_f64};
use bas_embedded::policy::{ActionAxis, StateAxis};
use bas_embedded::{ActionSpace, Dimension, Fixed, Kernel, Policy, PolicyParts, Search, F64};
use fixed::types::I16F16;
use proptest::prelude::*;

type Any = Policy<Fixed, 8, 4, 512>;
type Parts = PolicyParts<F64, 8, 4, 512>;

fn grid(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| -1.0 + 2.0 * i as f64 / (n - 1) as f64)
        .collect()
}

/// Deterministic weights in [-1, 1] (a small LCG; the values only need to be varied).
fn weights(n: usize, seed: u64) -> Vec<f64> {
    let mut x = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((x >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        })
        .collect()
}

fn dims(spec: &[(f32, f32, u8)]) -> ActionSpace<4> {
    ActionSpace {
        dims: spec
            .iter()
            .map(|&(min, max, bits)| Dimension::even(min, max, 1 << bits))
            .collect(),
        schedule: bas_embedded::action::Schedule::Sequential,
    }
}

/// Action axes u / n_u for each dimension (as the trainer builds them, σ = 1).
fn action_axes(spec: &[(f32, f32, u8)], norm: &[f64]) -> heapless::Vec<ActionAxis<F64>, 4> {
    spec.iter()
        .zip(norm)
        .map(|(&(min, max, bits), n)| ActionAxis {
            origin: f64::from(min) / n,
            step: (f64::from(max) - f64::from(min)) / (2.0 * f64::from((1u32 << bits) - 1)) / n,
        })
        .collect()
}

/// The parts of an RBF policy (built into one, or changed first, by the caller).
fn rbf(
    rows: &[Vec<f64>],
    offsets: &[f64],
    limit: f64,
    acts: &[(f32, f32, u8)],
    norm: &[f64],
    centres: &[usize],
    kernel: Kernel,
    search: Search,
    seed: u64,
) -> Parts {
    let centres: heapless::Vec<heapless::Vec<f64, 8>, 6> = centres
        .iter()
        .map(|&n| grid(n).into_iter().collect())
        .collect();
    let w = rbf_weights(&centres, rows.len(), search, seed);
    let features = Features::Rbf { kernel, centres };
    PolicyParts {
        action: dims(acts),
        search,
        state_len: rows[0].len() as u8,
        state_axes: rows
            .iter()
            .zip(offsets)
            .map(|(r, &offset)| StateAxis {
                row: r.iter().copied().collect(),
                offset,
                limit,
            })
            .collect(),
        action_axes: action_axes(acts, norm),
        features,
        weights: w.into_iter().collect(),
        weight_exp: 0,
    }
}

/// Weights of a value that peaks where the action coordinates equal minus the mean state
/// coordinate (a "push back" controller), plus a little noise: a policy whose decisions
/// depend on the state, so that equal decisions mean something.
fn rbf_weights(
    centres: &[heapless::Vec<f64, 8>],
    state_axes: usize,
    search: Search,
    seed: u64,
) -> Vec<f64> {
    let (st, ac) = centres.split_at(state_axes);
    let cells = |axes: &[heapless::Vec<f64, 8>]| {
        let mut out = vec![Vec::new()];
        for axis in axes {
            out = out
                .iter()
                .flat_map(|p: &Vec<f64>| {
                    axis.iter().map(move |c| {
                        let mut q = p.clone();
                        q.push(*c);
                        q
                    })
                })
                .collect();
        }
        out
    };
    let mut w = vec![0.0];
    let mut q = vec![0.0];
    for s in cells(st) {
        let t = -s.iter().sum::<f64>() / s.len() as f64;
        for a in cells(ac) {
            let miss: f64 = a.iter().map(|x| x - t).sum();
            w.push(-a.iter().map(|x| (x - t).powi(2)).sum::<f64>());
            q.push(miss);
        }
    }
    let noise = weights(2 * w.len(), seed);
    let mut out = match search {
        // Decrease is worth more than increase while the search point is above target.
        Search::BinaryQ => q.iter().copied().chain(q.iter().map(|x| -x)).collect(),
        _ => w,
    };
    for (x, e) in out.iter_mut().zip(noise) {
        *x += 0.05 * e;
    }
    out
}

/// The double integrator's 12 terms over (p, v, a), identity projection, limit 1.25.
fn poly(search: Search, seed: u64) -> Parts {
    let terms = [
        [0, 0, 0],
        [1, 0, 0],
        [0, 1, 0],
        [0, 0, 1],
        [2, 0, 1],
        [0, 2, 1],
        [0, 0, 2],
        [1, 1, 0],
        [1, 0, 1],
        [0, 1, 1],
        [1, 0, 2],
        [0, 1, 2],
    ];
    let features = Features::Poly {
        terms: terms.iter().map(|t| t.iter().copied().collect()).collect(),
    };
    // V = -(a + p + v)² up to terms without a; Q: decrease while a + p + v > 0.
    let mut w: Vec<f64> = match search {
        Search::BinaryQ => [
            [0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [
                0.0, -1.0, -1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            ],
        ]
        .concat(),
        _ => vec![
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, -2.0, -2.0, 0.0, 0.0,
        ],
    };
    for (x, e) in w.iter_mut().zip(weights(24, seed)) {
        *x += 0.05 * e;
    }
    let acts = [(-1.0, 1.0, 8)];
    PolicyParts {
        action: dims(&acts),
        search,
        state_len: 2,
        state_axes: [[1.0, 0.0], [0.0, 1.0]]
            .iter()
            .map(|r| StateAxis {
                row: r.iter().copied().collect(),
                offset: 0.0,
                limit: 1.25,
            })
            .collect(),
        action_axes: action_axes(&acts, &[1.0]),
        features,
        weights: w.into_iter().collect(),
        weight_exp: 0,
    }
}

/// Policies of every shape the trainer makes: the pendulum's and the bicycle's RBF maps
/// (V and Q), two principal components, the Gaussian kernel, the double integrator's
/// polynomials, 16-bit resolution, the exhaustive and the discrete baselines.
fn policies() -> &'static [(&'static str, Any)] {
    static CELL: OnceLock<Vec<(&'static str, Any)>> = OnceLock::new();
    CELL.get_or_init(build_policies)
}

fn build_policies() -> Vec<(&'static str, Any)> {
    let pend = [(-50.0, 50.0, 8)];
    let bike = [(-2.0, 2.0, 8), (-0.02, 0.02, 8)];
    let row2 = vec![vec![3.1, 0.62]];
    let row4 = vec![vec![80.0, 4.0, -600.0, -25.0]];
    let list: Vec<(&str, Parts)> = vec![
        (
            "pendulum V",
            rbf(
                &row2,
                &[0.02],
                8.0,
                &pend,
                &[50.0],
                &[5, 6],
                Kernel::Thesis,
                Search::BinaryV,
                1,
            ),
        ),
        (
            "pendulum Q",
            rbf(
                &row2,
                &[-0.1],
                8.0,
                &pend,
                &[50.0],
                &[5, 6],
                Kernel::Thesis,
                Search::BinaryQ,
                67,
            ),
        ),
        (
            "pendulum, 16 bits, Gaussian",
            rbf(
                &row2,
                &[0.0],
                2.0,
                &[(-50.0, 50.0, 16)],
                &[50.0],
                &[5, 6],
                Kernel::Gaussian,
                Search::BinaryV,
                3,
            ),
        ),
        (
            "two components",
            rbf(
                &[vec![2.0, 0.5], vec![-0.4, 1.7]],
                &[0.3, -0.2],
                8.0,
                &pend,
                &[50.0],
                &[4, 3, 5],
                Kernel::Thesis,
                Search::BinaryV,
                4,
            ),
        ),
        (
            "bicycle V",
            rbf(
                &row4,
                &[0.01],
                8.0,
                &bike,
                &[2.0, 0.02],
                &[3, 3, 3],
                Kernel::Thesis,
                Search::BinaryV,
                5,
            ),
        ),
        (
            "exhaustive",
            rbf(
                &row2,
                &[0.0],
                8.0,
                &[(-50.0, 50.0, 6)],
                &[50.0],
                &[5, 6],
                Kernel::Thesis,
                Search::Exhaustive,
                6,
            ),
        ),
        ("double integrator Q", poly(Search::BinaryQ, 7)),
        ("double integrator V", poly(Search::BinaryV, 8)),
    ];
    let mut out: Vec<(&str, Any)> = list
        .into_iter()
        .map(|(name, p)| {
            (
                name,
                Any::quantise(&Policy::from_parts(p).unwrap()).unwrap(),
            )
        })
        .collect();
    // The coarse baseline: 3 actions, state-only features.
    let mut parts = rbf(
        &row2,
        &[0.0],
        8.0,
        &[(-50.0, 50.0, 2)],
        &[50.0],
        &[5],
        Kernel::Thesis,
        Search::Discrete { count: 3 },
        9,
    );
    parts.features = Features::Rbf {
        kernel: Kernel::Thesis,
        centres: [grid(5).into_iter().collect()].into_iter().collect(),
    };
    // Action k of (-50, 0, 50) N: -50 N for positive coordinates, +50 N for negative ones.
    let mut w = Vec::new();
    for k in [-1.0, 0.0, 1.0] {
        w.push(0.0);
        w.extend(grid(5).iter().map(|c: &f64| -k * c));
    }
    parts.weights = w.into_iter().collect();
    let discrete = Policy::from_parts(parts).unwrap();
    out.push(("discrete", Any::quantise(&discrete).unwrap()));
    out
}

fn check_codes(name: &str, p: &Any, state: &[I16F16]) -> Result<Vec<u16>, TestCaseError> {
    let a = p
        .decide_general(state)
        .map_err(|e| TestCaseError::fail(format!("{name}: decide refused {state:?}: {e}")))?;
    prop_assert_eq!(a.codes.len(), p.action().dims.len(), "{}", name);
    for (c, d) in a.codes.iter().zip(&p.action().dims) {
        let top = match p.search() {
            Search::Discrete { count } => u16::from(count) - 1,
            _ => d.max_code(),
        };
        prop_assert!(
            *c <= top,
            "{}: code {} above {} for {:?}",
            name,
            c,
            top,
            state
        );
    }
    Ok(a.codes.to_vec())
}

/// Readings of every kind: special values, the format's extremes, far out, near, anything.
fn reading() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MAX),
        Just(f64::MIN),
        Just(f64::MIN_POSITIVE),
        Just(I16F16::MAX.to_num::<f64>()),
        Just(I16F16::MIN.to_num::<f64>()),
        Just(32768.0),
        Just(-32769.0),
        Just(0.0),
        -1.0..1.0f64,
        -100.0..100.0f64,
        -1e6..1e6f64,
        any::<f64>(),
    ]
}

/// A state of `n` readings.
fn state(n: usize) -> impl Strategy<Value = Vec<f64>> {
    proptest::collection::vec(reading(), n)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    /// `decide` (both children in one pass) and `decide_with` (each child on its own, to
    /// report both values) decide alike, for any readings, on every policy shape.
    #[test]
    fn one_pass_and_two_pass_searches_agree(s in state(4), near in proptest::collection::vec(-3.0..3.0f64, 4)) {
        for (name, p) in policies() {
            let n = usize::from(p.state_len());
            for v in [&s, &near] {
                let x: Vec<I16F16> = v[..n].iter().map(|&r| input_from_f64(r)).collect();
                let fast = p.decide_general(&x).map_err(|e| TestCaseError::fail(format!("{name}: {e}")))?;
                let mut probes = 0usize;
                let slow = p
                    .decide_general_with(&x, |_| probes += 1)
                    .map_err(|e| TestCaseError::fail(format!("{name}: {e}")))?;
                prop_assert_eq!(fast.codes.to_vec(), slow.codes.to_vec(), "{}: {:?}", name, v);
            }
        }
    }

    /// Any f64 or f32 readings, converted as the crate docs say: a decision, in range.
    #[test]
    fn every_reading_gives_codes_in_range(s in state(4)) {
        for (name, p) in policies() {
            let n = usize::from(p.state_len());
            let x: Vec<I16F16> = s[..n].iter().map(|&v| input_from_f64(v)).collect();
            check_codes(name, p, &x)?;
            let y: Vec<I16F16> = s[..n].iter().map(|&v| input_from_f32(v as f32)).collect();
            check_codes(name, p, &y)?;
        }
    }

    /// Any bit pattern of the fixed-point input, the integer extremes included.
    #[test]
    fn every_raw_input_gives_codes_in_range(
        raw in proptest::collection::vec(
            prop_oneof![Just(i32::MIN), Just(i32::MAX), Just(0), Just(-1), any::<i32>()],
            4,
        )
    ) {
        for (name, p) in policies() {
            let n = usize::from(p.state_len());
            let x: Vec<I16F16> = raw[..n].iter().map(|&b| I16F16::from_bits(b)).collect();
            check_codes(name, p, &x)?;
        }
    }

    /// A reading beyond the format (|x| ≥ 32768, ±∞) acts exactly like the saturated reading
    /// I16F16::MAX / MIN, and NaN like 0.
    #[test]
    fn far_out_and_nan_readings_act_like_their_saturated_reading(
        s in state(4),
        i in 0usize..4,
        far in prop_oneof![Just(f64::INFINITY), 32768.0..1e300f64],
        negative in any::<bool>(),
    ) {
        for (name, p) in policies() {
            let n = usize::from(p.state_len());
            let i = i % n;
            let base: Vec<I16F16> = s[..n].iter().map(|&v| input_from_f64(v)).collect();
            let x = if negative { -far } else { far };
            let mut a = base.clone();
            a[i] = input_from_f64(x);
            let mut b = base.clone();
            b[i] = if negative { I16F16::MIN } else { I16F16::MAX };
            prop_assert_eq!(check_codes(name, p, &a)?, check_codes(name, p, &b)?, "{}", name);
            let mut c = base.clone();
            c[i] = input_from_f32(x as f32);
            prop_assert_eq!(check_codes(name, p, &c)?, check_codes(name, p, &b)?, "{}", name);
            let mut nan = base.clone();
            nan[i] = input_from_f64(f64::NAN);
            let mut zero = base;
            zero[i] = I16F16::ZERO;
            prop_assert_eq!(check_codes(name, p, &nan)?, check_codes(name, p, &zero)?, "{}", name);
        }
    }

    /// Far outside the trained range — where a state coordinate passes the blob's limit —
    /// the action is the one at the edge: every state whose coordinate is beyond +limit
    /// (or −limit) gets the same codes as the state on the axis just past the limit.
    #[test]
    fn states_beyond_the_limit_act_like_the_edge(
        dir in proptest::collection::vec(-1.0..1.0f64, 4),
        scale in 1.0..30000.0f64,
    ) {
        for (name, p) in policies() {
            if p.state_axes().len() != 1 {
                continue;
            }
            let n = usize::from(p.state_len());
            let axis = &p.state_axes()[0];
            let row: Vec<f64> = axis.row.iter().map(|c| c.to_num::<f64>()).collect();
            let offset: f64 = axis.offset.to_num();
            let limit: f64 = axis.limit.to_num();
            let coord = |s: &[f64]| row.iter().zip(s).map(|(c, x)| c * x).sum::<f64>() + offset;
            let s: Vec<f64> = dir[..n].iter().map(|d| d * scale).collect();
            let c = coord(&s);
            // Clear of the limit by more than the input rounding (half an I16F16 LSB per
            // reading, times its coefficient) can move either state's coordinate.
            let margin = 1e-3 + row.iter().map(|c| c.abs()).sum::<f64>() * 2f64.powi(-16);
            prop_assume!(c.abs() > limit + margin);
            let side = c.signum();
            let target = side * (limit + margin);
            let norm2: f64 = row.iter().map(|c| c * c).sum();
            let edge: Vec<f64> = row.iter().map(|r| r * (target - offset) / norm2).collect();
            prop_assert!((coord(&edge) - target).abs() < 1e-6);
            let fx = |v: &[f64]| v.iter().map(|&x| input_from_f64(x)).collect::<Vec<_>>();
            prop_assert_eq!(
                check_codes(name, p, &fx(&s))?,
                check_codes(name, p, &fx(&edge))?,
                "{}: state {:?} (coordinate {}) vs edge {:?}", name, s, c, edge
            );
        }
    }
}

/// The identity projection saturates per variable: a position far beyond 1.25 acts like 1.25.
#[test]
fn polynomial_coordinates_saturate_per_variable() {
    for (name, p) in policies() {
        if !matches!(p.features(), Features::Poly { .. }) {
            continue;
        }
        for v in [-3.0, -0.7, 0.0, 0.4, 2.0] {
            let edge = p
                .decide_general(&[input_from_f64(1.25), input_from_f64(v)])
                .unwrap();
            for far in [1.3, 10.0, 1e4, 1e9, f64::INFINITY] {
                let got = p
                    .decide_general(&[input_from_f64(far), input_from_f64(v)])
                    .unwrap();
                assert_eq!(got, edge, "{name}: p = {far}, v = {v}");
            }
        }
    }
}

/// A wrong number of readings is an error, not a panic or a guess.
#[test]
fn wrong_state_length_is_refused() {
    for (_, p) in policies() {
        let n = usize::from(p.state_len());
        for len in [0, n - 1, n + 1, 9] {
            let s = vec![I16F16::ZERO; len];
            assert!(
                matches!(
                    p.decide_general(&s),
                    Err(bas_embedded::Error::StateLength { got, .. }) if got == len
                ),
                "{len}"
            );
        }
    }
}

/// The policies above are not constant (else the equalities would prove nothing): across
/// states inside their range, each picks several different actions, and the two edges differ.
#[test]
fn the_test_policies_respond_to_the_state() {
    for (name, p) in policies() {
        let n = usize::from(p.state_len());
        let mut seen = std::collections::BTreeSet::new();
        for k in -40..=40 {
            let x = f64::from(k) / 10.0;
            let s: Vec<I16F16> = (0..n)
                .map(|i| input_from_f64(if i == 0 { x } else { x / 7.0 }))
                .collect();
            seen.insert(p.decide_general(&s).unwrap().codes.to_vec());
        }
        assert!(seen.len() >= 2, "{name}: {seen:?}");
        // The two saturated edges act differently.
        let far = |x: I16F16| p.decide_general(&vec![x; n]).unwrap();
        if p.state_axes().len() == 1 && n == 2 {
            assert_ne!(far(I16F16::MAX), far(I16F16::MIN), "{name}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    /// Every RBF feature of the general search is within `Controller::feature_error` of its
    /// f64 value (the bound the export report sums over a comparison's features), for any
    /// readings and search point.
    #[test]
    fn rbf_features_are_within_their_stated_error(s in state(4), hs in proptest::collection::vec(0u32..512, 4)) {
        for (name, p) in policies() {
            if !matches!(p.features(), Features::Rbf { .. }) {
                continue;
            }
            let mut buf = vec![0u8; 64 * 1024];
            let n = p.to_blob(&mut buf).unwrap();
            let controller = bas_embedded::AnyController::from_blob(&buf[..n]).unwrap();
            let float = p.dequantise();
            let len = usize::from(p.state_len());
            let x: Vec<I16F16> = s[..len].iter().map(|&v| input_from_f64(v)).collect();
            let xf: Vec<f64> = x.iter().map(|v| v.to_num()).collect();
            let h: Vec<u32> = p
                .action()
                .dims
                .iter()
                .zip(&hs)
                .map(|(d, &k)| k % (2 * u32::from(d.max_code()) + 1))
                .collect();
            let mut fx = vec![fixed::types::I2F30::ZERO; p.feature_len()];
            let mut ff = vec![0.0; p.feature_len()];
            p.features_at(&x, &h, &mut fx).unwrap();
            float.features_at(&xf, &h, &mut ff).unwrap();
            for (i, (a, b)) in fx.iter().zip(&ff).enumerate().skip(1) {
                let bound = controller.feature_error(*b).unwrap();
                prop_assert!(
                    (a.to_num::<f64>() - b).abs() <= bound,
                    "{}: feature {} is {} in fixed point, {} in f64 (bound {:e})",
                    name, i, a.to_num::<f64>(), b, bound
                );
            }
        }
    }
}
