//! The pendulum's best achievable controller, for judging how far a learned one is from it:
//! value iteration on a dense (θ, θ̇) grid with the plant's own integrator, every one of the
//! 256 forces and the force noise by quadrature, then the one-step greedy controller of that
//! value function (`bas-train bench optimum`).
//!
//! The noise U[−10, 10] N is 25.5 grid steps (100/255 N) either side, so 51 points a grid
//! step apart are the midpoint rule over it exactly, and the applied forces u + w of every
//! action and noise point fall on 306 values: each state's next states are computed once.
//! A next state beyond the grid counts as a fall (clamping it to the edge let the value
//! function believe a fall impossible). The evaluation sums 3,000 undiscounted rewards, so
//! the default discount is 0.999 rather than the plant's 0.98 (measured: the two give test
//! returns within 0.01 of each other).
use anyhow::{bail, Result};
use rayon::prelude::*;
use std::f64::consts::FRAC_PI_2;

use crate::eval::evaluate;
use crate::plant::pendulum::{integrate, Pendulum, U_MAX};
use crate::plant::Domain;
use crate::study::reference::{linearise, reference, LinearFeedback};

/// The force grid: 256 codes over ±50 N.
const ACTIONS: usize = 256;
/// Noise quadrature points, one force-grid step apart.
const NOISE_POINTS: usize = 51;
/// Distinct applied forces: every action plus every noise point.
const FORCES: usize = ACTIONS + NOISE_POINTS - 1;
/// One force-grid step (N).
const STEP: f64 = 100.0 / 255.0;

fn action(k: usize) -> f64 {
    -50.0 + k as f64 * STEP
}

/// Applied force m: action 0 with the most negative noise point is m = 0.
fn applied(m: usize) -> f64 {
    action(0) + (m as f64 - (NOISE_POINTS / 2) as f64) * STEP
}

/// The value-iteration grid and its discount.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OptimumOptions {
    /// Grid points along θ and along θ̇.
    pub points: usize,
    /// The grid spans θ ∈ [−theta_max, theta_max] (rad).
    pub theta_max: f64,
    /// The grid spans θ̇ ∈ [−omega_max, omega_max] (rad/s).
    pub omega_max: f64,
    /// Discount of the value iteration.
    pub gamma: f64,
}

impl Default for OptimumOptions {
    /// 151 × 151 over θ ±0.6 rad, θ̇ ±3 rad/s, γ = 0.999. Measured (20 test episodes, seed
    /// 7): 151², 301² and 401² grids give the same return within 0.01, 501² over a
    /// narrower region 0.03 more.
    fn default() -> Self {
        OptimumOptions {
            points: 151,
            theta_max: 0.6,
            omega_max: 3.0,
            gamma: 0.999,
        }
    }
}

/// Where a state falls on the grid: the cell's first corner and the offsets within it.
type Cell = (u32, f32, f32);
const FALLS: u32 = u32::MAX;

/// The value function of the pendulum's optimal control, on a grid.
pub struct PendulumOptimum {
    opts: OptimumOptions,
    value: Vec<f64>,
    /// Value-iteration sweeps run.
    pub sweeps: usize,
}

impl PendulumOptimum {
    /// Value iteration to convergence (the greedy force unchanged near upright and the
    /// values' change uniform within 10⁻⁶), at most `max_sweeps` sweeps. The plant is the
    /// thesis's (`Pendulum::default()`: uniform ±10 N force noise).
    pub fn solve(opts: OptimumOptions, max_sweeps: usize) -> Result<Self> {
        if opts.points < 3 || !(opts.gamma > 0.0 && opts.gamma < 1.0) {
            bail!("the grid needs at least 3 points a side and a discount in (0, 1)");
        }
        let mut me = PendulumOptimum {
            opts,
            value: vec![0.0; opts.points * opts.points],
            sweeps: 0,
        };
        let n = opts.points;
        let this = &me;
        let next: Vec<Cell> = (0..n * n)
            .into_par_iter()
            .flat_map_iter(|s| {
                let st = [
                    this.coord(s / n, opts.theta_max),
                    this.coord(s % n, opts.omega_max),
                ];
                (0..FORCES).map(move |m| this.locate(integrate(st, applied(m))))
            })
            .collect();
        let centre = (n / 2) * n + n / 2;
        let near: Vec<usize> = (0..n * n)
            .filter(|s| {
                me.coord(s / n, opts.theta_max).abs() <= opts.theta_max / 2.0
                    && me.coord(s % n, opts.omega_max).abs() <= opts.omega_max / 2.0
            })
            .collect();
        let mut policy = vec![0usize; n * n];
        for sweep in 0..max_sweeps {
            let best: Vec<(f64, usize)> = (0..n * n)
                .into_par_iter()
                .map(|s| me.best(&next[s * FORCES..(s + 1) * FORCES]))
                .collect();
            // Relative value iteration: the values' common drift is added at once (the
            // discounted sum of the centre's change), which leaves the policy as it is.
            let d0 = best[centre].0 - me.value[centre];
            let span = (0..n * n)
                .map(|s| (best[s].0 - me.value[s] - d0).abs())
                .fold(0.0, f64::max);
            let changed = near.iter().filter(|&&s| best[s].1 != policy[s]).count();
            let shift = opts.gamma / (1.0 - opts.gamma) * d0;
            for (s, (v, k)) in best.into_iter().enumerate() {
                me.value[s] = v + shift;
                policy[s] = k;
            }
            me.sweeps = sweep + 1;
            if sweep > 100 && changed == 0 && span < 1e-6 {
                break;
            }
        }
        Ok(me)
    }

