//! The baselines the thesis compares against (chapter 6, algorithm note):
//! - exhaustive: one combined approximator Q(s, a) = w·φ(s, a) over the same features,
//!   learned by LSPI on the original samples and maximised over every action;
//! - coarse: an ordinary 3-action LSPI controller, one block of state features per action.
use anyhow::{bail, Result};
use bas_embedded::{AnyPolicyF64, Kernel, Search};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::data::Transition;
use crate::learn::{self, LearnOptions, Learned};
use crate::model::{FeatureSpec, Model, Projection};
use crate::plant::{ActionVariable, Domain};
use crate::tree::QSamples;

/// Most actions the exhaustive baseline will enumerate per sample.
pub const EXHAUSTIVE_MAX_ACTIONS: usize = 4096;

fn features(policy: &AnyPolicyF64, s: &[f64], h: &[u32]) -> Vec<f64> {
    let mut out = vec![0.0; policy.feature_len()];
    policy.features_at(s, h, &mut out).ok();
    out
}

/// LSPI over the original samples with a combined approximator, maximised over all actions.
pub fn fit_exhaustive(
    mut skeleton: Model,
    data: &[Transition],
    opts: LearnOptions,
    progress: impl FnMut(usize),
) -> Result<(Model, Learned, usize)> {
    skeleton.search = Search::Exhaustive;
    skeleton.weights.clear();
    let policy = skeleton.compile()?;
    if policy.action().dims.len() != 1 {
        bail!("exhaustive-lspi enumerates every joint action; it is offered for one action dimension (the bicycle's 65,536 actions are what action search exists to avoid)");
    }
    let dim = policy.action().dims[0];
    let actions = dim.levels as usize;
    if actions > EXHAUSTIVE_MAX_ACTIONS {
        bail!(
            "exhaustive-lspi over {actions} actions is too large (limit {EXHAUSTIVE_MAX_ACTIONS})"
        );
    }
    let f = policy.feature_len();
    let points: Vec<u32> = (0..actions as u32).map(|a| 2 * a).collect();
    let n = data.len();
    let mut phi = DMatrix::zeros(n, f);
    for (i, t) in data.iter().enumerate() {
        let x = features(&policy, &t.state, &[2 * u32::from(t.codes[0])]);
        phi.row_mut(i).copy_from_slice(&x);
    }
    // φ(s', a) of every action at every non-terminal next state, in one buffer: per state
    // a column-major block (action × feature), so that the greedy search's products run
    // down contiguous columns.
    let live: Vec<usize> = (0..n).filter(|&i| !data[i].terminal).collect();
    let mut next = vec![0f32; live.len() * actions * f];
    next.par_chunks_mut((actions * f).max(1))
        .zip(live.par_iter())
        // One buffer per worker for the rows of φ(s', ·), not one per state.
        .for_each_init(
            || vec![0.0; actions * f],
            |rows, (block, &i)| {
                // Every action in one call (the state's terms computed once), one row each.
                policy.features_at(&data[i].next, &points, rows).ok();
                crate::tree::transpose_rows(rows, f, block, |x| x as f32);
            },
        );
    let mut at = vec![None; n];
    for (k, &i) in live.iter().enumerate() {
        at[i] = Some(k);
    }
    let next_all = learn::NextActions {
        features: &next,
        actions,
        at,
    };
    let reward = DVector::from_iterator(n, data.iter().map(|t| t.reward));
    let discount = DVector::from_iterator(
        n,
        data.iter()
            .map(|t| if t.terminal { 0.0 } else { skeleton.gamma }),
    );
    let learned = learn::lspi_exhaustive(&phi, &next_all, &reward, &discount, opts, progress);
    skeleton.weights = learned.weights.clone();
    skeleton.compile()?;
    Ok((skeleton, learned, n))
}

