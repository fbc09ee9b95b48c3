//! Inverted pendulum on a cart, regulation variant (thesis §6.1; spec `domains.md` §1).
//!
//! State (θ, θ̇), one force action on \[−50, 50\] N. The dynamics are the Wang, Tanaka &
//! Griffin (1996) reduced cart-pole equation with the LSPI constants (l = 0.5 m is the arm
//! to the centre of mass, *not* MushroomRL's effective 0.25), integrated by classical RK4
//! with 10 fixed substeps of 0.01 s per 0.1 s control interval (spec §1.4 \[DEFAULT\]).

use std::f64::consts::FRAC_PI_2;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{component, ActionVariable, Plant, Step};

/// Gravity g \[m/s²\] (spec §1.2).
pub const G: f64 = 9.8;
/// Pendulum mass m \[kg\] (spec §1.2).
pub const MASS_PENDULUM: f64 = 2.0;
/// Cart mass M \[kg\] (spec §1.2).
pub const MASS_CART: f64 = 8.0;
/// Distance from the pivot to the pendulum's centre of mass l \[m\] (half of the 1 m pole).
pub const L: f64 = 0.5;
/// α = 1/(m + M) \[1/kg\] (spec §1.2).
pub const ALPHA: f64 = 1.0 / (MASS_PENDULUM + MASS_CART);
/// Control interval Δt \[s\]; the action and its noise are held over it (zero-order hold).
pub const DT: f64 = 0.1;
/// RK4 substeps per control interval (spec §1.4 \[DEFAULT\]: agrees with an accurate
/// solution to ~1e-8, where one single RK4 step is off by ~4e-5).
pub const SUBSTEPS: usize = 10;
/// Largest force the agent can choose \[N\].
pub const U_MAX: f64 = 50.0;
/// Failure threshold on |θ| \[rad\]: the pendulum has fallen below horizontal.
pub const THETA_LIMIT: f64 = FRAC_PI_2;
/// Half-width of the uniform start distribution for θ and θ̇ (LSPI-MATLAB
/// `pendulum_initialize_state.m`, spec §1.7 \[DEFAULT\]).
pub const START_HALF_WIDTH: f64 = 0.2;

plant_choice! {
    /// How the force disturbance w is drawn (once per control interval) before it is added
    /// to the chosen force. The thesis says uniform; the public LSPI-MATLAB copies and the
    /// Java port use Gaussian (spec §1.5).
    pub enum PendulumNoise {
        /// w ~ U\[−m, m\] with m = `noise_magnitude` (thesis, \[DEFAULT\], m = 10 N).
        #[default]
        Uniform,
        /// w ~ N(0, σ²) with σ = `noise_magnitude` (LSPI-MATLAB copies, Java port).
        Gaussian,
        /// w = 0: deterministic dynamics (used by tests and diagnostics).
        None,
    }
}

/// The inverted pendulum plant. `Default` is the spec's \[DEFAULT\] configuration:
/// uniform ±10 N force noise.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pendulum {
    /// Distribution of the force disturbance.
    pub noise: PendulumNoise,
    /// Half-width (uniform) or standard deviation (Gaussian) of the disturbance \[N\].
    pub noise_magnitude: f64,
}

impl Default for Pendulum {
    fn default() -> Self {
        Pendulum {
            noise: PendulumNoise::Uniform,
            noise_magnitude: 10.0,
        }
    }
}

/// Angular acceleration θ̈ of the pendulum (spec §1.3):
/// `[g sin θ − α m l θ̇² sin(2θ)/2 − α cos θ u] / [4l/3 − α m l cos² θ]`,
/// where `u_applied` is the force actually applied (chosen force plus noise).
pub fn theta_ddot(theta: f64, theta_dot: f64, u_applied: f64) -> f64 {
    let (s, c) = theta.sin_cos();
    let num = G * s
        - ALPHA * MASS_PENDULUM * L * theta_dot * theta_dot * (2.0 * theta).sin() / 2.0
        - ALPHA * c * u_applied;
    let den = 4.0 * L / 3.0 - ALPHA * MASS_PENDULUM * L * c * c;
    num / den
}

fn derivative(s: [f64; 2], u_applied: f64) -> [f64; 2] {
    [s[1], theta_ddot(s[0], s[1], u_applied)]
}

