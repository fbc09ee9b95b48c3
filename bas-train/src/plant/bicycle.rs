//! Bicycle balancing (Randløv & Alstrøm 1998, balancing only as in Ernst et al. 2005;
//! thesis §6.3; spec `domains.md` §3).
//!
//! State (θ, θ̇, ω, ω̇): handlebar angle and rate, tilt and tilt rate. Two action
//! variables, torque τ then rider displacement d; uniform noise on d only. One Euler step
//! of 10 ms per action, semi-implicit as in the Randløv / LSPI C code by default.

use std::f64::consts::PI;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{component, sgn, ActionVariable, Plant, Step};

/// Control and integration step Δt \[s\] (one Euler step per action).
pub const DT: f64 = 0.01;
/// Forward speed v \[m/s\] (10 km/h).
pub const V: f64 = 10.0 / 3.6;
/// Gravity g \[m/s²\] (Randløv uses 9.82, not 9.8).
pub const G: f64 = 9.82;
/// Vertical distance between the centres of mass of bicycle and cyclist \[m\].
pub const D_CM: f64 = 0.30;
/// Horizontal distance between front-tyre contact and centre of mass \[m\].
pub const C: f64 = 0.66;
/// Height of the centre of mass \[m\].
pub const H: f64 = 0.94;
/// Bicycle mass \[kg\].
pub const M_C: f64 = 15.0;
/// Tyre mass \[kg\].
pub const M_D: f64 = 1.7;
/// Cyclist mass \[kg\].
pub const M_P: f64 = 60.0;
/// Total mass M = M_c + M_p \[kg\].
pub const M: f64 = M_C + M_P;
/// Tyre radius \[m\].
pub const R: f64 = 0.34;
/// Tyre angular velocity σ̇ = v/R \[rad/s\].
pub const SIGMA_DOT: f64 = V / R;
/// Inertia of bicycle and cyclist, (13/3) M_c h² + M_p (h + d_CM)² \[kg m²\].
pub const I_BC: f64 = 13.0 / 3.0 * M_C * H * H + M_P * (H + D_CM) * (H + D_CM);
/// Tyre inertia I_dc = M_d R².
pub const I_DC: f64 = M_D * R * R;
/// Tyre inertia I_dv = (3/2) M_d R² (python-rl's M_d R² here is a known bug).
pub const I_DV: f64 = 1.5 * M_D * R * R;
/// Tyre inertia I_dl = (1/2) M_d R².
pub const I_DL: f64 = 0.5 * M_D * R * R;
/// Distance between the front and back tyre contact points \[m\].
pub const L: f64 = 1.11;
/// Handlebar clip of the semi-implicit (Randløv / LSPI) integrator \[rad\].
pub const THETA_LIMIT_SEMI: f64 = 1.3963;
/// Handlebar clip of the explicit (Ernst / rlpy) integrator: exactly 80° \[rad\].
pub const THETA_LIMIT_EXPLICIT: f64 = 80.0 * PI / 180.0;
/// Fall threshold on |ω|: 12° = π/15 \[rad\].
pub const OMEGA_LIMIT: f64 = PI / 15.0;
/// Largest handlebar torque \[N m\].
pub const TAU_MAX: f64 = 2.0;
/// Largest rider displacement \[m\].
pub const D_MAX: f64 = 0.02;

plant_choice! {
    /// Euler variant used for one 10 ms step (spec §3.4).
    pub enum BicycleIntegrator {
        /// Randløv / LSPI: update rates first, then angles with the new rates; θ clipped to
        /// ±1.3963 with θ̇ kept (\[DEFAULT\]: the LSPI code is the thesis's likely ancestor).
        #[default]
        SemiImplicit,
        /// Ernst et al. 2005 / rlpy: angles advance with the old rates; if θ leaves ±80° it is
        /// clipped and θ̇ is reset to 0.
        Explicit,
    }
}

plant_choice! {
    /// Start-state distribution for training and test episodes (spec §3.6).
    pub enum BicycleStart {
        /// LSPI-MATLAB `bicycle_initialize_state.m`: θ ~ U±π/100, θ̇ ~ U±0.1, ω ~ U±π/1200,
        /// ω̇ ~ U±0.05 (\[DEFAULT\]).
        #[default]
        Perturbed,
        /// All zeros (Randløv, rlpy, mips); the d-noise still makes episodes stochastic.
        Zero,
    }
}

