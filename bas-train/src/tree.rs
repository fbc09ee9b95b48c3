//! The tree transformation: every original transition becomes one sample per comparison
//! on the path to its action's leaf.
//!
//! The search visits the dimensions' levels in the action space's schedule (the same order
//! as `bas-embedded`'s search). A node is the state with the search point (in half-codes)
//! after a choice; the root (all middles) has no stored value. A dimension whose number of
//! levels is not a power of two has leaves at two depths (thesis 5.3); a comparison below
//! a leaf compares the leaf with itself, so it makes no sample: a transition gives one
//! sample per real comparison.
//!
//! - V form (chapter 5): sample k has the features of node x_k; if it is internal its "next"
//!   candidates are the two children of the next comparison; the leaf's are the children of
//!   the first comparison from the root of s' (reward r, discount γ, none when terminal).
//! - Q form (appendix A): sample k is ((s, p_{k-1}), c_k, 0, (s, p_k)); the last one is
//!   ((s, p_{L-1}), c_L, r, (s', p_0)), discounted by γ, terminal if the transition was.
use anyhow::{bail, Result};
use bas_embedded::action::{ActionSpace, Node};
use bas_embedded::AnyPolicyF64;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::data::Transition;

/// One real comparison on the path to a leaf.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Comparison {
    /// The search points (half-codes) of the node compared: before the choice.
    pub before: Vec<u32>,
    /// The points at the left child.
    pub left: Vec<u32>,
    /// The points at the right child.
    pub right: Vec<u32>,
    /// The choice towards the leaf (true = right, increase).
    pub choice: bool,
}

impl Comparison {
    /// The points after the choice.
    pub fn after(&self) -> &[u32] {
        if self.choice {
            &self.right
        } else {
            &self.left
        }
    }
}

/// The search point (half-codes) of every dimension's middle: the root.
pub fn root(policy: &AnyPolicyF64) -> Vec<u32> {
    policy.action().dims.iter().map(|d| d.middle()).collect()
}

/// The search's walk over `space` in schedule order, as the firmware searches (a
/// comparison below a dimension's leaf is skipped: it changes nothing):
/// `go_left(h, j, left, right)` chooses between dimension `j`'s children at search points
/// `h` (half-codes, before the choice). Returns each dimension's leaf. The one walk of the
/// trainer: the tree samples and the exploring search both take it.
pub fn walk<const D: usize>(
    space: &ActionSpace<D>,
    mut go_left: impl FnMut(&[u32], usize, Node, Node) -> Result<bool>,
) -> Result<Vec<Node>> {
    let mut nodes: Vec<Node> = space.dims.iter().map(Node::root).collect();
    let mut h: Vec<u32> = nodes.iter().map(|n| n.point()).collect();
    for (j, _) in space.steps() {
        if nodes[j].is_leaf() {
            continue;
        }
        let (l, r) = nodes[j].children();
        nodes[j] = if go_left(&h, j, l, r)? { l } else { r };
        h[j] = nodes[j].point();
    }
    Ok(nodes)
}

/// The comparisons on the path to the leaf of `codes` (one per real comparison: the sum of
/// the leaves' depths).
pub fn path(policy: &AnyPolicyF64, codes: &[u16]) -> Vec<Comparison> {
    let mut out = Vec::new();
    let _ = walk(policy.action(), |h, j, l, r| {
        let (mut left, mut right) = (h.to_vec(), h.to_vec());
        left[j] = l.point();
        right[j] = r.point();
        let choice = codes[j] >= r.code();
        out.push(Comparison {
            before: h.to_vec(),
            left,
            right,
            choice,
        });
        Ok(!choice)
    });
    out
}

/// The first comparison of a decision, at the root (its children are the root's).
pub fn first(policy: &AnyPolicyF64) -> Comparison {
    let zeros = vec![0; policy.action().dims.len()];
    path(policy, &zeros).remove(0)
}