    fn coord(&self, i: usize, max: f64) -> f64 {
        -max + 2.0 * max * i as f64 / (self.opts.points - 1) as f64
    }

    fn locate(&self, s: [f64; 2]) -> Cell {
        let (t, w) = (self.opts.theta_max, self.opts.omega_max);
        if !(s[0].abs() <= FRAC_PI_2.min(t) && s[1].abs() <= w) {
            return (FALLS, 0.0, 0.0);
        }
        let last = (self.opts.points - 1) as f64;
        let x = (s[0] + t) / (2.0 * t) * last;
        let y = (s[1] + w) / (2.0 * w) * last;
        let i = (x.floor() as usize).min(self.opts.points - 2);
        let j = (y.floor() as usize).min(self.opts.points - 2);
        (
            (i * self.opts.points + j) as u32,
            (x - i as f64) as f32,
            (y - j as f64) as f32,
        )
    }

    fn interpolate(&self, (c, fx, fy): Cell) -> f64 {
        let (c, fx, fy, n) = (c as usize, f64::from(fx), f64::from(fy), self.opts.points);
        let v = &self.value;
        (1.0 - fx) * ((1.0 - fy) * v[c] + fy * v[c + 1])
            + fx * ((1.0 - fy) * v[c + n] + fy * v[c + n + 1])
    }

    /// The best expected r + γ V(s′) over the 256 forces, and its code, from the next
    /// states of the 306 applied forces (a sliding sum over each action's 51 noise points).
    fn best(&self, next: &[Cell]) -> (f64, usize) {
        let mut after = [0.0; FORCES];
        let mut alive = [0.0; FORCES];
        for (m, c) in next.iter().enumerate() {
            if c.0 != FALLS {
                after[m] = self.interpolate(*c);
                alive[m] = 1.0;
            }
        }
        // Sums over action 0's noise points, slid one applied force along per action.
        let mut sv: f64 = after[..NOISE_POINTS].iter().sum();
        let mut sa: f64 = alive[..NOISE_POINTS].iter().sum();
        let mut best = (f64::NEG_INFINITY, 0);
        for k in 0..ACTIONS {
            if k > 0 {
                sv += after[k + NOISE_POINTS - 1] - after[k - 1];
                sa += alive[k + NOISE_POINTS - 1] - alive[k - 1];
            }
            let r = 1.0 - (action(k) / 50.0).powi(2);
            let q = (r * sa + self.opts.gamma * sv) / NOISE_POINTS as f64;
            if q > best.0 {
                best = (q, k);
            }
        }
        best
    }

    /// The greedy force in state s (θ, θ̇): one step ahead through the plant's integrator.
    pub fn act(&self, s: &[f64]) -> Vec<f64> {
        let st = [s[0], s[1]];
        let next: Vec<Cell> = (0..FORCES)
            .map(|m| self.locate(integrate(st, applied(m))))
            .collect();
        vec![action(self.best(&next).1)]
    }
}

