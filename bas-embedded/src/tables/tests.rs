//! The tables against f64, against each other, and in the blob.
use super::decide::{dot_halves, dot_long};
use super::*;
use crate::action::{ActionSpace, Dimension};
use crate::policy::{ActionAxis, StateAxis};
use crate::{AnyPolicy, F64};
use fixed::types::{I12F20, I24F40};

/// A pendulum-shaped Gaussian policy: 1 state coordinate with 5 centres, 1 action of 8
/// bits on [-1, 1] with 6 centres (on the lattice), weights as LSPI makes them (large,
/// cancelling).
fn policy(seed: u64, dims: usize) -> AnyPolicy {
    policy_scaled(seed, dims, 8_000_000.0)
}

/// [`policy`] with raw weights up to `amplitude` in magnitude.
fn policy_scaled(seed: u64, dims: usize, amplitude: f64) -> AnyPolicy {
    policy_levels(seed, dims, amplitude, if dims == 1 { 256 } else { 64 })
}

/// [`policy_scaled`] with `levels` codes in every dimension.
fn policy_levels(seed: u64, dims: usize, amplitude: f64, levels: u32) -> AnyPolicy {
    let mut x = seed;
    let mut rnd = move || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((x >> 33) as f64 / (1u64 << 31) as f64) * 2.0 - 1.0
    };
    let grid = |n: usize| -> heapless::Vec<I8F24, MAX_CENTRES> {
        (0..n)
            .map(|i| I8F24::from_num(-1.0 + 2.0 * i as f64 / (n - 1) as f64))
            .collect()
    };
    let max_code = f64::from(levels - 1);
    let n_action = if dims == 1 { 6 } else { 3 };
    let mut centres: heapless::Vec<_, 6> = [grid(5)].into_iter().collect();
    for _ in 0..dims {
        let _ = centres.push(grid(n_action));
    }
    let n_w = 1 + 5 * n_action.pow(dims as u32);
    AnyPolicy {
        action: ActionSpace {
            dims: (0..dims)
                .map(|_| Dimension::even(-50.0, 50.0, levels))
                .collect(),
            schedule: crate::action::Schedule::Sequential,
        },
        search: Search::BinaryV,
        state_len: 2,
        state_axes: [StateAxis {
            row: [0.8, 0.2].iter().map(|&c| I12F20::from_num(c)).collect(),
            offset: I8F24::ZERO,
            limit: I8F24::from_num(8),
        }]
        .into_iter()
        .collect(),
        action_axes: (0..dims)
            .map(|_| ActionAxis {
                origin: I8F24::from_num(-1),
                step: I24F40::from_num(1.0 / max_code),
            })
            .collect(),
        features: Features::Rbf {
            kernel: Kernel::Gaussian,
            centres,
        },
        weights: (0..n_w).map(|_| (rnd() * amplitude) as i32).collect(),
        weight_exp: 16,
    }
}

/// [`policy`] with an interior maximum over the action that moves with the state
/// (w_ij = A (1 - 2 (a_j - 0.6 s_i)²) plus noise), so that the deep levels compare
/// nearly equal values, as a learned controller's do.
fn policy_peaked(seed: u64) -> AnyPolicy {
    peaked_weights(policy(seed, 1))
}

/// [`policy_peaked`]'s weights on a one-dimensional policy `p` of any levels.
fn peaked_weights(mut p: AnyPolicy) -> AnyPolicy {
    let grid = |n: usize, i: usize| -1.0 + 2.0 * i as f64 / (n - 1) as f64;
    let noise = p.weights.clone();
    for i in 0..5 {
        for j in 0..6 {
            let (s, a) = (grid(5, i), grid(6, j));
            // |1 - 2 (a - 0.6 s)²| ≤ 4.12: within the weights' 2^23.
            let w = 2e6 * (1.0 - 2.0 * (a - 0.6 * s).powi(2));
            p.weights[1 + i * 6 + j] = w as i32 + noise[1 + i * 6 + j] / 12_800;
        }
    }
    p
}