/// One noise-free control interval: classical RK4 with [`SUBSTEPS`] substeps of
/// `DT / SUBSTEPS` seconds, `u_applied` held constant (spec §1.4 \[DEFAULT\]).
/// No clipping of θ or θ̇ (rlpy's ±2 rad/s clip is not in LSPI; spec §1.4).
pub fn integrate(state: [f64; 2], u_applied: f64) -> [f64; 2] {
    let h = DT / SUBSTEPS as f64;
    let mut s = state;
    for _ in 0..SUBSTEPS {
        let k1 = derivative(s, u_applied);
        let k2 = derivative([s[0] + 0.5 * h * k1[0], s[1] + 0.5 * h * k1[1]], u_applied);
        let k3 = derivative([s[0] + 0.5 * h * k2[0], s[1] + 0.5 * h * k2[1]], u_applied);
        let k4 = derivative([s[0] + h * k3[0], s[1] + h * k3[1]], u_applied);
        s = [
            s[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            s[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        ];
    }
    s
}

/// A standard normal draw by Box–Muller (rand 0.8 has no `Normal` without `rand_distr`).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1 = 1.0 - rng.gen::<f64>(); // (0, 1], so ln(u1) is finite
    let u2 = rng.gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl Pendulum {
    /// Draws the force disturbance w for one control interval (spec §1.5).
    pub fn draw_noise(&self, rng: &mut ChaCha8Rng) -> f64 {
        match self.noise {
            PendulumNoise::Uniform => self.noise_magnitude * (2.0 * rng.gen::<f64>() - 1.0),
            PendulumNoise::Gaussian => self.noise_magnitude * standard_normal(rng),
            PendulumNoise::None => 0.0,
        }
    }

    /// The disturbance's variance \[N²\]: m²/3 for U\[−m, m\], σ² for the Gaussian.
    pub fn noise_variance(&self) -> f64 {
        match self.noise {
            PendulumNoise::Uniform => self.noise_magnitude.powi(2) / 3.0,
            PendulumNoise::Gaussian => self.noise_magnitude.powi(2),
            PendulumNoise::None => 0.0,
        }
    }

    fn start(rng: &mut ChaCha8Rng) -> Vec<f64> {
        (0..2)
            .map(|_| START_HALF_WIDTH * (2.0 * rng.gen::<f64>() - 1.0))
            .collect()
    }
}

impl Plant for Pendulum {
    fn name(&self) -> &'static str {
        "pendulum"
    }

    fn state_names(&self) -> Vec<String> {
        vec!["theta [rad]".into(), "theta_dot [rad/s]".into()]
    }

    /// One variable, 256 levels (8 bits) on \[−50, 50\] N (thesis §6.1).
    fn action_variables(&self) -> Vec<ActionVariable> {
        vec![ActionVariable::new("force [N]", -U_MAX, U_MAX, 256)]
    }

    /// γ = 0.98 (thesis §6.1).
    fn gamma(&self) -> f64 {
        0.98
    }

    /// θ0, θ̇0 ~ U\[−0.2, 0.2\] independently (spec §1.7 \[DEFAULT\]).
    fn training_start(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        Self::start(rng)
    }

    /// Same distribution as training (spec §1.7 \[DEFAULT\]).
    fn test_start(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        Self::start(rng)
    }

    /// Training episodes run until failure; 3000 is only a safety cap (spec §1.7).
    fn training_horizon(&self) -> usize {
        3000
    }

    /// 3000 steps = 300 s (thesis §6.1).
    fn test_horizon(&self) -> usize {
        3000
    }
    fn mirror_symmetric(&self) -> bool {
        true
    }
    /// The next state without noise (linearisation for the references).
    fn nominal_next(&self, state: &[f64], action: &[f64]) -> Vec<f64> {
        integrate(
            [component(state, 0), component(state, 1)],
            component(action, 0),
        )
        .to_vec()
    }
    /// Applies u + w (not clipped, so up to ±60 N), integrates 0.1 s, and rewards the
    /// *chosen* u with 1 − (u/50)²; a next state with |θ′| > π/2 is terminal with reward 0
    /// (spec §1.6).
    fn step(&self, state: &[f64], action: &[f64], rng: &mut ChaCha8Rng) -> Step {
        let u = component(action, 0);
        let w = self.draw_noise(rng);
        let next = integrate([component(state, 0), component(state, 1)], u + w);
        let terminal = next[0].abs() > THETA_LIMIT;
        Step::falls_or(&next, terminal, || 1.0 - (u / U_MAX).powi(2))
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_rng as rng;
    use super::*;

    fn quiet() -> Pendulum {
        Pendulum {
            noise: PendulumNoise::None,
            ..Pendulum::default()
        }
    }

    /// The 8-bit grid of spec §0: a_k = min + k (max − min)/255.
    fn grid() -> Vec<f64> {
        (0..256)
            .map(|k| -U_MAX + 2.0 * U_MAX * k as f64 / 255.0)
            .collect()
    }

    /// The same equation with a free arm length, to show what MushroomRL's l_eff = 0.25 does.
    fn theta_ddot_with_l(theta: f64, theta_dot: f64, u: f64, l: f64) -> f64 {
        let (s, c) = theta.sin_cos();
        (G * s
            - ALPHA * MASS_PENDULUM * l * theta_dot * theta_dot * (2.0 * theta).sin() / 2.0
            - ALPHA * c * u)
            / (4.0 * l / 3.0 - ALPHA * MASS_PENDULUM * l * c * c)
    }

    fn single_rk4(s: [f64; 2], u: f64) -> [f64; 2] {
        single_rk4_h(s, u, DT)
    }

    /// H(θ, θ̇) = ½ θ̇² (4l/3 − αml cos²θ) + g cos θ, conserved when u_applied = 0.
    fn energy(s: [f64; 2]) -> f64 {
        let c = s[0].cos();
        0.5 * s[1] * s[1] * (4.0 * L / 3.0 - ALPHA * MASS_PENDULUM * L * c * c) + G * c
    }

    /// Runs the plant from `s0` with a constant action until termination; returns the
    /// terminal step index (1-based) and the θ trajectory (θ_0 .. θ_k).
    fn fall(plant: &Pendulum, s0: [f64; 2], u: f64, cap: usize) -> (Option<usize>, Vec<f64>) {
        let mut r = rng(0);
        let mut s = s0.to_vec();
        let mut thetas = vec![s[0]];
        for t in 1..=cap {
            let st = plant.step(&s, &[u], &mut r);
            thetas.push(st.next[0]);
            if st.terminal {
                return (Some(t), thetas);
            }
            s = st.next;
        }
        (None, thetas)
    }

    /// Mean, min and max episode length of the random policy over `actions`.
    fn random_episodes(actions: &[f64], episodes: usize, seed: u64) -> (f64, usize, usize) {
        let plant = Pendulum::default();
        let mut r = rng(seed);
        let (mut total, mut min, mut max) = (0usize, usize::MAX, 0usize);
        for _ in 0..episodes {
            let mut s = plant.training_start(&mut r);
            let mut len = 0;
            while len < plant.training_horizon() {
                let u = actions[r.gen_range(0..actions.len())];
                let st = plant.step(&s, &[u], &mut r);
                len += 1;
                if st.terminal {
                    break;
                }
                s = st.next;
            }
            total += len;
            min = min.min(len);
            max = max.max(len);
        }
        (total as f64 / episodes as f64, min, max)
    }

    /// Check 1: θ̈ at the listed points (printed to 10 decimals, so tolerance 1e-9), and
    /// θ̈(0, 0, u) = −(3/17)·u exactly in closed form.
    #[test]
    fn accelerations_match_spec() {
        assert!((theta_ddot(0.0, 0.0, 50.0) - (-8.8235294118)).abs() < 1e-9);
        assert!((theta_ddot(0.0, 0.0, -50.0) - 8.8235294118).abs() < 1e-9);
        assert!((theta_ddot(std::f64::consts::FRAC_PI_4, 1.0, 0.0) - 11.1561834416).abs() < 1e-9);
        assert!((theta_ddot(0.5, -2.0, 20.0) - 4.7060182427).abs() < 1e-9);
        for u in [-60.0, -50.0, -13.7, -1.0, 0.0, 0.5, 10.0, 50.0, 60.0] {
            let a = theta_ddot(0.0, 0.0, u);
            assert!((a - (-3.0 / 17.0) * u).abs() < 1e-12, "u={u}: {a}");
            assert!((a - (-0.1764705882) * u).abs() < 1e-9 * u.abs().max(1.0));
        }
    }

    /// §1.3: the linearised growth rate near upright is sqrt(g/(4l/3 − αml)) = 4.1586 1/s.
    #[test]
    fn linearised_growth_rate() {
        let eps = 1e-6;
        let slope = (theta_ddot(eps, 0.0, 0.0) - theta_ddot(-eps, 0.0, 0.0)) / (2.0 * eps);
        assert!((slope.sqrt() - 4.1586).abs() < 5e-5, "{}", slope.sqrt());
        assert!((slope - G / (4.0 * L / 3.0 - ALPHA * MASS_PENDULUM * L)).abs() < 1e-6);
    }

    /// Check 2: f(−θ, −θ̇, −u) = −f(θ, θ̇, u), for θ̈ and for the integrated step. All the
    /// terms are odd functions, so this holds to rounding (1e-12).
    #[test]
    fn mirror_symmetry() {
        let mut r = rng(2);
        for _ in 0..1000 {
            let th = r.gen_range(-3.0..3.0);
            let thd = r.gen_range(-5.0..5.0);
            let u = r.gen_range(-60.0..60.0);
            let a = theta_ddot(th, thd, u);
            assert!((theta_ddot(-th, -thd, -u) + a).abs() <= 1e-12 * a.abs().max(1.0));
            let p = integrate([th, thd], u);
            let m = integrate([-th, -thd], -u);
            assert!((p[0] + m[0]).abs() < 1e-12 && (p[1] + m[1]).abs() < 1e-12);
        }
    }

    /// Check 3: one noise-free 0.1 s step matches the "exact" reference. The spec says
    /// "about 1e-8"; the measured RK4×10 error against a 10 000-substep solution is
    /// 3.1e-8 in θ̇ for the u = +50 case (≤ 1e-8 for the others), so the tolerance is
    /// 5e-8. A single RK4 step of 0.1 s is measurably worse (spec: ~4e-5 in θ̇; > 1e-5).
    #[test]
    fn one_step_matches_reference() {
        let cases = [
            ([0.1, 0.0], 0.0, [0.1087406179, 0.1772873785]),
            ([0.0, 0.0], 50.0, [-0.0447509950, -0.9076327705]),
            ([0.2, 0.2], 0.0, [0.2378328989, 0.5668333189]),
            ([0.1, -0.5], 10.0, [0.0483726060, -0.5474218584]),
        ];
        let mut worst_single: f64 = 0.0;
        for (s, u, want) in cases {
            let got = integrate(s, u);
            for i in 0..2 {
                assert!(
                    (got[i] - want[i]).abs() < 5e-8,
                    "{s:?} u={u}: {got:?} vs {want:?}"
                );
            }
            // The plant's step with noise off is exactly `integrate`.
            let st = quiet().step(&s, &[u], &mut rng(1));
            assert_eq!(st.next, got.to_vec());
            let one = single_rk4(s, u);
            worst_single = worst_single.max((one[1] - want[1]).abs());
        }
        assert!(worst_single > 1e-5, "single RK4 step error {worst_single}");
    }

    /// Check 4: fall times without force and noise, and with constant +50 N.
    #[test]
    fn fall_times() {
        let p = quiet();
        let (t, th) = fall(&p, [0.1, 0.0], 0.0, 100);
        assert_eq!(t, Some(9));
        assert!((th[8] - 1.27129).abs() < 1e-5, "θ8 = {}", th[8]);
        assert!((th[9] - 1.79835).abs() < 1e-5, "θ9 = {}", th[9]);
        assert!(th[8].abs() < FRAC_PI_2);

        assert_eq!(fall(&p, [0.01, 0.0], 0.0, 100).0, Some(15));

        let (t, th) = fall(&p, [0.0, 0.0], 50.0, 100);
        assert_eq!(t, Some(6));
        assert!((th[5] - (-1.39660)).abs() < 1e-5, "θ5 = {}", th[5]);
        assert!((th[6] - (-2.09618)).abs() < 1e-5, "θ6 = {}", th[6]);
    }

    /// Check 5: H is conserved with u_applied = 0. From (0.1, 0) over 8 steps of RK4×10
    /// the relative drift is ~7.8e-9 (assert < 1e-6 as the spec says, and < 1e-7 to
    /// catch a regression); a single RK4 step per interval drifts ~6.6e-5.
    #[test]
    fn energy_drift() {
        let s0 = [0.1, 0.0];
        let h0 = energy(s0);
        let (mut s, mut coarse) = (s0, s0);
        for _ in 0..8 {
            s = integrate(s, 0.0);
            coarse = single_rk4(coarse, 0.0);
        }
        let drift = ((energy(s) - h0) / h0).abs();
        let coarse_drift = ((energy(coarse) - h0) / h0).abs();
        // 1e-7 is stricter than the spec's 1e-6 bound, so it asserts both.
        assert!(drift < 1e-7, "drift {drift}");
        assert!(coarse_drift > 1e-5, "single-step drift {coarse_drift}");
    }

    /// dH/dt = −α u θ̇ cos θ in general: check the energy balance over one short interval.
    #[test]
    fn energy_balance_under_force() {
        let (s0, u) = ([0.3, -0.4], 20.0);
        let h = 1e-4;
        // One tiny step: the midpoint rule for the power term is accurate to O(h²).
        let s1 = single_rk4_h(s0, u, h);
        let mid = [(s0[0] + s1[0]) / 2.0, (s0[1] + s1[1]) / 2.0];
        let dh = energy(s1) - energy(s0);
        let predicted = -ALPHA * u * mid[1] * mid[0].cos() * h;
        assert!((dh - predicted).abs() < 1e-9, "{dh} vs {predicted}");
    }

    fn single_rk4_h(s: [f64; 2], u: f64, h: f64) -> [f64; 2] {
        let k1 = derivative(s, u);
        let k2 = derivative([s[0] + 0.5 * h * k1[0], s[1] + 0.5 * h * k1[1]], u);
        let k3 = derivative([s[0] + 0.5 * h * k2[0], s[1] + 0.5 * h * k2[1]], u);
        let k4 = derivative([s[0] + h * k3[0], s[1] + h * k3[1]], u);
        [
            s[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            s[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        ]
    }

    /// Check 6: random-policy episode lengths (256 actions: mean ≈ 9.1, min 5, max ≈ 30;
    /// 3 actions: ≈ 8.5), fixed seeds, asserted as ranges.
    #[test]
    fn random_policy_episode_lengths() {
        let (mean, min, max) = random_episodes(&grid(), 5000, 6);
        assert!((7.0..=11.0).contains(&mean), "256 actions: mean {mean}");
        assert!((8.6..=9.6).contains(&mean), "256 actions: mean {mean}");
        assert!((5..=6).contains(&min), "min {min}");
        assert!((15..=60).contains(&max), "max {max}");
        let (mean3, _, _) = random_episodes(&[-50.0, 0.0, 50.0], 5000, 7);
        assert!((7.0..=11.0).contains(&mean3), "3 actions: mean {mean3}");
        assert!((8.0..=9.0).contains(&mean3), "3 actions: mean {mean3}");
    }

    /// Check 7: the reward is in \[0, 1\], 1 exactly for a chosen u = 0, at most
    /// 1 − (50/255/50)² ≈ 0.99998 on the grid, and 0 on the failure transition.
    #[test]
    fn reward_range() {
        let p = Pendulum::default();
        let mut r = rng(7);
        let mut best: f64 = 0.0;
        for &u in &grid() {
            let st = p.step(&[0.0, 0.0], &[u], &mut r);
            assert!(!st.terminal);
            assert!((0.0..1.0).contains(&st.reward), "u={u}: {}", st.reward);
            assert_eq!(st.reward, 1.0 - (u / 50.0).powi(2));
            best = best.max(st.reward);
        }
        assert!((best - (1.0 - (1.0f64 / 255.0).powi(2))).abs() < 1e-15);
        assert!((best - 0.99998).abs() < 1e-5);
        assert_eq!(p.step(&[0.0, 0.0], &[0.0], &mut r).reward, 1.0);
        // Failure: from (1.5, 3) the pendulum passes π/2 within the interval.
        let st = p.step(&[1.5, 3.0], &[0.0], &mut r);
        assert!(st.terminal);
        assert_eq!(st.reward, 0.0);
        // The reward uses the chosen u, not u + w: identical for every noise draw.
        for _ in 0..100 {
            assert_eq!(p.step(&[0.0, 0.0], &[25.0], &mut r).reward, 0.75);
        }
    }

    /// Check 8: regression guard against MushroomRL's effective l = 0.25.
    #[test]
    fn not_mushroomrl_constants() {
        let ours = theta_ddot(0.0, 0.0, 50.0);
        let mushroom = theta_ddot_with_l(0.0, 0.0, 50.0, 0.25);
        assert!((mushroom - (-17.647)).abs() < 1e-3, "{mushroom}");
        assert!((ours - (-8.8235)).abs() < 1e-4, "{ours}");
        assert_eq!(
            theta_ddot_with_l(0.3, 0.7, 5.0, L),
            theta_ddot(0.3, 0.7, 5.0)
        );
    }

    /// §1.5: the noise is added to the chosen force and not clipped (u + w up to ±60 N),
    /// uniform within ±10 N; the Gaussian variant has σ = 10.
    #[test]
    fn noise_is_added_unclipped() {
        let p = Pendulum::default();
        let (mut a, mut b) = (rng(9), rng(9));
        let mut max_w: f64 = 0.0;
        for _ in 0..2000 {
            let w = p.draw_noise(&mut b);
            assert!(w.abs() <= 10.0);
            max_w = max_w.max(w);
            let st = p.step(&[0.05, -0.1], &[50.0], &mut a);
            assert_eq!(st.next, integrate([0.05, -0.1], 50.0 + w).to_vec());
        }
        assert!(
            max_w > 9.9,
            "uniform draws should reach close to +10 ({max_w})"
        );

        let g = Pendulum {
            noise: PendulumNoise::Gaussian,
            ..Pendulum::default()
        };
        let mut r = rng(10);
        let n = 20000;
        let draws: Vec<f64> = (0..n).map(|_| g.draw_noise(&mut r)).collect();
        let mean = draws.iter().sum::<f64>() / n as f64;
        let sd = (draws.iter().map(|w| (w - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        assert!(
            mean.abs() < 0.3 && (sd - 10.0).abs() < 0.3,
            "mean {mean}, sd {sd}"
        );
        assert!(draws.iter().any(|w| w.abs() > 20.0));

        assert_eq!(quiet().draw_noise(&mut r), 0.0);
    }

    /// §1.1, §1.6, §1.7: action grid definition, γ, horizons, and the start distribution.
    #[test]
    fn configuration_and_starts() {
        let p = Pendulum::default();
        assert_eq!(p.noise, PendulumNoise::Uniform);
        assert_eq!(p.noise_magnitude, 10.0);
        assert_eq!(p.name(), "pendulum");
        assert_eq!(p.state_names().len(), 2);
        let av = p.action_variables();
        assert_eq!(av.len(), 1);
        assert_eq!(av[0].name, "force [N]");
        assert_eq!((av[0].min, av[0].max, av[0].levels), (-50.0, 50.0, 256));
        assert!((grid()[1] - grid()[0] - 0.392157).abs() < 1e-6);
        assert_eq!(p.gamma(), 0.98);
        assert_eq!((p.training_horizon(), p.test_horizon()), (3000, 3000));
        let mut r = rng(11);
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for i in 0..4000 {
            let s = if i % 2 == 0 {
                p.training_start(&mut r)
            } else {
                p.test_start(&mut r)
            };
            assert_eq!(s.len(), 2);
            for j in 0..2 {
                assert!(s[j].abs() <= 0.2);
                lo[j] = lo[j].min(s[j]);
                hi[j] = hi[j].max(s[j]);
            }
        }
        for j in 0..2 {
            assert!(lo[j] < -0.19 && hi[j] > 0.19);
        }
    }

    /// No panics on short or non-finite input; NaN propagates.
    #[test]
    fn no_panic_on_bad_input() {
        let p = Pendulum::default();
        let mut r = rng(12);
        let st = p.step(&[], &[], &mut r);
        assert!(st.next.iter().all(|x| x.is_nan()));
        let st = p.step(&[f64::NAN, 0.0], &[0.0], &mut r);
        assert!(st.next[0].is_nan());
        let _ = p.step(
            &[f64::INFINITY, f64::NEG_INFINITY],
            &[f64::INFINITY],
            &mut r,
        );
        let odd = Pendulum {
            noise: PendulumNoise::Uniform,
            noise_magnitude: f64::NAN,
        };
        let _ = odd.step(&[0.0, 0.0], &[0.0], &mut r);
        let zero = Pendulum {
            noise: PendulumNoise::Gaussian,
            noise_magnitude: 0.0,
        };
        assert_eq!(zero.step(&[0.0, 0.0], &[0.0], &mut r).next, vec![0.0, 0.0]);
    }
}
