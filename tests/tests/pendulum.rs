//! The spine end to end: train by action search, export, load the blob in bas-embedded,
//! balance the pendulum in fixed point.
use std::sync::OnceLock;

use bas_embedded::AnyPolicy;
use bas_train::eval::{self, blob_controller, both_codes, evaluate, load_controller};
use bas_train::export::export;
use bas_train::model::Model;
use bas_train::plant::Domain;
use bas_train::train::{train_domain, Method, TrainConfig};

/// 10^4 states from closed-loop trajectories of `ctl` (4 episodes of 2500 steps, seed 11).
fn closed_loop(
    plant: &dyn bas_train::plant::Plant,
    ctl: &(dyn Fn(&[f64]) -> Vec<f64> + Sync),
) -> Vec<Vec<f64>> {
    let mut states = Vec::new();
    for i in 0..4 {
        let mut rng = eval::episode_rng(11, i);
        eval::episode(plant, ctl, &mut rng, 2500, |s| states.push(s.to_vec()));
    }
    states
}

/// The model of the README's commands: the pendulum, 1000 episodes, seed 1.
fn train_readme_model() -> Model {
    let plant = Domain::Pendulum.plant();
    let cfg = TrainConfig::thesis(Domain::Pendulum, Method::BasLspi);
    train_domain(
        Domain::Pendulum,
        plant.as_ref(),
        1000,
        1,
        &cfg,
        vec![],
        |_| {},
    )
    .unwrap()
}

/// The model and blob of the README's commands (1000 episodes, seed 1), trained once.
fn trained() -> &'static (Model, Vec<u8>) {
    static CELL: OnceLock<(Model, Vec<u8>)> = OnceLock::new();
    CELL.get_or_init(|| {
        let model = train_readme_model();
        let (blob, _) = export(&model).unwrap();
        (model, blob)
    })
}

#[test]
fn fixed_point_controller_balances_every_episode() {
    let (_, blob) = trained();
    let controller = load_controller(blob).unwrap();
    let plant = Domain::Pendulum.plant();
    let report = evaluate(plant.as_ref(), &blob_controller(&controller), 20, 7);
    // The bar: every test episode reaches 3000 steps and the mean total is ≥ 2600
    // (a float prototype of this method earned about 2760).
    assert_eq!(report.balanced_fraction, 1.0, "{report:?}");
    assert!(
        report.mean_return >= 2600.0,
        "mean return {}",
        report.mean_return
    );
}

#[test]
fn fixed_point_and_f64_pick_the_same_code_on_closed_loop_states() {
    let (model, blob) = trained();
    let fixed = load_controller(blob).unwrap();
    let float = model.compile().unwrap();
    let plant = Domain::Pendulum.plant();
    let ctl = blob_controller(&fixed);
    // 10^4 states from closed-loop trajectories (4 episodes of 2500 steps).
    let states = closed_loop(plant.as_ref(), &ctl);
    assert_eq!(
        states.len(),
        10_000,
        "the controller must balance to give 10^4 states"
    );
    let same = states.iter().filter(|s| {
        let (a, b) = both_codes(&fixed, &float, s).unwrap();
        a == b
    });
    let agreement = same.count() as f64 / states.len() as f64;
    assert!(
        agreement >= 0.99,
        "fixed point and f64 agree on only {:.2} % of states",
        100.0 * agreement
    );
    // The weights' rounding alone changes nothing: the disagreements come from the kernel
    // table, whose error bound bas-embedded's own tests state.
    let dequantised = fixed.policy().dequantise();
    let same_weights = states
        .iter()
        .filter(|s| dequantised.decide(s).unwrap() == float.decide(s).unwrap());
    assert!(same_weights.count() as f64 / states.len() as f64 >= 0.999);
}

#[test]
fn every_bit_flip_and_truncation_of_the_blob_is_refused() {
    let (_, blob) = trained();
    for i in 0..blob.len() {
        for bit in 0..8 {
            let mut b = blob.clone();
            b[i] ^= 1 << bit;
            assert!(
                AnyPolicy::from_blob(&b).is_err(),
                "flip of byte {i} bit {bit} accepted"
            );
        }
    }
    for n in 0..blob.len() {
        assert!(
            AnyPolicy::from_blob(&blob[..n]).is_err(),
            "truncation to {n} bytes accepted"
        );
    }
    let mut longer = blob.clone();
    longer.push(0);
    assert!(AnyPolicy::from_blob(&longer).is_err());
}

#[test]
fn same_seed_gives_the_same_model_and_blob() {
    let (model, blob) = trained();
    let again = train_readme_model();
    assert_eq!(
        serde_json::to_string(&again).unwrap(),
        serde_json::to_string(model).unwrap()
    );
    assert_eq!(&export(&again).unwrap().0, blob);
}

/// The f32 controller (what a Cortex-M4F runs with `--arith f32`) against f64 on the same
/// blob's weights (dequantised) and the same readings, and against the fixed-point
/// controller, on 10^4 closed-loop states: the rates are printed; the bound asserted is the
/// fixed-point controller's own (≥ 99 % the same code as f64), and every f32 decision is
/// within one code of f64's on at least 99.9 % of the states. The kernels' own bounds are
/// tested in bas-embedded (`num::f32`).
#[test]
fn f32_controller_agrees_with_f64_and_fixed_point_on_closed_loop_states() {
    use bas_embedded::num::input_from_f64;
    use bas_embedded::AnyControllerF32;
    let (_, blob) = trained();
    let fixed = load_controller(blob).unwrap();
    let single = AnyControllerF32::from_blob(blob).unwrap();
    let float = fixed.policy().dequantise();
    let plant = Domain::Pendulum.plant();
    let ctl = blob_controller(&fixed);
    let states = closed_loop(plant.as_ref(), &ctl);
    assert_eq!(states.len(), 10_000);
    let (mut same_f64, mut near_f64, mut same_fixed, mut fixed_f64) = (0usize, 0usize, 0, 0);
    for s in &states {
        let input: Vec<_> = s.iter().map(|&x| input_from_f64(x)).collect();
        let a = single.decide(&input).unwrap().codes[0];
        let b = float.decide(&eval::readings(s)).unwrap().codes[0];
        let c = fixed.decide(&input).unwrap().codes[0];
        same_f64 += usize::from(a == b);
        near_f64 += usize::from(a.abs_diff(b) <= 1);
        same_fixed += usize::from(a == c);
        fixed_f64 += usize::from(c == b);
    }
    let pct = |n: usize| 100.0 * n as f64 / states.len() as f64;
    println!(
        "f32 against f64: the same code on {:.2} %, within one code on {:.2} %; f32 against \
         fixed point: {:.2} %; fixed point against f64: {:.2} %",
        pct(same_f64),
        pct(near_f64),
        pct(same_fixed),
        pct(fixed_f64)
    );
    assert!(pct(same_f64) >= 99.0, "{:.2} %", pct(same_f64));
    assert!(pct(near_f64) >= 99.9, "{:.2} %", pct(near_f64));
    // The f32 controller balances the pendulum like the fixed-point one.
    let f32_ctl = |s: &[f64]| {
        let input: Vec<_> = s.iter().map(|&x| input_from_f64(x)).collect();
        let code = single.decide(&input).unwrap().codes[0];
        vec![single.action_value(0, code)]
    };
    let report = evaluate(plant.as_ref(), &f32_ctl, 20, 7);
    println!("f32 controller: mean return {:.1}", report.mean_return);
    assert_eq!(report.balanced_fraction, 1.0, "{report:?}");
}