fn blob(p: &AnyPolicy) -> std::vec::Vec<u8> {
    blob_with(p, MAX_NODE_TABLE_BYTES)
}

/// A blob with at most `node_bytes` of node tables.
fn blob_with(p: &AnyPolicy, node_bytes: usize) -> std::vec::Vec<u8> {
    let mut buf = vec![0u8; 64 * 1024];
    let n = p
        .to_blob_with_node_bytes(&[], node_bytes, &mut buf)
        .unwrap();
    buf.truncate(n);
    buf
}

/// The states the tests sweep (both coordinates over their ranges and past them).
fn states(n: usize) -> impl Iterator<Item = [I16F16; 2]> {
    (0..n).map(move |k| {
        [
            I16F16::from_num((k as f64 / n as f64 * 6.6 - 3.3) * 0.9),
            I16F16::from_num((k as f64 / 17.0) % 5.0 - 2.5),
        ]
    })
}

/// `V(l) - V(r)` of the dequantised policy in f64 at the node `here` (one dimension).
/// `V(l) - V(r)` in f64 for children at the points `l` and `r` (half-codes).
fn f64_diff(float: &crate::AnyPolicyF64, s: &[I16F16; 2], l: u32, r: u32) -> f64 {
    let sf: std::vec::Vec<f64> = s.iter().map(|x| x.to_num()).collect();
    let v = |h: u32| F64::zero() + float.value_at(&sf, &[h], 0).unwrap();
    v(l) - v(r)
}

/// Σ|w| of a policy, w_0 left out (the scale of every error bound here).
fn sum_w(float: &crate::AnyPolicyF64) -> f64 {
    float.weights.iter().skip(1).map(|w| w.abs()).sum()
}

/// The pendulum's shape (1 state axis, 5 cells; 8 bits, 6 action centres): node tables
/// for all 255 nodes (3.8 KB, no factor table), found and checked when the blob loads;
/// altered entries and an older layout are refused; a blob without tables decides as
/// before.
#[test]
fn tables_travel_in_the_blob() {
    let p = policy(1, 1);
    let b = blob(&p);
    let loaded = AnyPolicy::from_blob(&b).unwrap();
    assert_eq!(loaded, p);
    let h = Header::read(&b).unwrap();
    // Header, dimension 0 (6 offsets, K = 0), node section header, 255 × 5 entries.
    // (The node section: levels, tag, cells, two zeros, one shift per level.)
    let node_at = 8 + 4 + 2 * 6 + 8 + 8;
    assert_eq!(usize::from(h.trailer_len), node_at + 255 * 5 * 3);
    let lat = Tables::from_blob(&b, &loaded).unwrap().expect("tables");
    assert_eq!((lat.n_dims, lat.node_levels, lat.node_cells), (1, 8, 5));
    assert!(lat.dims[0].table().is_empty());
    assert!(lat.tables_every_level(&p.action.dims[0]));
    assert_eq!(
        lat.to_string(),
        "node tables for the top 8 level(s), 5 state cell(s) a node (3825 bytes); \
         dimension 0: 6 centres, no factor table (not needed)"
    );
    let trailer = h.trailer(&b).to_vec();
    let mut buf = vec![0u8; 16384];
    // One entry off by one (with a valid CRC): the layout reads, the values do not verify.
    let mut wrong = trailer.clone();
    wrong[node_at + 3 * 77] ^= 1;
    let n = p.to_blob_parts(&[], &wrong, &mut buf).unwrap();
    let mut l = Tables::EMPTY;
    assert_eq!(l.read(&buf[..n], &p), Ok(true));
    assert_eq!(
        l.verify(&p),
        Err(Error::Invalid("trailer: tables are not the policy's"))
    );
    assert!(Tables::from_blob(&buf[..n], &p).is_err());
    // The previous layout (tag 0 after the level count) is named as such.
    let mut old = trailer.clone();
    old[node_at - 14] = 1;
    let n = p.to_blob_parts(&[], &old, &mut buf).unwrap();
    assert_eq!(
        Tables::from_blob(&buf[..n], &p),
        Err(Error::Invalid(
            "trailer: tables of another layout (export the model again)"
        ))
    );
    // Too few node levels for a dimension without its factor table.
    let mut short = trailer.clone();
    short[node_at - 16] = 7;
    short.remove(node_at - 1);
    short.truncate(node_at - 1 + 127 * 5 * 3);
    let n = p.to_blob_parts(&[], &short, &mut buf).unwrap();
    assert!(Tables::from_blob(&buf[..n], &p).is_err());
    let mut plain = vec![0u8; 4096];
    let n = p.to_blob(&mut plain).unwrap();
    assert!(Tables::from_blob(&plain[..n], &p).unwrap().is_none());
    // A thesis-kernel policy gets no tables.
    let mut t = p.clone();
    t.features = match t.features {
        Features::Rbf { centres, .. } => Features::Rbf {
            kernel: Kernel::Thesis,
            centres,
        },
        f => f,
    };
    assert_eq!(Header::read(&blob(&t)).unwrap().trailer_len, 0);
    // Every flipped trailer bit is caught by the CRC.
    let mut bad = b.clone();
    let at = b.len() - 100;
    bad[at] ^= 1;
    assert!(matches!(
        AnyPolicy::from_blob(&bad),
        Err(Error::BadChecksum { .. })
    ));
}

