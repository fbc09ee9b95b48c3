//! Double integrator with constraints (thesis §6.2; spec `domains.md` §2).
//!
//! State (p, v), acceleration a ∈ \[−1, 1\], ṗ = v, v̇ = a, Δt = 0.5 s, |p| ≤ 1 and |v| ≤ 1.
//! No public implementation of this variant exists, so the discretisation, reward
//! convention and violation rule are options; `Default` is the spec's \[DEFAULT\]s.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{component, ActionVariable, Plant, Step};

/// Control interval Δt \[s\] (thesis: 500 ms "to make the problem more challenging").
pub const DT: f64 = 0.5;
/// Bound on |p| and on |v| (thesis §6.2).
pub const LIMIT: f64 = 1.0;

plant_choice! {
    /// How the continuous dynamics are turned into a 0.5 s transition (spec §2.2).
    pub enum Discretisation {
        /// Exact zero-order hold: p′ = p + vΔt + aΔt²/2, v′ = v + aΔt (\[DEFAULT\]; RK4 agrees).
        #[default]
        ExactZoh,
        /// Explicit Euler: p′ = p + vΔt with the old v (not exact at Δt = 0.5).
        ExplicitEuler,
        /// Semi-implicit Euler: p′ = p + v′Δt with the new v (not exact at Δt = 0.5).
        SemiImplicitEuler,
    }
}

plant_choice! {
    /// Which position enters the cost p² + a² (the thesis does not say; spec §2.3).
    pub enum RewardConvention {
        /// r_t = −(p_t² + a_t²): the position of the state the action is taken in (\[DEFAULT\]).
        #[default]
        CurrentPosition,
        /// r_t = −(p_{t+1}² + a_t²): the position of the next state.
        NextPosition,
    }
}

/// What happens when the next state leaves |p| ≤ 1, |v| ≤ 1 (not in the thesis; spec §2.4).
/// Ending with reward 0 would be wrong: every reward is negative, so leaving would pay.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ViolationRule {
    /// The transition is terminal (absorbing) and its reward is `penalty` in place of the
    /// step reward (\[DEFAULT\], penalty −50; it must be ≤ −50 so that leaving never pays).
    Terminate {
        /// Reward of the violating transition.
        penalty: f64,
    },
    /// Clip p and v to \[−1, 1\]; never terminal (measured to make every method fail).
    Clip,
}

impl Default for ViolationRule {
    fn default() -> Self {
        ViolationRule::Terminate { penalty: -50.0 }
    }
}

/// The double-integrator plant; deterministic (the thesis mentions no noise).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DoubleIntegrator {
    /// Discretisation of ṗ = v, v̇ = a over Δt.
    pub discretisation: Discretisation,
    /// Which position enters the reward.
    pub reward: RewardConvention,
    /// Handling of constraint violations.
    pub violation: ViolationRule,
}

impl DoubleIntegrator {
    /// One unconstrained transition of Δt under constant acceleration `a` with the
    /// configured discretisation (no clipping, no violation check).
    pub fn integrate(&self, state: [f64; 2], a: f64) -> [f64; 2] {
        let [p, v] = state;
        let v_next = v + a * DT;
        let p_next = match self.discretisation {
            Discretisation::ExactZoh => p + v * DT + a * DT * DT / 2.0,
            Discretisation::ExplicitEuler => p + v * DT,
            Discretisation::SemiImplicitEuler => p + v_next * DT,
        };
        [p_next, v_next]
    }
}