/// The bicycle plant. `Default` is the spec's \[DEFAULT\] configuration.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Bicycle {
    /// Euler variant.
    pub integrator: BicycleIntegrator,
    /// Half-width of the uniform noise added to d each step \[m\] (thesis: 0.02). There is
    /// no noise on τ (commented out in the LSPI `bicycle.c`).
    pub noise_magnitude: f64,
    /// Start-state distribution (training and test).
    pub start: BicycleStart,
}

impl Default for Bicycle {
    fn default() -> Self {
        Bicycle {
            integrator: BicycleIntegrator::SemiImplicit,
            noise_magnitude: 0.02,
            start: BicycleStart::Perturbed,
        }
    }
}

/// The accelerations (θ̈, ω̈) at `state` = (θ, θ̇, ω, ω̇) under torque `tau` and noisy
/// displacement `d_plus_w` (spec §3.3). The curvature terms vanish at θ = 0, and
/// `sgn(0) = 0` keeps the upright state an exact equilibrium.
pub fn accelerations(state: &[f64; 4], tau: f64, d_plus_w: f64) -> (f64, f64) {
    let [theta, theta_dot, omega, omega_dot] = *state;
    let phi = omega + (d_plus_w / H).atan();
    // Inverse radii: 0 when θ = 0 (the C code's r = 9 999 999; multiplied by sgn(0) = 0 anyway).
    let (inv_rf, inv_rb, inv_rcm) = if theta == 0.0 {
        (0.0, 0.0, 0.0)
    } else {
        let tan = theta.tan();
        (
            theta.sin().abs() / L,
            tan.abs() / L,
            1.0 / ((L - C) * (L - C) + L * L / (tan * tan)).sqrt(),
        )
    };
    let omega_ddot = (H * M * G * phi.sin()
        - phi.cos()
            * (I_DC * SIGMA_DOT * theta_dot
                + sgn(theta) * V * V * (M_D * R * (inv_rf + inv_rb) + M * H * inv_rcm)))
        / I_BC;
    let theta_ddot = (tau - I_DV * SIGMA_DOT * omega_dot) / I_DL;
    (theta_ddot, omega_ddot)
}

impl Bicycle {
    /// One noise-free 10 ms step with the configured Euler variant (spec §3.4).
    pub fn integrate(&self, state: [f64; 4], tau: f64, d_plus_w: f64) -> [f64; 4] {
        let (theta_ddot, omega_ddot) = accelerations(&state, tau, d_plus_w);
        let [theta, theta_dot, omega, omega_dot] = state;
        match self.integrator {
            BicycleIntegrator::SemiImplicit => {
                let omega_dot = omega_dot + DT * omega_ddot;
                let omega = omega + DT * omega_dot;
                let theta_dot = theta_dot + DT * theta_ddot;
                let mut theta = theta + DT * theta_dot;
                if theta.abs() > THETA_LIMIT_SEMI {
                    theta = sgn(theta) * THETA_LIMIT_SEMI;
                }
                [theta, theta_dot, omega, omega_dot]
            }
            BicycleIntegrator::Explicit => {
                let omega_next = omega + DT * omega_dot;
                let omega_dot_next = omega_dot + DT * omega_ddot;
                let mut theta_next = theta + DT * theta_dot;
                let theta_dot_next = if theta_next.abs() > THETA_LIMIT_EXPLICIT {
                    theta_next = sgn(theta_next) * THETA_LIMIT_EXPLICIT;
                    0.0
                } else {
                    theta_dot + DT * theta_ddot
                };
                [theta_next, theta_dot_next, omega_next, omega_dot_next]
            }
        }
    }
}