/// A node table's difference against f64 (the dequantised policy's `V(l) - V(r)`), on
/// every node of the top 6 levels for many states, for random weights (LSPI-like and at
/// the i32 extremes) and a peaked policy: |error| ≤ 1e-6 · Σ|w| — the state factors'
/// error (the Gaussian's, ≤ 3.9e-6 a factor, times |b_i| ≤ Σ_j |w_ij| |Δa_j|) and the
/// tables' rounding (half a unit of 2^-22 of their level's largest row) add up to it.
#[test]
fn node_diffs_are_within_the_bound_of_f64() {
    for (seed, what, p) in error_policies() {
        let float = p.dequantise();
        let mut worst = 0.0f64;
        node_diff_errors(&p, 6, 150, |_, fast, exact| {
            worst = worst.max((fast - exact).abs() / sum_w(&float));
        });
        println!("seed {seed}, {what}: worst error {worst:e} of Σ|w|");
        assert!(worst <= 1e-6, "seed {seed}: worst error {worst:e} of Σ|w|");
    }
}

/// The bound the export report classifies disagreements by
/// ([`Controller::comparison_bound`](crate::Controller::comparison_bound)) holds: on every node
/// of all 8 levels, for many states and the three policies above, the node table's
/// difference is within its level's bound of the f64 one (same weights, same readings).
#[cfg(feature = "host")]
#[test]
fn node_diffs_are_within_the_controllers_bound() {
    for (seed, _, p) in error_policies() {
        let b = blob(&p);
        let controller = crate::AnyController::from_blob(&b).unwrap();
        let mut worst = 0.0f64;
        node_diff_errors(&p, 8, 100, |node, fast, exact| {
            let bound = controller.comparison_bound(0, node_level(node) as u32 + 1);
            assert!(
                (fast - exact).abs() <= bound,
                "seed {seed}, node {node}: error {:e} above the bound {bound:e}",
                (fast - exact).abs()
            );
            worst = worst.max((fast - exact).abs() / bound);
        });
        println!("seed {seed}: the largest error is {worst:.3} of its level's bound");
    }
}

/// The policies the node-difference tests sweep: random weights (LSPI-like and at the
/// validated bound) and a peaked policy, with their seed and a label.
fn error_policies() -> [(u64, std::string::String, AnyPolicy); 3] {
    [
        (1, "|w| ≤ 8e6".into(), policy_scaled(1, 1, 8e6)),
        (2, "peaked".into(), policy_peaked(2)),
        (
            3,
            "|w| ≤ 2^23".into(),
            policy_scaled(3, 1, f64::from(1 << 23)),
        ),
    ]
}

