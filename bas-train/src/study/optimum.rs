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
use crate::plant::pendulum::integrate;
use crate::plant::Domain;
use crate::study::reference::reference;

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

/// `bas-train bench optimum`: the optimum and the tuned linear feedback on the same test
/// episodes (`episodes` from `seed`).
pub fn report(opts: OptimumOptions, episodes: usize, seed: u64) -> Result<String> {
    let plant = Domain::Pendulum.plant();
    let start = std::time::Instant::now();
    let optimum = PendulumOptimum::solve(opts, 5000)?;
    let solved = start.elapsed().as_secs_f64();
    let linear = reference(Domain::Pendulum, plant.as_ref());
    let dp = evaluate(plant.as_ref(), &|s: &[f64]| optimum.act(s), episodes, seed);
    let lf = evaluate(
        plant.as_ref(),
        &|s: &[f64]| linear.law.act(s),
        episodes,
        seed,
    );
    let mut out = format!(
        "pendulum, {episodes} test episodes from seed {seed}: the best achievable return\n\
         value iteration on {p} x {p} states (θ ±{t} rad, θ̇ ±{w} rad/s), γ = {g}, 256 forces, \
         51 noise points: {sweeps} sweeps, {solved:.1} s\n\n\
         | controller | mean return | 95 % | chatter (N a step) | balanced |\n|---|---:|---:|---:|---:|\n",
        p = opts.points,
        t = opts.theta_max,
        w = opts.omega_max,
        g = opts.gamma,
        sweeps = optimum.sweeps,
    );
    for (name, e) in [
        ("optimal (value iteration)", &dp),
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