/// The coarse controller's actions for a domain (thesis 3.1/6.1: −50, 0, +50 N).
pub fn coarse_actions(domain: Domain) -> Result<Vec<Vec<f64>>> {
    Ok(match domain {
        Domain::Pendulum => vec![vec![-50.0], vec![0.0], vec![50.0]],
        Domain::DoubleIntegrator => vec![vec![-1.0], vec![0.0], vec![1.0]],
        Domain::Bicycle => {
            bail!("the thesis runs no coarse controller on the bicycle; use bas-lspi or bas-fqi")
        }
    })
}

/// The coarse controller's action variable: the range of its actions, which are equally
/// spaced over it with both ends included ([`Search::Discrete`]), one level each (whatever
/// the plant's own spacing).
pub fn coarse_action_variable(var: &ActionVariable, count: usize) -> ActionVariable {
    ActionVariable::new(&var.name, var.min, var.max, count.max(2) as u32)
}

/// The coarse controller's state features: the LSPI paper's per action, a constant and 9
/// Gaussian RBFs on (θ, θ̇) at {−π/4, 0, π/4} × {−1, 0, 1}, σ = 1 (pendulum); (1, p, v, pv) for
/// the double integrator (thesis 6.2).
pub fn coarse_features(domain: Domain) -> Result<FeatureSpec> {
    use std::f64::consts::FRAC_PI_4;
    Ok(match domain {
        Domain::Pendulum => FeatureSpec::Rbf {
            projection: Projection::identity(vec![0.0, 0.0], vec![1.0, 1.0]),
            state_norm: vec![1.0, 1.0],
            // The action is not a feature axis of a discrete controller; the norm is unused.
            action_norm: vec![1.0],
            state_centres: vec![vec![-FRAC_PI_4, 0.0, FRAC_PI_4], vec![-1.0, 0.0, 1.0]],
            action_centres: vec![],
            sigma: 1.0,
            kernel: Kernel::Gaussian,
            limit: 8.0,
        },
        Domain::DoubleIntegrator => FeatureSpec::Poly {
            projection: Projection::identity(vec![0.0, 0.0], vec![1.0, 1.0]),
            state_norm: vec![1.0, 1.0],
            action_norm: vec![1.0],
            terms: vec![vec![0, 0], vec![1, 0], vec![0, 1], vec![1, 1]],
            limit: 1.25,
        },
        Domain::Bicycle => bail!("no coarse features for the bicycle"),
    })
}

/// Discrete-action LSPI on transitions whose code is the index of one of `count` actions.
pub fn fit_coarse(
    mut skeleton: Model,
    data: &[Transition],
    count: usize,
    opts: LearnOptions,
    progress: impl FnMut(usize),
) -> Result<(Model, Learned, usize)> {
    skeleton.search = Search::Discrete { count: count as u8 };
    skeleton.weights.clear();
    let policy = skeleton.compile()?;
    let f = policy.feature_len();
    let n = data.len();
    let mut s = QSamples {
        phi: DMatrix::zeros(n, f),
        choice: Vec::with_capacity(n),
        next: DMatrix::zeros(n, f),
        reward: DVector::zeros(n),
        discount: DVector::zeros(n),
        blocks: count,
    };
    for (i, t) in data.iter().enumerate() {
        if usize::from(t.codes[0]) >= count {
            bail!(
                "transition {i}: action index {} of {count} actions",
                t.codes[0]
            );
        }
        s.phi
            .row_mut(i)
            .copy_from_slice(&features(&policy, &t.state, &[0]));
        s.choice.push(t.codes[0] as u8);
        s.reward[i] = t.reward;
        if !t.terminal {
            s.next
                .row_mut(i)
                .copy_from_slice(&features(&policy, &t.next, &[0]));
            s.discount[i] = skeleton.gamma;
        }
    }
    let learned = learn::lspi_q(&s, opts, progress);
    skeleton.weights = learned.weights.clone();
    skeleton.compile()?;
    Ok((skeleton, learned, n))
}