/// `visit(node, fast, exact)` for every node of the top `levels` levels and `n` states:
/// the node table's `V(l) - V(r)` in value units and the dequantised policy's in f64 (the
/// same readings).
fn node_diff_errors(p: &AnyPolicy, levels: u32, n: usize, mut visit: impl FnMut(usize, f64, f64)) {
    let b = blob(p);
    let lat = Tables::from_blob(&b, p).unwrap().unwrap();
    let float = p.dequantise();
    // Entries in units of 2^(q - 30) raw weights (q per level), factors in Q10.22.
    let scale = |node: usize| {
        let q = lat.node_shifts[node_level(node)];
        libm::exp2(f64::from(q) - 52.0 - f64::from(p.weight_exp))
    };
    let dim = &p.action.dims[0];
    for s in states(n) {
        let mut terms = StateTerms::<Fixed, 512>::new();
        p.state_factors(&mut terms, &s);
        let k: std::vec::Vec<I8F24> = terms.sums().to_vec();
        let mut node = 0;
        for_each_node(dim, levels, |l, r| {
            visit(
                node,
                lat.node_diff(node, &k) as f64 * scale(node),
                f64_diff(&float, &s, l, r),
            );
            node += 1;
        });
    }
}

/// The Cortex-M0 dot product (two 32-bit multiplies a term) equals the long one, on
/// rows as the reader admits them (magnitudes summing to at most 2^30: the extremes and
/// a pseudo-random sweep) and factors over 0..=2^22.
#[test]
fn dot_by_halves_is_exact() {
    let mut x = 7u64;
    let mut next = move || {
        x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        (x >> 32) as u32
    };
    let edges = [
        -(1 << 22),
        -(1 << 22) + 1,
        -65536,
        -1,
        0,
        1,
        65535,
        65536,
        1 << 22,
    ];
    let mut checked = 0;
    for round in 0..40_000 {
        let n = 1 + round % 9;
        let e: std::vec::Vec<([u8; 2], u8)> = (0..n)
            .map(|i| {
                let v = if round < 100 {
                    edges[(round + i) % 9]
                } else {
                    (next() as i32) >> (9 + round % 5)
                };
                let b = v.to_le_bytes();
                assert_eq!(entry24([b[0], b[1]], b[2]), v);
                ([b[0], b[1]], b[2])
            })
            .collect();
        let lo: std::vec::Vec<[u8; 2]> = e.iter().map(|x| x.0).collect();
        let hi: std::vec::Vec<u8> = e.iter().map(|x| x.1).collect();
        let k: std::vec::Vec<I8F24> = (0..n)
            .map(|i| {
                let v = match (round + 3 * i) % 4 {
                    0 => 0,
                    1 => 1 << 22,
                    _ => next() % ((1 << 22) + 1),
                };
                I8F24::from_bits(v as i32)
            })
            .collect();
        let sum: u64 = e
            .iter()
            .map(|b| u64::from(entry24(b.0, b.1).unsigned_abs()))
            .sum();
        if sum <= NODE_ROW_LIMIT {
            let (h, l) = (dot_halves(&lo, &hi, &k), dot_long(&lo, &hi, &k));
            assert_eq!(h, l, "{e:?} · {k:?}");
            checked += 1;
        }
    }
    assert!(checked > 10_000, "{checked} rows within the limit");
}