impl Plant for DoubleIntegrator {
    fn name(&self) -> &'static str {
        "double-integrator"
    }

    fn state_names(&self) -> Vec<String> {
        vec!["position".into(), "velocity".into()]
    }

    /// One variable, 8 bits on \[−1, 1\] (thesis §6.2).
    fn action_variables(&self) -> Vec<ActionVariable> {
        vec![ActionVariable::new("acceleration", -1.0, 1.0, 256)]
    }

    /// γ = 0.98 (thesis §6.2).
    fn gamma(&self) -> f64 {
        0.98
    }

    /// (p0, v0) ~ U\[−1, 1\]² (spec §2.5 \[DEFAULT\]); the thesis gives no distribution.
    fn training_start(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        (0..2)
            .map(|_| LIMIT * (2.0 * rng.gen::<f64>() - 1.0))
            .collect()
    }

    /// Exactly (1, 0), the largest allowed position at rest (thesis §6.2).
    fn test_start(&self, _rng: &mut ChaCha8Rng) -> Vec<f64> {
        vec![1.0, 0.0]
    }

    /// "Random episodes with a maximum length of 200 steps" (thesis §6.2).
    fn training_horizon(&self) -> usize {
        200
    }

    /// At most 200 steps from (1, 0) (thesis §6.2).
    fn test_horizon(&self) -> usize {
        200
    }
    fn mirror_symmetric(&self) -> bool {
        true
    }
    /// The next state without noise (linearisation for the references).
    fn nominal_next(&self, state: &[f64], action: &[f64]) -> Vec<f64> {
        self.integrate(
            [component(state, 0), component(state, 1)],
            component(action, 0),
        )
        .to_vec()
    }
    /// Deterministic transition; `rng` is not used. A next state on the boundary
    /// (|p′| = 1 or |v′| = 1) is allowed. Under `Terminate` the violating next state is
    /// returned unclipped; under `Clip` the `NextPosition` reward uses the clipped p′.
    fn step(&self, state: &[f64], action: &[f64], _rng: &mut ChaCha8Rng) -> Step {
        let p = component(state, 0);
        let a = component(action, 0);
        let next = self.integrate([p, component(state, 1)], a);
        let violated = next[0].abs() > LIMIT || next[1].abs() > LIMIT;
        let cost = |pos: f64| -(pos * pos + a * a);
        match self.violation {
            ViolationRule::Terminate { penalty } if violated => Step {
                next: next.to_vec(),
                reward: penalty,
                terminal: true,
            },
            ViolationRule::Terminate { .. } | ViolationRule::Clip => {
                let next = match self.violation {
                    ViolationRule::Clip => next.map(|x| x.clamp(-LIMIT, LIMIT)),
                    _ => next,
                };
                let reward = match self.reward {
                    RewardConvention::CurrentPosition => cost(p),
                    RewardConvention::NextPosition => cost(next[0]),
                };
                Step {
                    next: next.to_vec(),
                    reward,
                    terminal: false,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_rng as rng;
    use super::*;

    fn grid() -> Vec<f64> {
        (0..256).map(|k| -1.0 + 2.0 * k as f64 / 255.0).collect()
    }

    type M2 = [[f64; 2]; 2];
    const A: M2 = [[1.0, DT], [0.0, 1.0]];
    const B: [f64; 2] = [DT * DT / 2.0, DT];

    /// Discounted LQR for x′ = Ax + Ba, per-step cost xᵀQx + 2xᵀN a + R a², by iterating the
    /// Riccati map; returns (P, K) with a = −Kx and V*(x) = −xᵀPx.
    fn dlqr(q: M2, n: [f64; 2], r: f64, gamma: f64) -> (M2, [f64; 2]) {
        let mut p = [[0.0; 2]; 2];
        let mut k = [0.0; 2];
        for _ in 0..100_000 {
            // PB, BᵀPB, AᵀPA, AᵀPB
            let pb = [
                p[0][0] * B[0] + p[0][1] * B[1],
                p[1][0] * B[0] + p[1][1] * B[1],
            ];
            let bpb = B[0] * pb[0] + B[1] * pb[1];
            let mut apa = [[0.0; 2]; 2];
            for i in 0..2 {
                for j in 0..2 {
                    for a in 0..2 {
                        for b in 0..2 {
                            apa[i][j] += A[a][i] * p[a][b] * A[b][j];
                        }
                    }
                }
            }
            let apb = [
                A[0][0] * pb[0] + A[1][0] * pb[1],
                A[0][1] * pb[0] + A[1][1] * pb[1],
            ];
            let g = [n[0] + gamma * apb[0], n[1] + gamma * apb[1]];
            let denom = r + gamma * bpb;
            k = [g[0] / denom, g[1] / denom];
            let mut next = [[0.0; 2]; 2];
            for i in 0..2 {
                for j in 0..2 {
                    next[i][j] = q[i][j] + gamma * apa[i][j] - g[i] * g[j] / denom;
                }
            }
            let change = (0..4)
                .map(|e| (next[e / 2][e % 2] - p[e / 2][e % 2]).abs())
                .fold(0.0, f64::max);
            p = next;
            if change < 1e-15 {
                break;
            }
        }
        (p, k)
    }

    /// Runs the plant from (1, 0) for 200 steps under a = −Kx; returns the undiscounted
    /// total, max |a|, max |v|, and whether any transition was terminal.
    fn run_lqr(plant: &DoubleIntegrator, k: [f64; 2]) -> (f64, f64, f64, bool) {
        let mut r = rng(0);
        let mut s = plant.test_start(&mut r);
        let (mut total, mut max_a, mut max_v, mut term) = (0.0, 0.0f64, 0.0f64, false);
        for _ in 0..plant.test_horizon() {
            let a = -(k[0] * s[0] + k[1] * s[1]);
            max_a = max_a.max(a.abs());
            let st = plant.step(&s, &[a], &mut r);
            total += st.reward;
            term |= st.terminal;
            s = st.next;
            max_v = max_v.max(s[1].abs());
        }
        (total, max_a, max_v, term)
    }

    /// Random-policy episode lengths (mean, median, max) under terminate-on-violation.
    fn random_lengths(from_test_start: bool, episodes: usize, seed: u64) -> (f64, usize, usize) {
        let plant = DoubleIntegrator::default();
        let g = grid();
        let mut r = rng(seed);
        let mut lens = Vec::with_capacity(episodes);
        for _ in 0..episodes {
            let mut s = if from_test_start {
                plant.test_start(&mut r)
            } else {
                plant.training_start(&mut r)
            };
            let mut len = 0;
            while len < plant.training_horizon() {
                let st = plant.step(&s, &[g[r.gen_range(0..256)]], &mut r);
                len += 1;
                if st.terminal {
                    break;
                }
                s = st.next;
            }
            lens.push(len);
        }
        let mean = lens.iter().sum::<usize>() as f64 / episodes as f64;
        lens.sort_unstable();
        (mean, lens[episodes / 2], lens[episodes - 1])
    }

    /// Check 1 (and §2.2): one exact-ZOH step, and the explicit / semi-implicit values
    /// from (1, 0) with a = −1. All are dyadic or short decimals: tolerance 1e-12.
    #[test]
    fn one_step_values() {
        let exact = DoubleIntegrator::default();
        let close =
            |x: [f64; 2], y: [f64; 2]| (x[0] - y[0]).abs() < 1e-12 && (x[1] - y[1]).abs() < 1e-12;
        assert!(close(exact.integrate([1.0, 0.0], -1.0), [0.875, -0.5]));
        assert!(close(exact.integrate([0.5, -0.5], 0.3), [0.2875, -0.35]));
        let st = exact.step(&[0.5, -0.5], &[0.3], &mut rng(0));
        assert!(close([st.next[0], st.next[1]], [0.2875, -0.35]) && !st.terminal);
        let explicit = DoubleIntegrator {
            discretisation: Discretisation::ExplicitEuler,
            ..Default::default()
        };
        assert!(close(explicit.integrate([1.0, 0.0], -1.0), [1.0, -0.5]));
        let semi = DoubleIntegrator {
            discretisation: Discretisation::SemiImplicitEuler,
            ..Default::default()
        };
        assert!(close(semi.integrate([1.0, 0.0], -1.0), [0.75, -0.5]));
    }

    /// Check 2: k steps of constant a equal the closed form p_k = p0 + v0 kΔt + a(kΔt)²/2,
    /// v_k = v0 + a kΔt, to 1e-12 (k = 7 and others; unconstrained `integrate`).
    #[test]
    fn closed_form_constant_action() {
        let plant = DoubleIntegrator::default();
        let mut r = rng(2);
        for _ in 0..200 {
            let (p0, v0, a) = (
                r.gen_range(-1.0..1.0),
                r.gen_range(-1.0..1.0),
                r.gen_range(-1.0..1.0),
            );
            for k in [1usize, 2, 7, 13, 20] {
                let mut s = [p0, v0];
                for _ in 0..k {
                    s = plant.integrate(s, a);
                }
                let t = k as f64 * DT;
                assert!(
                    (s[0] - (p0 + v0 * t + a * t * t / 2.0)).abs() < 1e-12,
                    "k={k}"
                );
                assert!((s[1] - (v0 + a * t)).abs() < 1e-12, "k={k}");
            }
        }
    }

    /// Check 3: r(1, 0; a = −1) = −2 under the default convention; holding a = 0 from
    /// (1, 0) for 200 steps totals exactly −200 and never leaves the region.
    #[test]
    fn reward_and_do_nothing_baseline() {
        let plant = DoubleIntegrator::default();
        let mut r = rng(3);
        let st = plant.step(&[1.0, 0.0], &[-1.0], &mut r);
        assert_eq!(st.reward, -2.0);
        assert!(!st.terminal);
        let next = DoubleIntegrator {
            reward: RewardConvention::NextPosition,
            ..Default::default()
        };
        let st = next.step(&[1.0, 0.0], &[-1.0], &mut r);
        assert!((st.reward - -(0.875f64 * 0.875 + 1.0)).abs() < 1e-15);

        let mut s = plant.test_start(&mut r);
        let mut total = 0.0;
        for _ in 0..plant.test_horizon() {
            let st = plant.step(&s, &[0.0], &mut r);
            assert!(!st.terminal);
            total += st.reward;
            s = st.next;
        }
        assert_eq!(total, -200.0);
    }

    /// Check 4: the discounted LQR reference (Q = diag(1, 0), R = 1, γ = 0.98, exact
    /// discretisation). K to 1e-6 and the 4-decimal values to 1e-4; the policy run
    /// through the plant never violates the constraints (max |a| 0.687, max |v| 0.458).
    #[test]
    fn lqr_reference_values() {
        let plant = DoubleIntegrator::default();
        let (p, k) = dlqr([[1.0, 0.0], [0.0, 0.0]], [0.0, 0.0], 1.0, plant.gamma());
        assert!(
            (k[0] - 0.687328).abs() < 1e-6 && (k[1] - 1.160282).abs() < 1e-6,
            "K = {k:?}"
        );
        assert!((-p[0][0] - -3.2975).abs() < 1e-4, "V* = {}", -p[0][0]);
        let (total, max_a, max_v, term) = run_lqr(&plant, k);
        assert!((total - -3.3730).abs() < 1e-4, "total {total}");
        assert!(!term);
        assert!(
            (max_a - 0.687).abs() < 1e-3 && (max_v - 0.458).abs() < 1e-3,
            "{max_a} {max_v}"
        );

        // Alternative reward −(p_{t+1}² + a_t²): cost (Ax+Ba)ᵀQ(Ax+Ba) + a², i.e.
        // Q′ = AᵀQA, N = AᵀQB, R′ = 1 + BᵀQB.
        let alt = DoubleIntegrator {
            reward: RewardConvention::NextPosition,
            ..Default::default()
        };
        let q2 = [[1.0, DT], [DT, DT * DT]];
        let n2 = [B[0], DT * B[0]];
        let (p2, k2) = dlqr(q2, n2, 1.0 + B[0] * B[0], alt.gamma());
        assert!((-p2[0][0] - -2.3308).abs() < 1e-4, "V* alt = {}", -p2[0][0]);
        let (total2, _, _, term2) = run_lqr(&alt, k2);
        assert!((total2 - -2.3726).abs() < 1e-4, "total alt {total2}");
        assert!(!term2);
    }

    /// Check 5: random-policy episode lengths under terminate-on-violation: mean ≈ 5.3
    /// from U\[−1, 1\]² (median 4, max ≈ 70, never 200) and ≈ 4.5 from (1, 0). Fixed seeds.
    #[test]
    fn random_policy_episode_lengths() {
        let (mean, median, max) = random_lengths(false, 20000, 5);
        assert!((4.9..=5.7).contains(&mean), "mean {mean}");
        assert_eq!(median, 4);
        assert!((30..200).contains(&max), "max {max}");
        let (mean1, _, max1) = random_lengths(true, 20000, 6);
        assert!((4.1..=4.9).contains(&mean1), "mean from (1,0) {mean1}");
        assert!(max1 < 200);
    }

    /// §2.4: violations end the episode with the (configurable) penalty; the boundary
    /// itself is allowed; Clip keeps the state in the box and never terminates.
    #[test]
    fn violation_rules() {
        let mut r = rng(7);
        let plant = DoubleIntegrator::default();
        let st = plant.step(&[1.0, 0.0], &[1.0], &mut r);
        assert!(st.terminal);
        assert_eq!(st.reward, -50.0);
        assert_eq!(st.next, vec![1.125, 0.5]);
        // v′ = 1 exactly on the boundary: allowed.
        let st = plant.step(&[-0.5, 0.5], &[1.0], &mut r);
        assert_eq!(st.next, vec![-0.125, 1.0]);
        assert!(!st.terminal);
        let harsh = DoubleIntegrator {
            violation: ViolationRule::Terminate { penalty: -100.0 },
            ..Default::default()
        };
        assert_eq!(harsh.step(&[0.0, 1.0], &[1.0], &mut r).reward, -100.0);

        let clip = DoubleIntegrator {
            violation: ViolationRule::Clip,
            ..Default::default()
        };
        let st = clip.step(&[1.0, 0.0], &[1.0], &mut r);
        assert!(!st.terminal);
        assert_eq!(st.next, vec![1.0, 0.5]);
        assert_eq!(st.reward, -2.0);
        let g = grid();
        let mut s = clip.training_start(&mut r);
        for _ in 0..1000 {
            let st = clip.step(&s, &[g[r.gen_range(0..256)]], &mut r);
            assert!(!st.terminal && st.next.iter().all(|x| x.abs() <= 1.0));
            s = st.next;
        }
    }

    /// Configuration: action variable, γ, horizons, starts; deterministic (rng unused).
    #[test]
    fn configuration_and_starts() {
        let plant = DoubleIntegrator::default();
        assert_eq!(plant.discretisation, Discretisation::ExactZoh);
        assert_eq!(plant.reward, RewardConvention::CurrentPosition);
        assert_eq!(plant.violation, ViolationRule::Terminate { penalty: -50.0 });
        assert_eq!(plant.name(), "double-integrator");
        let av = plant.action_variables();
        assert_eq!(av.len(), 1);
        assert_eq!(
            (av[0].name.as_str(), av[0].min, av[0].max, av[0].levels),
            ("acceleration", -1.0, 1.0, 256)
        );
        assert_eq!(plant.gamma(), 0.98);
        assert_eq!((plant.training_horizon(), plant.test_horizon()), (200, 200));
        let mut r = rng(8);
        assert_eq!(plant.test_start(&mut r), vec![1.0, 0.0]);
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for _ in 0..2000 {
            let s = plant.training_start(&mut r);
            assert!(s.len() == 2 && s.iter().all(|x| x.abs() <= 1.0));
            lo = lo.min(s[0].min(s[1]));
            hi = hi.max(s[0].max(s[1]));
        }
        assert!(lo < -0.99 && hi > 0.99);
        let (mut r1, mut r2) = (rng(1), rng(2));
        assert_eq!(
            plant.step(&[0.3, 0.1], &[0.2], &mut r1),
            plant.step(&[0.3, 0.1], &[0.2], &mut r2)
        );
    }

    /// No panics on short or non-finite input.
    #[test]
    fn no_panic_on_bad_input() {
        let mut r = rng(9);
        for plant in [
            DoubleIntegrator::default(),
            DoubleIntegrator {
                violation: ViolationRule::Clip,
                ..Default::default()
            },
        ] {
            let st = plant.step(&[], &[], &mut r);
            assert!(st.next.iter().all(|x| x.is_nan()));
            let _ = plant.step(&[f64::INFINITY, f64::NAN], &[f64::NEG_INFINITY], &mut r);
        }
    }
}
