//! Exploration in the tree, the one rule of `act --explore`, `sample --policy --explore` and
//! the online learner: at each binary decision of the search, with probability ε a random
//! child; otherwise the search's own choice. Above the first random choice that is exactly
//! the firmware's decision (its code's bits, where the firmware's code is given); below it
//! the search goes on from the random child, each level again exploring with probability ε.
use anyhow::{anyhow, Result};
use bas_embedded::action::ActionSpace;
use bas_embedded::num::{input_from_f64, Arith};
use bas_embedded::{AnyController, Policy, Search};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::eval::decide_codes;
use crate::tree::walk;

/// One exploring search over the action space `space`, in its schedule. `greedy`: the
/// firmware's codes, used for every comparison above the first random one;
/// `left_better(h, j, left, right)`: the search's choice at search point `h` (half-codes)
/// between dimension `j`'s children at `left` and `right`, where `greedy` does not give it.
/// A comparison below a leaf (a dimension whose levels are not a power of two) is no choice
/// and draws nothing. Returns the codes and whether any comparison was random.
pub fn explore_search<const D: usize>(
    space: &ActionSpace<D>,
    greedy: Option<&[u16]>,
    eps: f64,
    rng: &mut ChaCha8Rng,
    mut left_better: impl FnMut(&[u32], usize, u32, u32) -> Result<bool>,
) -> Result<(Vec<u16>, bool)> {
    let mut explored = false;
    let leaves = walk(space, |h, j, l, r| {
        Ok(if rng.gen::<f64>() < eps {
            explored = true;
            rng.gen::<bool>()
        } else if let (false, Some(g)) = (explored, greedy) {
            // The firmware's leaf lies under the left child.
            g[j] < r.code()
        } else {
            left_better(h, j, l.point(), r.point())?
        })
    })?;
    Ok((leaves.iter().map(|n| n.code()).collect(), explored))
}

/// The search's own choice at one comparison, in the policy's arithmetic: V(left) >
/// V(right) strictly (V form), Q(decrease) > Q(increase) strictly (Q form); ties go right,
/// as in the firmware.
pub fn left_better<A: Arith, const S: usize, const D: usize, const F: usize>(
    policy: &Policy<A, S, D, F>,
    state: &[A::Input],
    h: &[u32],
    j: usize,
    left: u32,
    right: u32,
) -> Result<bool> {
    let value = |h: &[u32], block| policy.value_at(state, h, block).map_err(|e| anyhow!("{e}"));
    let (l, r) = if policy.search() == Search::BinaryQ {
        (value(h, 0)?, value(h, 1)?)
    } else {
        let (mut lh, mut rh) = (h.to_vec(), h.to_vec());
        lh[j] = left;
        rh[j] = right;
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
    let (codes, _) = explore_search(policy.action(), Some(&greedy), eps, rng, |h, j, l, r| {
        left_better(policy, &input, h, j, l, r)
    })?;
    let explored = codes != greedy;
    Ok((codes, explored))
}