/// Two state coordinates (a 2 × 2 grid of state cells, the cells a product of both axes'
/// distances): the tables still cover every level (255 × 4 entries), `decide_node_tables`
/// takes its general branch and decides exactly as the general path on the same
/// tables, and the tables verify.
#[test]
fn two_state_axes_decide_through_the_tables() {
    let mut p = policy(5, 1);
    let axis = |a: f64, b: f64| StateAxis {
        row: [a, b].iter().map(|&c| I12F20::from_num(c)).collect(),
        offset: I8F24::ZERO,
        limit: I8F24::from_num(8),
    };
    p.state_axes = [axis(0.8, 0.2), axis(-0.3, 0.9)].into_iter().collect();
    let two = |lo: f64, hi: f64| -> heapless::Vec<I8F24, MAX_CENTRES> {
        [lo, hi].iter().map(|&c| I8F24::from_num(c)).collect()
    };
    let action = match &p.features {
        Features::Rbf { centres, .. } => centres[1].clone(),
        _ => unreachable!(),
    };
    p.features = Features::Rbf {
        kernel: Kernel::Gaussian,
        centres: [two(-1.0, 1.0), two(-0.5, 0.5), action]
            .into_iter()
            .collect(),
    };
    p.weights.truncate(1 + 4 * 6);
    p.validate().unwrap();
    let b = blob(&p);
    let lat = Tables::from_blob(&b, &p).unwrap().unwrap();
    assert_eq!((lat.node_levels, lat.node_cells), (8, 4));
    let mut codes = std::collections::BTreeSet::new();
    for s in states(1000) {
        let a = p.decide_node_tables(&lat, &s).unwrap();
        assert_eq!(p.decide_factored_levels(&lat, 1, &s), a, "{s:?}");
        codes.insert(a.codes[0]);
    }
    assert!(codes.len() > 20, "{} distinct codes", codes.len());
}

/// Node tables of every level, of the top 4 levels, or none (factor tables only): the
/// three blobs decide alike except at near-ties — wherever two decisions part, the f64
/// difference at the node where they part is within twice the bound of
/// [`node_diffs_are_within_the_bound_of_f64`] — and the direct path
/// ([`Policy::decide_node_tables`]) decides exactly as the general one on the same tables.
#[test]
fn tabled_levels_decide_as_the_factor_path_up_to_near_ties() {
    for seed in 1..=4 {
        let p = if seed % 2 == 0 {
            policy_peaked(seed)
        } else {
            policy(seed, 1)
        };
        let float = p.dequantise();
        let tie = 2.0 * 4e-6 * sum_w(&float);
        let full = blob(&p);
        let part = blob_with(&p, 15 * 5 * 4);
        let none = blob_with(&p, 0);
        let lf = Tables::from_blob(&full, &p).unwrap().unwrap();
        let lp = Tables::from_blob(&part, &p).unwrap().unwrap();
        let ln = Tables::from_blob(&none, &p).unwrap().unwrap();
        assert_eq!((lf.node_levels, lp.node_levels, ln.node_levels), (8, 4, 0));
        assert_eq!(lp.dims[0].table().len(), 511);
        assert!(p.decide_node_tables(&lp, &[I16F16::ZERO; 2]).is_err());
        let dim = p.action.dims[0];
        let (mut parted, mut n) = (0, 0);
        for s in states(1500) {
            let a = p.decide_factored(&lf, &s).unwrap().codes[0];
            assert_eq!(p.decide_factored_levels(&lf, 1, &s).codes[0], a);
            for other in [&lp, &ln] {
                let b = p.decide_factored(other, &s).unwrap().codes[0];
                n += 1;
                if a == b {
                    continue;
                }
                parted += 1;
                // Walk down to the node where the two codes part.
                let mut here = crate::action::Node::root(&dim);
                loop {
                    let (l, r) = here.children();
                    let (ga, gb) = (a >= r.code(), b >= r.code());
                    if ga != gb {
                        let d = f64_diff(&float, &s, l.point(), r.point());
                        assert!(
                            d.abs() <= tie,
                            "seed {seed} {s:?}: {a} vs {b}, f64 diff {d:e}"
                        );
                        break;
                    }
                    here = if ga { r } else { l };
                }
            }
        }
        let mut codes: std::vec::Vec<u16> = states(1500)
            .map(|s| p.decide_factored(&lf, &s).unwrap().codes[0])
            .collect();
        codes.sort_unstable();
        codes.dedup();
        // Not a sweep that ends at the range's edges: the deep levels are exercised.
        assert!(
            codes.len() > 50,
            "seed {seed}: {} distinct codes",
            codes.len()
        );
        println!(
            "seed {seed}: {parted} of {n} decisions part, all at near-ties; {} distinct codes",
            codes.len()
        );
    }
}