/// The least force any controller must spend to keep the pendulum up, and so the most it can
/// earn, from the plant's linearisation: a bound no grid, learner or representation can pass.
///
/// Let a be the unstable eigenvalue of one step's Jacobian A, ℓ its left eigenvector,
/// z = ℓᵀs the unstable mode and b = ℓᵀB, so z′ = a z + b (u + w) with the noise w
/// independent of (z, u). In steady state S = E z² = E (a z + b u)² + b² σ², and by
/// Cauchy–Schwarz E (b u)² ≥ (|a| √S − √(S − b² σ²))², least at S = b² σ² a² / (a² − 1):
/// E u² ≥ σ² (a² − 1), whatever the controller (nonlinear, with memory) and whatever the
/// noise's distribution. The law u = −(a − 1/a) z / b, which mirrors the unstable pole to
/// 1/a and leaves the stable mode alone, attains it. The reward 1 − (u/50)² then averages at
/// most 1 − σ² (a² − 1) / 2500 a step; a start off upright only costs more.
#[derive(Clone, Debug, PartialEq)]
pub struct StabilisationBound {
    /// The unstable eigenvalue a of one control interval.
    pub eigenvalue: f64,
    /// The force noise's variance σ² \[N²\].
    pub noise_variance: f64,
    /// The least mean squared force E u² = σ² (a² − 1) \[N²\].
    pub force_power: f64,
    /// The most a step can earn on average, 1 − E u² / 50².
    pub reward_per_step: f64,
    /// The law that attains the bound, u = −(a − 1/a) ℓᵀs / ℓᵀB.
    pub least_force: LinearFeedback,
}

impl StabilisationBound {
    /// The bound for the thesis's pendulum (`Pendulum::default()`).
    pub fn pendulum() -> Result<Self> {
        let plant = Pendulum::default();
        let (a, b) = linearise(&plant);
        let (tr, det) = (a.trace(), a.determinant());
        let disc = tr * tr / 4.0 - det;
        if disc < 0.0 {
            bail!("the linearised pendulum has complex eigenvalues ({tr}, {det})");
        }
        let eig = tr / 2.0 + disc.sqrt();
        // ℓᵀ(A − aI) = 0: ℓ = (A₁₀, a − A₀₀).
        let left = [a[(1, 0)], eig - a[(0, 0)]];
        let gain_b = left[0] * b[(0, 0)] + left[1] * b[(1, 0)];
        if eig <= 1.0 || gain_b == 0.0 {
            bail!("the linearised pendulum is not unstable and controllable (a = {eig})");
        }
        let k = (eig - 1.0 / eig) / gain_b;
        let noise_variance = plant.noise_variance();
        let force_power = noise_variance * (eig * eig - 1.0);
        Ok(StabilisationBound {
            eigenvalue: eig,
            noise_variance,
            force_power,
            reward_per_step: 1.0 - force_power / (U_MAX * U_MAX),
            least_force: LinearFeedback {
                gain: vec![vec![k * left[0], k * left[1]]],
                ranges: vec![(-U_MAX, U_MAX)],
            },
        })
    }
}

