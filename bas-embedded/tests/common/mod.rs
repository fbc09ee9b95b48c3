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