fn phi(policy: &AnyPolicyF64, s: &[f64], h: &[u32], out: &mut [f64]) -> Result<()> {
    policy
        .features_at(s, h, out)
        .map_err(|e| anyhow::anyhow!("{e}"))
}

/// Rows laid end to end (`f` values each) into a column-major buffer of `rows.len()`
/// values, each value through `cast`, copied in blocks of rows so that the reads and the
/// column writes both stay in cache.
pub(crate) fn transpose_rows<T: Copy>(
    rows: &[f64],
    f: usize,
    out: &mut [T],
    cast: impl Fn(f64) -> T,
) {
    const BLOCK: usize = 64;
    let n = rows.len().checked_div(f).unwrap_or(0);
    for start in (0..n).step_by(BLOCK) {
        let end = (start + BLOCK).min(n);
        for j in 0..f {
            for i in start..end {
                out[j * n + i] = cast(rows[i * f + j]);
            }
        }
    }
}

/// One transition's samples before they go into the matrices: `M` rows of `f`
/// values per sample, one after another, then the samples' rewards, discounts and choices.
#[derive(Default)]
struct Block {
    rows: Vec<f64>,
    reward: Vec<f64>,
    discount: Vec<f64>,
    choice: Vec<u8>,
}

/// Every transition's [`Block`], in order, as the samples' matrices (column-major, written
/// row by row straight from the blocks) and columns.
fn gather<const M: usize>(blocks: Vec<Block>, f: usize) -> ([DMatrix<f64>; M], Block) {
    let n: usize = blocks.iter().map(|b| b.reward.len()).sum();
    let mut mats: [DMatrix<f64>; M] = std::array::from_fn(|_| DMatrix::zeros(n, f));
    let mut all = Block::default();
    let mut i = 0;
    for b in blocks {
        for sample in b.rows.chunks_exact(M * f) {
            for (m, x) in mats.iter_mut().zip(sample.chunks_exact(f)) {
                let out = m.as_mut_slice();
                for (j, v) in x.iter().enumerate() {
                    out[j * n + i] = *v;
                }
            }
            i += 1;
        }
        all.reward.extend(b.reward);
        all.discount.extend(b.discount);
        all.choice.extend(b.choice);
    }
    (mats, all)
}

/// Transformed samples of the V form, as matrices (one row per sample).
pub struct VSamples {
    /// Features of the sample's node.
    pub phi: DMatrix<f64>,
    /// Features of the left "next" candidate.
    pub left: DMatrix<f64>,
    /// Features of the right "next" candidate.
    pub right: DMatrix<f64>,
    /// Reward.
    pub reward: DVector<f64>,
    /// Discount of the next value (0 for a terminal leaf).
    pub discount: DVector<f64>,
}

/// Transformed samples of the Q form.
pub struct QSamples {
    /// Features of (s, p_{k-1}).
    pub phi: DMatrix<f64>,
    /// The choice c_k (0 = decrease, 1 = increase).
    pub choice: Vec<u8>,
    /// Features of the next augmented state.
    pub next: DMatrix<f64>,
    /// Reward.
    pub reward: DVector<f64>,
    /// Discount (0 for a terminal last sample).
    pub discount: DVector<f64>,
    /// Number of choices (weight blocks): 2 for the binary tree.
    pub blocks: usize,
}

fn check(policy: &AnyPolicyF64, t: &Transition) -> Result<()> {
    let s = usize::from(policy.state_len());
    if t.state.len() != s || t.next.len() != s || t.codes.len() != policy.action().dims.len() {
        bail!("transition does not fit the policy's state or action dimensions");
    }
    for (c, d) in t.codes.iter().zip(policy.action().dims.iter()) {
        if *c > d.max_code() {
            bail!("code {c} beyond the largest code {}", d.max_code());
        }
    }
    Ok(())
}