impl Plant for Bicycle {
    fn name(&self) -> &'static str {
        "bicycle"
    }

    fn state_names(&self) -> Vec<String> {
        vec![
            "theta [rad]".into(),
            "theta_dot [rad/s]".into(),
            "omega [rad]".into(),
            "omega_dot [rad/s]".into(),
        ]
    }

    /// τ on \[−2, 2\] N m then d on [−0.02, 0.02] m, 8 bits each (65 536 joint actions,
    /// 16 comparisons); τ first is the spec's \[DEFAULT\] search order.
    fn action_variables(&self) -> Vec<ActionVariable> {
        vec![
            ActionVariable::new("torque [N m]", -TAU_MAX, TAU_MAX, 256),
            ActionVariable::new("displacement [m]", -D_MAX, D_MAX, 256),
        ]
    }

    /// γ = 0.9 (thesis §6.3).
    fn gamma(&self) -> f64 {
        0.9
    }

    /// The configured start distribution (spec §3.6).
    fn training_start(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        match self.start {
            BicycleStart::Perturbed => [PI / 100.0, 0.1, PI / 1200.0, 0.05]
                .iter()
                .map(|half| half * (2.0 * rng.gen::<f64>() - 1.0))
                .collect(),
            BicycleStart::Zero => vec![0.0; 4],
        }
    }

    /// Same distribution as training (spec §3.6 \[DEFAULT\]).
    fn test_start(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        self.training_start(rng)
    }

    /// Random training trajectories are truncated after 20 steps (thesis §6.3).
    fn training_horizon(&self) -> usize {
        20
    }

    /// 30 000 steps = 300 s (thesis §6.3).
    fn test_horizon(&self) -> usize {
        30_000
    }
    fn mirror_symmetric(&self) -> bool {
        true
    }
    /// The next state without noise (linearisation for the references).
    fn nominal_next(&self, state: &[f64], action: &[f64]) -> Vec<f64> {
        let s = [
            component(state, 0),
            component(state, 1),
            component(state, 2),
            component(state, 3),
        ];
        self.integrate(s, component(action, 0), component(action, 1))
            .to_vec()
    }
    /// `action` = (τ, d). One noise draw w ~ U\[−m, m\] is added to d (not clipped) each
    /// step, even when m = 0, so the random stream does not depend on m. Reward
    /// 1 − |ω′|/(π/15) while |ω′| ≤ π/15; otherwise 0 and terminal (spec §3.5).
    fn step(&self, state: &[f64], action: &[f64], rng: &mut ChaCha8Rng) -> Step {
        let tau = component(action, 0);
        let d = component(action, 1);
        let w = self.noise_magnitude * (2.0 * rng.gen::<f64>() - 1.0);
        let s = [
            component(state, 0),
            component(state, 1),
            component(state, 2),
            component(state, 3),
        ];
        let next = self.integrate(s, tau, d + w);
        let terminal = next[2].abs() > OMEGA_LIMIT;
        Step::falls_or(&next, terminal, || 1.0 - next[2].abs() / OMEGA_LIMIT)
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_rng as rng;
    use super::*;

    fn semi() -> Bicycle {
        Bicycle::default()
    }

    fn explicit() -> Bicycle {
        Bicycle {
            integrator: BicycleIntegrator::Explicit,
            ..Bicycle::default()
        }
    }

    fn close4(got: [f64; 4], want: [f64; 4], tol: f64) -> bool {
        got.iter().zip(want).all(|(g, w)| (g - w).abs() < tol)
    }

    /// Noise-free constant-action fall time (1-based step whose |ω′| > π/15) and the
    /// state at the fall.
    fn fall_time(bike: &Bicycle, s0: [f64; 4], tau: f64, dpw: f64) -> (Option<usize>, [f64; 4]) {
        let mut s = s0;
        for t in 1..=10_000 {
            s = bike.integrate(s, tau, dpw);
            if s[2].abs() > OMEGA_LIMIT {
                return (Some(t), s);
            }
        }
        (None, s)
    }

    fn grid(min: f64, max: f64) -> Vec<f64> {
        (0..256)
            .map(|k| min + (max - min) * k as f64 / 255.0)
            .collect()
    }

    /// Episode lengths through `Plant::step` until the fall (cap 30 000).
    fn episode_lengths(
        bike: &Bicycle,
        random_policy: bool,
        episodes: usize,
        seed: u64,
    ) -> Vec<usize> {
        let (taus, ds) = (grid(-TAU_MAX, TAU_MAX), grid(-D_MAX, D_MAX));
        let mut r = rng(seed);
        (0..episodes)
            .map(|_| {
                let mut s = bike.training_start(&mut r);
                for t in 1..=bike.test_horizon() {
                    let a = if random_policy {
                        [taus[r.gen_range(0..256)], ds[r.gen_range(0..256)]]
                    } else {
                        [0.0, 0.0]
                    };
                    let st = bike.step(&s, &a, &mut r);
                    if st.terminal {
                        return t;
                    }
                    s = st.next;
                }
                bike.test_horizon()
            })
            .collect()
    }

    /// §3.2: derived constants.
    #[test]
    fn constants() {
        assert!((V - 2.7778).abs() < 1e-4);
        assert!((SIGMA_DOT - 8.169935).abs() < 1e-6);
        assert!((I_BC - 149.69).abs() < 1e-2);
        assert!((I_DC - 0.19652).abs() < 1e-5);
        assert!((I_DV - 0.29478).abs() < 1e-5);
        assert!((I_DL - 0.09826).abs() < 1e-5);
        assert!((THETA_LIMIT_EXPLICIT - 1.3962634).abs() < 1e-7);
    }

    /// Check 1: the upright state is an exact equilibrium under zero action and zero
    /// noise for any number of steps (needs sgn(0) = 0), with both integrators and
    /// through `Plant::step` with noise off.
    #[test]
    fn equilibrium_is_exact() {
        for bike in [semi(), explicit()] {
            let mut s = [0.0; 4];
            for _ in 0..30_000 {
                s = bike.integrate(s, 0.0, 0.0);
            }
            assert_eq!(s, [0.0; 4]);
        }
        assert_eq!(accelerations(&[0.0; 4], 0.0, 0.0), (0.0, 0.0));
        let quiet = Bicycle {
            noise_magnitude: 0.0,
            start: BicycleStart::Zero,
            ..Bicycle::default()
        };
        let mut r = rng(1);
        let mut s = quiet.test_start(&mut r);
        for _ in 0..1000 {
            let st = quiet.step(&s, &[0.0, 0.0], &mut r);
            assert!(!st.terminal && st.reward == 1.0);
            s = st.next;
        }
        assert_eq!(s, vec![0.0; 4]);
    }

    /// Check 2: accelerations at the listed points (printed to 10 decimals: 1e-9).
    #[test]
    fn accelerations_match_spec() {
        let cases = [
            ([0.1, 0.0, 0.01, 0.0], 0.0, 0.0, (0.0, -0.2873238159)),
            ([0.0; 4], 2.0, 0.02, (20.3541624262, 0.0983811012)),
            (
                [0.0, 0.5, 0.05, -0.1],
                -1.0,
                -0.01,
                (-7.7261008210, 0.1766422972),
            ),
        ];
        for (s, tau, dpw, (tdd, odd)) in cases {
            let (a, b) = accelerations(&s, tau, dpw);
            assert!(
                (a - tdd).abs() < 1e-9 && (b - odd).abs() < 1e-9,
                "{s:?}: ({a}, {b})"
            );
        }
    }

    /// Checks 3 and 4: single steps, both integrators (1e-9; values printed to 10 decimals).
    #[test]
    fn one_step_values() {
        let z = [0.0; 4];
        let want_semi = [0.0020354162, 0.2035416243, 0.0000098381, 0.0009838110];
        assert!(
            close4(semi().integrate(z, 2.0, 0.02), want_semi, 1e-9),
            "{:?}",
            semi().integrate(z, 2.0, 0.02)
        );
        let want_exp = [0.0, 0.2035416243, 0.0, 0.0009838110];
        assert!(close4(explicit().integrate(z, 2.0, 0.02), want_exp, 1e-9));

        let s = [0.1, 0.0, 0.01, 0.0];
        assert!(close4(
            semi().integrate(s, 0.0, 0.0),
            [0.1, 0.0, 0.0099712676, -0.0028732382],
            1e-9
        ));
        assert!(close4(
            explicit().integrate(s, 0.0, 0.0),
            [0.1, 0.0, 0.01, -0.0028732382],
            1e-9
        ));
    }

    /// Check 5: noise-free fall times, θ saturation, and θ̇ at the fall.
    #[test]
    fn fall_times() {
        let s0 = [0.0, 0.0, 0.01, 0.0];
        assert_eq!(fall_time(&semi(), s0, 0.0, 0.0).0, Some(119));
        assert_eq!(fall_time(&explicit(), s0, 0.0, 0.0).0, Some(121));
        assert_eq!(fall_time(&semi(), [0.0; 4], 0.0, 0.02).0, Some(104));
        assert_eq!(fall_time(&semi(), [0.0; 4], 0.0, 0.04).0, Some(89));

        let (t, s) = fall_time(&semi(), [0.0; 4], 2.0, 0.0);
        assert_eq!(t, Some(48));
        assert_eq!(s[0], THETA_LIMIT_SEMI);
        assert!((s[1] - 14.5).abs() < 0.1, "θ̇ at fall {}", s[1]);
        let (t, s) = fall_time(&explicit(), [0.0; 4], 2.0, 0.0);
        assert_eq!(t, Some(51));
        assert_eq!((s[0], s[1]), (THETA_LIMIT_EXPLICIT, 0.0));

        // The same through `Plant::step` (noise off, d = 0.02 chosen): terminal at 104.
        let quiet = Bicycle {
            noise_magnitude: 0.0,
            ..Bicycle::default()
        };
        let mut r = rng(5);
        let mut s = vec![0.0; 4];
        let mut t = 0;
        loop {
            t += 1;
            let st = quiet.step(&s, &[0.0, 0.02], &mut r);
            if st.terminal {
                assert_eq!(st.reward, 0.0);
                break;
            }
            s = st.next;
        }
        assert_eq!(t, 104);
    }

    /// Check 6: noise only from zero falls after ≈ 170 steps (range ≈ 129–299); the random
    /// policy from the default start never falls within 20 steps (min ≈ 57) and lasts
    /// ≈ 93 steps on average. Fixed seeds, asserted as ranges.
    #[test]
    fn stochastic_fall_times() {
        let noise_only = Bicycle {
            start: BicycleStart::Zero,
            ..Bicycle::default()
        };
        let lens = episode_lengths(&noise_only, false, 2000, 6);
        let mean = lens.iter().sum::<usize>() as f64 / lens.len() as f64;
        let (min, max) = (*lens.iter().min().unwrap(), *lens.iter().max().unwrap());
        assert!((160.0..=180.0).contains(&mean), "noise-only mean {mean}");
        assert!(
            (110..=140).contains(&min) && (260..=360).contains(&max),
            "noise-only range {min}..{max}"
        );

        let lens = episode_lengths(&Bicycle::default(), true, 2000, 7);
        let mean = lens.iter().sum::<usize>() as f64 / lens.len() as f64;
        let min = *lens.iter().min().unwrap();
        assert!(min > 20, "a random trajectory fell within 20 steps ({min})");
        assert!((50..=65).contains(&min), "random-policy min {min}");
        assert!((88.0..=98.0).contains(&mean), "random-policy mean {mean}");
    }

    /// Check 7: negating (θ, θ̇, ω, ω̇, τ, d + w) negates the next state. Every term is an
    /// odd function evaluated on negated inputs, so this holds to rounding (1e-15).
    #[test]
    fn mirror_symmetry() {
        let mut r = rng(8);
        for bike in [semi(), explicit()] {
            for _ in 0..2000 {
                let s = [
                    r.gen_range(-1.4..1.4),
                    r.gen_range(-5.0..5.0),
                    r.gen_range(-0.2..0.2),
                    r.gen_range(-2.0..2.0),
                ];
                let (tau, dpw) = (r.gen_range(-2.0..2.0), r.gen_range(-0.04..0.04));
                let p = bike.integrate(s, tau, dpw);
                let m = bike.integrate(s.map(|x| -x), -tau, -dpw);
                for i in 0..4 {
                    assert!((p[i] + m[i]).abs() <= 1e-15 * p[i].abs().max(1.0), "{s:?}");
                }
            }
        }
    }

    /// Check 8 (and §3.5): reward 1 − |ω′|/(π/15) in \[0, 1\] while upright, 1 only at
    /// ω′ = 0, 0 and terminal past π/15; boundary |ω′| = π/15 is not a fall.
    #[test]
    fn reward_range() {
        let bike = Bicycle::default();
        let mut r = rng(9);
        for _ in 0..5000 {
            let s = bike.training_start(&mut r);
            let st = bike.step(
                &s,
                &[r.gen_range(-2.0..2.0), r.gen_range(-0.02..0.02)],
                &mut r,
            );
            let om = st.next[2];
            assert!(!st.terminal);
            assert!((0.0..=1.0).contains(&st.reward));
            assert!((st.reward - (1.0 - 15.0 * om.abs() / PI)).abs() < 1e-12);
            assert_eq!(st.reward == 1.0, om == 0.0);
        }
        let quiet = Bicycle {
            noise_magnitude: 0.0,
            ..Bicycle::default()
        };
        // ω′ = 0 exactly: reward 1.
        assert_eq!(quiet.step(&[0.0; 4], &[0.0, 0.0], &mut r).reward, 1.0);
        // Past the limit: reward 0, terminal.
        let st = quiet.step(&[0.0, 0.0, 0.3, 0.0], &[0.0, 0.0], &mut r);
        assert!(st.terminal && st.reward == 0.0);
        // Just inside: small positive reward.
        let st = quiet.step(&[0.0, 0.0, OMEGA_LIMIT - 1e-3, 0.0], &[0.0, 0.0], &mut r);
        assert!(!st.terminal && st.reward > 0.0 && st.reward < 0.01);
    }

    /// §3.1: noise is uniform on d only, within ±0.02, and d + w is not clipped.
    #[test]
    fn noise_on_displacement_only() {
        let bike = Bicycle::default();
        let (mut a, mut b) = (rng(10), rng(10));
        let s = [0.01, -0.05, 0.002, 0.01];
        let mut max_w: f64 = 0.0;
        for _ in 0..2000 {
            let w = 0.02 * (2.0 * b.gen::<f64>() - 1.0);
            max_w = max_w.max(w.abs());
            let st = bike.step(&s, &[1.5, 0.02], &mut a);
            assert_eq!(st.next, bike.integrate(s, 1.5, 0.02 + w).to_vec());
        }
        assert!(max_w > 0.0199 && max_w <= 0.02);
    }

    /// Configuration: action variables in order (τ, d), γ, horizons, start distributions.
    #[test]
    fn configuration_and_starts() {
        let bike = Bicycle::default();
        assert_eq!(bike.integrator, BicycleIntegrator::SemiImplicit);
        assert_eq!(bike.noise_magnitude, 0.02);
        assert_eq!(bike.start, BicycleStart::Perturbed);
        assert_eq!(bike.name(), "bicycle");
        assert_eq!(bike.state_names().len(), 4);
        let av = bike.action_variables();
        assert_eq!(av.len(), 2);
        assert_eq!((av[0].min, av[0].max, av[0].levels), (-2.0, 2.0, 256));
        assert_eq!((av[1].min, av[1].max, av[1].levels), (-0.02, 0.02, 256));
        assert!(av[0].name.starts_with("torque") && av[1].name.starts_with("displacement"));
        assert_eq!(bike.gamma(), 0.9);
        assert_eq!((bike.training_horizon(), bike.test_horizon()), (20, 30_000));
        let half = [PI / 100.0, 0.1, PI / 1200.0, 0.05];
        let mut r = rng(11);
        let mut hi = [0.0f64; 4];
        for i in 0..4000 {
            let s = if i % 2 == 0 {
                bike.training_start(&mut r)
            } else {
                bike.test_start(&mut r)
            };
            for j in 0..4 {
                assert!(s[j].abs() <= half[j]);
                hi[j] = hi[j].max(s[j].abs());
            }
        }
        for j in 0..4 {
            assert!(hi[j] > 0.99 * half[j]);
        }
        let zero = Bicycle {
            start: BicycleStart::Zero,
            ..Bicycle::default()
        };
        assert_eq!(zero.training_start(&mut r), vec![0.0; 4]);
        assert_eq!(zero.test_start(&mut r), vec![0.0; 4]);
    }

    /// No panics on short or non-finite input; NaN propagates.
    #[test]
    fn no_panic_on_bad_input() {
        let mut r = rng(12);
        for bike in [semi(), explicit()] {
            let st = bike.step(&[], &[], &mut r);
            assert!(st.next.iter().all(|x| x.is_nan()));
            let st = bike.step(&[f64::NAN, 0.0, 0.0, 0.0], &[0.0, 0.0], &mut r);
            assert!(st.next[0].is_nan());
            let _ = bike.step(
                &[f64::INFINITY, 1.0, f64::NEG_INFINITY, 1.0],
                &[f64::INFINITY, f64::NAN],
                &mut r,
            );
            let _ = accelerations(&[1e-300, 0.0, 0.0, 0.0], 0.0, 0.0);
        }
    }
}