/// The factor path's values against f64 (the dequantised policy, V - w_0), on every
/// node of many states: |error| ≤ 2e-6 · Σ|w| (measured ≤ 1.1e-6) — the Gaussian's 3.9e-6
/// on the state factors dominates; the factor tables are exact to 1e-9.
#[test]
fn factor_values_are_within_the_bound_of_f64() {
    for (seed, dims) in [(1, 1), (2, 1), (3, 2)] {
        let p = policy(seed, dims);
        let b = blob_with(&p, 0);
        let lat = Tables::from_blob(&b, &p).unwrap().unwrap();
        assert_eq!(lat.node_levels, 0);
        let float = p.dequantise();
        let scale = libm::exp2(f64::from(lat.shift) - 60.0 - f64::from(p.weight_exp));
        let mut worst = 0.0f64;
        for k in 0..200 {
            let s = [
                I16F16::from_num((k as f64 / 40.0 - 2.5) * 0.7),
                I16F16::from_num(k as f64 / 23.0 % 3.0 - 1.5),
            ];
            let sf: std::vec::Vec<f64> = s.iter().map(|x| x.to_num()).collect();
            let mut terms = StateTerms::<Fixed, 512>::new();
            p.state_factors(&mut terms, &s);
            let na = lat
                .dims
                .iter()
                .take(lat.n_dims)
                .map(|d| d.centres)
                .product::<usize>();
            let mut c = vec![0i64; na];
            for (i, g) in terms.sums().iter().enumerate() {
                let g = i64::from(g.to_bits()) << 8;
                for (j, cj) in c.iter_mut().enumerate() {
                    *cj += i64::from(p.weights[1 + i * na + j]) * g;
                }
            }
            let c: std::vec::Vec<I8F24> = c
                .iter()
                .map(|x| I8F24::from_bits((x >> lat.shift) as i32))
                .collect();
            let top = 2 * u32::from(p.action.dims[0].max_code());
            for hh in (0..=top).step_by(7) {
                let h: std::vec::Vec<u32> = (0..dims)
                    .map(|d| (hh * (d as u32 + 1)) % (top + 1))
                    .collect();
                let fast = p.factored_value(&lat, &c, &h) as f64 * scale;
                let exact = F64::zero() + float.value_at(&sf, &h, 0).unwrap() - float.weights[0];
                worst = worst.max((fast - exact).abs() / sum_w(&float));
            }
        }
        println!("seed {seed}, {dims} action dimension(s): worst error {worst:e} of Σ|w|");
        assert!(worst <= 2e-6, "seed {seed}: worst error {worst:e} of Σ|w|");
    }
}

/// Host decisions through the tables never panic and stay in range; how often they
/// equal the generic fixed-point path's is printed (they round differently).
#[test]
fn fast_decisions_are_codes_in_range() {
    for dims in [1, 2] {
        let p = policy(1, dims);
        let b = blob(&p);
        let lat = Tables::from_blob(&b, &p).unwrap().unwrap();
        let mut same = 0;
        for s in states(500) {
            let a = p.decide_with_tables(Some(&lat), &s).unwrap();
            let g = p.decide_general(&s).unwrap();
            same += usize::from(a == g);
            for (c, d) in a.codes.iter().zip(&p.action.dims) {
                assert!(*c <= d.max_code());
            }
        }
        println!("{dims} dimension(s): tables = generic fixed-point path on {same} of 500 states");
        assert_eq!(
            p.decide_with_tables(Some(&lat), &[I16F16::ZERO]),
            Err(Error::StateLength {
                expected: 2,
                got: 1
            })
        );
    }
}