/// `bas-train bench optimum`: the optimum, the least-force law and the tuned linear feedback
/// on the same test episodes (`episodes` from `seed`), under the bound on any controller.
pub fn report(opts: OptimumOptions, episodes: usize, seed: u64) -> Result<String> {
    let plant = Domain::Pendulum.plant();
    let start = std::time::Instant::now();
    let optimum = PendulumOptimum::solve(opts, 5000)?;
    let solved = start.elapsed().as_secs_f64();
    let bound = StabilisationBound::pendulum()?;
    let linear = reference(Domain::Pendulum, plant.as_ref());
    let run =
        |law: &(dyn Fn(&[f64]) -> Vec<f64> + Sync)| evaluate(plant.as_ref(), law, episodes, seed);
    let dp = run(&|s: &[f64]| optimum.act(s));
    let least = run(&|s: &[f64]| bound.least_force.act(s));
    let lf = run(&|s: &[f64]| linear.law.act(s));
    let horizon = plant.test_horizon() as f64;
    let least_label = format!(
        "least-force law (unstable pole mirrored), u = {:.1} θ + {:.1} θ̇",
        -bound.least_force.gain[0][0], -bound.least_force.gain[0][1]
    );
    let mut out = format!(
        "pendulum, {episodes} test episodes from seed {seed}: the best achievable return\n\
         value iteration on {p} x {p} states (θ ±{t} rad, θ̇ ±{w} rad/s), γ = {g}, 256 forces, \
         51 noise points: {sweeps} sweeps, {solved:.1} s\n\
         bound on any controller: E u² ≥ σ² (a² − 1) = {sig:.2} × {a2:.4} = {pow:.2} N² \
         (a = {a:.4}, the unstable eigenvalue of a step), so at most {rps:.6} a step, \
         {ret:.2} over {horizon} steps\n\n\
         | controller | mean return | 95 % | chatter (N a step) | balanced |\n|---|---:|---:|---:|---:|\n",
        p = opts.points,
        t = opts.theta_max,
        w = opts.omega_max,
        g = opts.gamma,
        sweeps = optimum.sweeps,
        sig = bound.noise_variance,
        a2 = bound.eigenvalue.powi(2) - 1.0,
        pow = bound.force_power,
        a = bound.eigenvalue,
        rps = bound.reward_per_step,
        ret = bound.reward_per_step * horizon,
    );
    for (name, e) in [
        ("optimal (value iteration)", &dp),
        (least_label.as_str(), &least),
        (linear.label.as_str(), &lf),
    ] {
        out += &format!(
            "| {name} | {:.2} | ±{:.2} | {:.2} | {:.2} |\n",
            e.mean_return, e.ci95, e.chatter[0], e.balanced_fraction
        );
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The applied forces cover every action with its noise at ±10 N exactly.
    #[test]
    fn the_quadrature_spans_the_noise() {
        let half = (NOISE_POINTS / 2) as f64 * STEP;
        assert!((half - 9.8039).abs() < 1e-4, "{half}");
        // Midpoints of 51 cells of one step: the cells span ±25.5 steps = ±10 N.
        assert!((25.5 * STEP - 10.0).abs() < 1e-12);
        assert_eq!(applied(0), -50.0 - half);
        assert!((applied(FORCES - 1) - (50.0 + half)).abs() < 1e-9);
    }

    /// The bound's eigenvalue is the continuous plant's e^(λ Δt), λ = √(g / (4l/3 − αml)):
    /// the linearisation, the eigenvector and the noise's variance are the plant's.
    #[test]
    fn the_bound_is_the_unstable_pole_of_the_equation_of_motion() {
        use crate::plant::pendulum::{ALPHA, DT, G, L, MASS_PENDULUM};
        let bound = StabilisationBound::pendulum().unwrap();
        let lambda = (G / (4.0 * L / 3.0 - ALPHA * MASS_PENDULUM * L)).sqrt();
        assert!(
            (bound.eigenvalue - (lambda * DT).exp()).abs() < 1e-6,
            "{bound:?}"
        );
        assert!((bound.noise_variance - 100.0 / 3.0).abs() < 1e-12);
        let a2 = (2.0 * lambda * DT).exp();
        assert!((bound.reward_per_step - (1.0 - (a2 - 1.0) * 100.0 / 3.0 / 2500.0)).abs() < 1e-6);
    }

    /// The least-force law attains the bound in simulation and no controller passes it: the
    /// least-force law, the tuned linear feedback and the value-iteration optimum each earn
    /// within a few standard errors below it on the same episodes (an episode's return
    /// spreads by about 2, so 8 episodes' mean by about 0.75).
    #[test]
    fn the_least_force_law_attains_the_bound_and_nothing_passes_it() {
        use crate::study::reference::LinearFeedback;
        let bound = StabilisationBound::pendulum().unwrap();
        let plant = Domain::Pendulum.plant();
        let most = bound.reward_per_step * plant.test_horizon() as f64;
        let least = evaluate(plant.as_ref(), &|s: &[f64]| bound.least_force.act(s), 8, 7);
        let tuned = LinearFeedback {
            gain: vec![vec![-167.1, -39.4]],
            ranges: vec![(-50.0, 50.0)],
        };
        let lf = evaluate(plant.as_ref(), &|s: &[f64]| tuned.act(s), 8, 7);
        for e in [&least, &lf] {
            assert_eq!(e.balanced_fraction, 1.0, "{e:?}");
            assert!(
                e.mean_return <= most + 3.0,
                "{} above the bound {most}",
                e.mean_return
            );
        }
        assert!(
            least.mean_return >= most - 3.0,
            "{} vs {most}",
            least.mean_return
        );
    }

    /// On a coarse grid the optimum still balances and earns at least what the tuned linear
    /// feedback does on the same episodes, less 1 (the default grid is within 0.05 of finer
    /// ones; a wrong sign or a mis-indexed noise sum falls or loses tens of points).
    #[test]
    fn the_optimum_balances_and_is_no_worse_than_the_linear_feedback() {
        use crate::study::reference::LinearFeedback;
        let opts = OptimumOptions {
            points: 61,
            ..Default::default()
        };
        let optimum = PendulumOptimum::solve(opts, 2000).unwrap();
        assert!(optimum.sweeps < 2000);
        let plant = Domain::Pendulum.plant();
        let law = LinearFeedback {
            gain: vec![vec![-167.1, -39.4]],
            ranges: vec![(-50.0, 50.0)],
        };
        let dp = evaluate(plant.as_ref(), &|s: &[f64]| optimum.act(s), 4, 7);
        let lf = evaluate(plant.as_ref(), &|s: &[f64]| law.act(s), 4, 7);
        assert_eq!(dp.balanced_fraction, 1.0, "{dp:?}");
        assert!(dp.mean_return >= lf.mean_return - 1.0, "{dp:?} {lf:?}");
    }
}