/// The V-form samples of all transitions (one per comparison on each path).
pub fn v_samples(policy: &AnyPolicyF64, data: &[Transition], gamma: f64) -> Result<VSamples> {
    let f = policy.feature_len();
    for t in data {
        check(policy, t)?;
    }
    let first = first(policy);
    let blocks: Vec<Block> = data
        .par_iter()
        .map(|t| {
            let p = path(policy, &t.codes);
            let l = p.len();
            // In the state: φ at the path's first node (row 0), then both children of every
            // comparison after the first (rows 2k + 1, 2k + 2), in one call; a node after the
            // first is one of its parent's children, so its row is already there. In the
            // next state: the root's children.
            let mut points = p[0].after().to_vec();
            for c in &p[1..] {
                points.extend_from_slice(&c.left);
                points.extend_from_slice(&c.right);
            }
            let mut here = vec![0.0; f * (2 * l - 1)];
            phi(policy, &t.state, &points, &mut here).ok();
            let mut next = vec![0.0; 2 * f];
            if !t.terminal {
                phi(
                    policy,
                    &t.next,
                    &[first.left.clone(), first.right.clone()].concat(),
                    &mut next,
                )
                .ok();
            }
            fn nth(m: &[f64], f: usize, j: usize) -> &[f64] {
                &m[j * f..(j + 1) * f]
            }
            let row = |m, j| nth(m, f, j);
            let zeros = vec![0.0; f];
            let mut b = Block {
                rows: Vec::with_capacity(3 * f * l),
                ..Block::default()
            };
            for (k, c) in p.iter().enumerate() {
                b.rows.extend_from_slice(match k {
                    0 => row(&here, 0),
                    _ => row(&here, if c.choice { 2 * k } else { 2 * k - 1 }),
                });
                let (kids, r, d) = if k + 1 < l {
                    ([row(&here, 2 * k + 1), row(&here, 2 * k + 2)], 0.0, 1.0)
                } else if t.terminal {
                    ([&zeros[..], &zeros[..]], t.reward, 0.0)
                } else {
                    ([row(&next, 0), row(&next, 1)], t.reward, gamma)
                };
                b.rows.extend_from_slice(kids[0]);
                b.rows.extend_from_slice(kids[1]);
                b.reward.push(r);
                b.discount.push(d);
            }
            b
        })
        .collect();
    let ([phi, left, right], all) = gather(blocks, f);
    Ok(VSamples {
        phi,
        left,
        right,
        reward: DVector::from_vec(all.reward),
        discount: DVector::from_vec(all.discount),
    })
}