/// `V(left) - V(right)` in f64 at the comparison where the searches for `a` and `b` part
/// (the schedule's order, shallow leaves skipped); `None` if they never part.
fn parting_diff(float: &crate::AnyPolicyF64, s: &[I16F16; 2], a: &[u16], b: &[u16]) -> Option<f64> {
    let sf: std::vec::Vec<f64> = s.iter().map(|x| x.to_num()).collect();
    let dims = &float.action.dims;
    let mut node: std::vec::Vec<crate::action::Node> =
        dims.iter().map(crate::action::Node::root).collect();
    let mut h: std::vec::Vec<u32> = node.iter().map(|n| n.point()).collect();
    for (j, _) in float.action.steps() {
        if node[j].is_leaf() {
            continue;
        }
        let (l, r) = node[j].children();
        let (ga, gb) = (a[j] >= r.code(), b[j] >= r.code());
        if ga != gb {
            let mut v = [0.0; 2];
            for (x, p) in v.iter_mut().zip([l.point(), r.point()]) {
                h[j] = p;
                *x = F64::zero() + float.value_at(&sf, &h, 0).unwrap();
            }
            return Some(v[0] - v[1]);
        }
        node[j] = if ga { r } else { l };
        h[j] = node[j].point();
    }
    None
}

/// Any number of levels (leaves at two depths) and either schedule: the tables (every
/// level, the top ones, none, where they can be made) decide as f64 on the same weights
/// except at near-ties, and every code stays in range.
#[test]
fn any_levels_and_schedules_decide_through_the_tables_as_in_f64() {
    use crate::action::Schedule;
    let cases: [(usize, &[u32], Schedule); 6] = [
        (1, &[5], Schedule::Sequential),
        (1, &[37], Schedule::Sequential),
        // On the lattice (the action centres on half-codes): top levels tabled, the rest
        // from the factor tables. (1,000 levels put 6 centres off it: no factor
        // tables, and node tables of every level would not fit, so the general search.)
        (1, &[1001], Schedule::Sequential),
        (1, &[1501], Schedule::Sequential),
        (2, &[1000, 5], Schedule::Sequential),
        (2, &[1000, 5], Schedule::Interleaved),
    ];
    for (seed, (dims, levels, schedule)) in cases.into_iter().enumerate() {
        let mut p = policy_levels(seed as u64 + 1, dims, 8e6, 2);
        if dims == 1 {
            p = peaked_weights(p);
        }
        for (d, &n) in p.action.dims.iter_mut().zip(levels) {
            d.levels = n;
        }
        p.action.schedule = schedule;
        for (axis, &n) in p.action_axes.iter_mut().zip(levels) {
            axis.step = I24F40::from_num(1.0 / f64::from(n - 1));
        }
        let float = p.dequantise();
        let tie = 2.0 * 4e-6 * sum_w(&float);
        let blobs = [blob(&p), blob_with(&p, 15 * 5 * 4), blob_with(&p, 0)];
        let mut distinct = std::collections::BTreeSet::new();
        let mut tabled = 0;
        for (k, b) in blobs.iter().enumerate() {
            let Some(lat) = Tables::from_blob(b, &p).unwrap() else {
                println!("{levels:?} {schedule:?}, blob {k}: no tables");
                continue;
            };
            tabled += 1;
            println!("{levels:?} {schedule:?}, blob {k}: {lat}");
            for s in states(600) {
                let a = p.decide_factored(&lat, &s).unwrap().codes;
                let sf: std::vec::Vec<f64> = s.iter().map(|x| x.to_num()).collect();
                let want = float.decide(&sf).unwrap().codes;
                for (c, d) in a.iter().zip(&p.action.dims) {
                    assert!(u32::from(*c) < d.levels);
                }
                distinct.insert(a.to_vec());
                if let Some(d) = parting_diff(&float, &s, &a, &want) {
                    assert!(
                        d.abs() <= tie,
                        "{levels:?} {schedule:?} {s:?}: {a:?} vs f64 {want:?}, f64 diff {d:e}"
                    );
                }
            }
        }
        assert!(tabled >= 1, "{levels:?}: tables in none of the 3 blobs");
        assert!(
            distinct.len() >= 3,
            "{levels:?}: {} distinct actions",
            distinct.len()
        );
    }
}
