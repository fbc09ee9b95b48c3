//! Exploration in the tree, the one rule of `act --explore`, `sample --policy --explore` and
//! the online learner: at each binary decision of the search, with probability ε a random
//! child; otherwise the search's own choice. Above the first random choice that is exactly
//! the firmware's decision (its code's bits, where the firmware's code is given); below it
//! the search goes on from the random child, each level again exploring with probability ε.
use anyhow::{anyhow, Result};
use bas_embedded::num::{input_from_f64, Arith};
use bas_embedded::{AnyController, Dimension, Policy, Search};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::eval::decide_codes;

/// One exploring search over the action space `dims`. `greedy`: the firmware's codes, used
/// for every level above the first random one; `left_better(h, j, step)`: the search's
/// choice at search point `h` (half-codes), dimension `j`, half-step `step`, where `greedy`
/// does not give it. Returns the codes and whether any level was random.
pub fn explore_search(
    dims: &[Dimension],
    greedy: Option<&[u16]>,
    eps: f64,
    rng: &mut ChaCha8Rng,
    mut left_better: impl FnMut(&[u32], usize, u32) -> Result<bool>,
) -> Result<(Vec<u16>, bool)> {
    let mut h: Vec<u32> = dims.iter().map(Dimension::middle).collect();
    let mut explored = false;
    let mut codes = Vec::with_capacity(dims.len());
    for (j, dim) in dims.iter().enumerate() {
        let n = u32::from(dim.bits);
        for level in 1..=n {
            let step = 1u32 << (n - level);
            let left = if rng.gen::<f64>() < eps {
                explored = true;
                rng.gen::<bool>()
            } else if let (false, Some(g)) = (explored, greedy) {
                // The code's bit at this level: 0 is the left child.
                (u32::from(g[j]) >> (n - level)) & 1 == 0
            } else {
                left_better(&h, j, step)?
            };
            if left {
                h[j] -= step;
            } else {
                h[j] += step;
            }
        }
        codes.push((h[j] >> 1) as u16);
    }
    Ok((codes, explored))
}

/// The search's own choice at one level, in the policy's arithmetic: V(left) > V(right)
/// strictly (V form), Q(decrease) > Q(increase) strictly (Q form); ties go right, as in the
/// firmware.
pub fn left_better<A: Arith, const S: usize, const D: usize, const F: usize>(
    policy: &Policy<A, S, D, F>,
    state: &[A::Input],
    h: &[u32],
    j: usize,
    step: u32,
) -> Result<bool> {
    let value = |h: &[u32], block| policy.value_at(state, h, block).map_err(|e| anyhow!("{e}"));
    let (l, r) = if policy.search() == Search::BinaryQ {
        (value(h, 0)?, value(h, 1)?)
    } else {
        let (mut lh, mut rh) = (h.to_vec(), h.to_vec());
        lh[j] -= step;
        rh[j] += step;
        (value(&lh, 0)?, value(&rh, 0)?)
    };
    Ok(A::left_mask(l, r) != 0)
}

/// The exploring answer of a blob's controller to state `s` (plant units): the firmware's
/// codes where no level explores, else the rule above in the firmware's fixed point; and
/// whether the answer differs from the firmware's (a random child that was the search's own
/// choice anyway is no exploration).
pub fn explore_codes(
    controller: &AnyController<'_>,
    s: &[f64],
    eps: f64,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<u16>, bool)> {
    let greedy = decide_codes(controller, s)?;
    let policy = controller.policy();
    let input: Vec<_> = s.iter().map(|&x| input_from_f64(x)).collect();
    let (codes, _) = explore_search(
        &policy.action().dims,
        Some(&greedy),
        eps,
        rng,
        |h, j, step| left_better(policy, &input, h, j, step),
    )?;
    let explored = codes != greedy;
    Ok((codes, explored))
}
