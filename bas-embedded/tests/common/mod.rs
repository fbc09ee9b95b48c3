//! Helpers shared by the integration tests.

/// `n` RBF centres spread evenly over [-1, 1] (one centre: 0).
#[allow(dead_code)] // Not every test file builds grids by hand.
pub fn grid(n: usize) -> heapless::Vec<f64, 8> {
    (0..n)
        .map(|i| {
            if n == 1 {
                0.0
            } else {
                -1.0 + 2.0 * i as f64 / (n - 1) as f64
            }
        })
        .collect()
}

/// The thesis kernel's RBF grid with `centres[a]` evenly spread centres on axis a.
pub fn thesis_rbf(centres: &[usize]) -> bas_embedded::Features<bas_embedded::F64> {
    bas_embedded::Features::Rbf {
        kernel: bas_embedded::Kernel::Thesis,
        centres: centres.iter().map(|&n| grid(n)).collect(),
    }
}

/// A thesis-kernel RBF policy over two state variables (coordinate `s0 + s1 / 2`) and the
/// one action dimension `dim` (its search points spread evenly over [-1, 1]), with
/// `centres` per axis and weights `((i + seed) · 37 mod 11 − 5) / 5`.
#[allow(dead_code)] // Not every test file builds policies by hand.
pub fn two_state_policy(
    dim: bas_embedded::Dimension,
    centres: &[usize],
    seed: usize,
) -> bas_embedded::Policy<bas_embedded::F64, 8, 4, 512> {
    use bas_embedded::policy::{ActionAxis, StateAxis};
    let features = thesis_rbf(centres);
    let n = features.len();
    bas_embedded::Policy::from_parts(bas_embedded::PolicyParts {
        action: bas_embedded::ActionSpace {
            dims: [dim].into_iter().collect(),
            schedule: bas_embedded::action::Schedule::Sequential,
        },
        search: bas_embedded::Search::BinaryV,
        state_len: 2,
        state_axes: [StateAxis {
            row: [1.0, 0.5].into_iter().collect(),
            offset: 0.0,
            limit: 8.0,
        }]
        .into_iter()
        .collect(),
        action_axes: [ActionAxis {
            origin: -1.0,
            step: 2.0 / (2.0 * f64::from(dim.max_code())),
        }]
        .into_iter()
        .collect(),
        features,
        weights: (0..n)
            .map(|i| (((i + seed) * 37 % 11) as f64 - 5.0) / 5.0)
            .collect(),
        weight_exp: 0,
    })
    .unwrap()
}
