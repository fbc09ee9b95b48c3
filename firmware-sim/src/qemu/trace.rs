//! The states the firmware decides on: the golden trace, and its bytes on the semihosting file.

use bas_embedded::num::input_from_f64;
use bas_embedded::{AnyController, AnyPolicy, Features};
use bas_train::eval::closed_loop_states;
use bas_train::plant::Domain;
use fixed::types::I16F16;

/// The plant a blob was made for, from its shape.
pub fn infer_domain(policy: &AnyPolicy) -> Domain {
    match (
        policy.state_len(),
        policy.action().dims.len(),
        matches!(policy.features(), Features::Poly { .. }),
    ) {
        (4, _, _) => Domain::Bicycle,
        (2, 1, true) => Domain::DoubleIntegrator,
        _ => Domain::Pendulum,
    }
}

/// A golden trace: fixed-point states from closed-loop host runs of the blob's own
/// controller, `n` in all, the last few of them edge states.
pub fn golden_trace(
    controller: &AnyController<'_>,
    domain: Domain,
    n: usize,
    seed: u64,
) -> Vec<Vec<I16F16>> {
    let width = controller.state_len();
    let mut edges: Vec<Vec<I16F16>> = vec![
        vec![I16F16::ZERO; width],
        vec![I16F16::MAX; width],
        vec![I16F16::MIN; width],
        (0..width)
            .map(|i| if i % 2 == 0 { I16F16::MAX } else { I16F16::MIN })
            .collect(),
        (0..width)
            .map(|i| I16F16::from_bits(1 << (i % 4)))
            .collect(),
    ];
    edges.truncate(n);
    let want = n - edges.len();
    // Several episodes, so that the trace covers several starts: each gives at most a
    // quarter of it (an episode that balances would otherwise fill it alone).
    let mut trace: Vec<Vec<I16F16>> = closed_loop_states(controller, domain, want, seed, 4)
        .iter()
        .map(|s| s.iter().map(|&x| input_from_f64(x)).collect())
        .collect();
    trace.extend(edges);
    trace
}

/// The trace file the firmware reads: count, width, then the states' raw I16F16 bits.
pub(super) fn trace_bytes(trace: &[Vec<I16F16>], width: usize) -> Vec<u8> {
    let mut b = Vec::with_capacity(8 + trace.len() * width * 4);
    b.extend_from_slice(&(trace.len() as u32).to_le_bytes());
    b.extend_from_slice(&(width as u32).to_le_bytes());
    for s in trace {
        for x in s {
            b.extend_from_slice(&x.to_bits().to_le_bytes());
        }
    }
    b
}