/// The Q-form samples of all transitions (one per comparison on each path).
pub fn q_samples(policy: &AnyPolicyF64, data: &[Transition], gamma: f64) -> Result<QSamples> {
    let f = policy.feature_len();
    for t in data {
        check(policy, t)?;
    }
    let r0 = root(policy);
    let blocks: Vec<Block> = data
        .par_iter()
        .map(|t| {
            let p = path(policy, &t.codes);
            let l = p.len();
            let mut b = Block {
                rows: vec![0.0; 2 * f * l],
                ..Block::default()
            };
            for (k, sample) in b.rows.chunks_exact_mut(2 * f).enumerate() {
                let (x, nx) = sample.split_at_mut(f);
                phi(policy, &t.state, &p[k].before, x).ok();
                let (r, d) = if k + 1 < l {
                    phi(policy, &t.state, p[k].after(), nx).ok();
                    (0.0, 1.0)
                } else if t.terminal {
                    (t.reward, 0.0)
                } else {
                    phi(policy, &t.next, &r0, nx).ok();
                    (t.reward, gamma)
                };
                b.choice.push(u8::from(p[k].choice));
                b.reward.push(r);
                b.discount.push(d);
            }
            b
        })
        .collect();
    let ([phi, next], all) = gather(blocks, f);
    Ok(QSamples {
        phi,
        choice: all.choice,
        next,
        reward: DVector::from_vec(all.reward),
        discount: DVector::from_vec(all.discount),
        blocks: 2,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{FeatureSpec, Model, Projection, Provenance, MODEL_FORMAT};
    use crate::plant::ActionVariable;
    use bas_embedded::action::Schedule;
    use bas_embedded::Search;

    /// A policy over 1 state variable and 1 action on \[1, 8\] with 8 levels, whose features are
    /// (1, s, a): so the features of a sample read back its state and search point.
    fn appendix_a_policy(search: Search) -> AnyPolicyF64 {
        Model {
            format: MODEL_FORMAT.into(),
            state_names: vec!["s".into()],
            actions: vec![ActionVariable::new("a", 1.0, 8.0, 8)],
            schedule: Schedule::Sequential,
            gamma: 0.9,
            search,
            features: FeatureSpec::Poly {
                projection: Projection::identity(vec![0.0], vec![1.0]),
                state_norm: vec![1.0],
                action_norm: vec![1.0],
                terms: vec![vec![0, 0], vec![1, 0], vec![0, 1]],
                limit: 10.0,
            },
            weights: vec![],
            provenance: Provenance {
                method: "test".into(),
                source: "test".into(),
                tool: "test".into(),
                ..Provenance::default()
            },
            calibration_states: vec![],
        }
        .compile()
        .unwrap()
    }

    /// Appendix A, figure A.1: choices -, -, + on \[1, 8\] give 2.0, and the three samples are
    /// ((s, 4.5), -1, 0, (s, 2.5)), ((s, 2.5), -1, 0, (s, 1.5)), ((s, 1.5), +1, r, (s', 4.5)).
    #[test]
    fn appendix_a_worked_example() {
        let p = appendix_a_policy(Search::BinaryQ);
        let code = p.action().dims[0].nearest_code(2.0);
        assert_eq!(code, 1);
        let t = Transition {
            state: vec![0.25],
            codes: vec![code],
            reward: 0.7,
            next: vec![0.5],
            terminal: false,
        };
        let q = q_samples(&p, std::slice::from_ref(&t), 0.9).unwrap();
        let rows: Vec<(f64, f64, u8, f64, f64, f64, f64)> = (0..3)
            .map(|i| {
                (
                    q.phi[(i, 1)],
                    q.phi[(i, 2)],
                    q.choice[i],
                    q.reward[i],
                    q.next[(i, 1)],
                    q.next[(i, 2)],
                    q.discount[i],
                )
            })
            .collect();
        assert_eq!(
            rows,
            vec![
                (0.25, 4.5, 0, 0.0, 0.25, 2.5, 1.0),
                (0.25, 2.5, 0, 0.0, 0.25, 1.5, 1.0),
                (0.25, 1.5, 1, 0.7, 0.5, 4.5, 0.9),
            ]
        );
        // Terminal: the last sample is not discounted onward.
        let mut term = t;
        term.terminal = true;
        assert_eq!(q_samples(&p, &[term], 0.9).unwrap().discount[2], 0.0);
    }

    /// The V form of the same transition: nodes x_1..x_3 = 2.5, 1.5, 2.0; internal nodes'
    /// next candidates are their children, the leaf's are the root's children of s'.
    #[test]
    fn v_form_samples_follow_the_path() {
        let p = appendix_a_policy(Search::BinaryV);
        let t = Transition {
            state: vec![0.25],
            codes: vec![1],
            reward: 0.7,
            next: vec![0.5],
            terminal: false,
        };
        let v = v_samples(&p, &[t], 0.9).unwrap();
        let nodes: Vec<f64> = (0..3).map(|i| v.phi[(i, 2)]).collect();
        assert_eq!(nodes, [2.5, 1.5, 2.0]);
        let kids: Vec<(f64, f64, f64)> = (0..3)
            .map(|i| (v.left[(i, 2)], v.right[(i, 2)], v.left[(i, 1)]))
            .collect();
        assert_eq!(kids, [(1.5, 3.5, 0.25), (1.0, 2.0, 0.25), (2.5, 6.5, 0.5)]);
        assert_eq!(v.reward.as_slice(), [0.0, 0.0, 0.7]);
        assert_eq!(v.discount.as_slice(), [1.0, 1.0, 0.9]);
    }
}
