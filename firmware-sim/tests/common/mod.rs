//! Helpers shared by the integration tests.

/// A command's output that must have succeeded: its stdout and the JSON object on its last
/// line.
#[allow(dead_code)] // Not every test file runs a command.
pub fn json_last(out: std::process::Output) -> (String, serde_json::Value) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let last = text.lines().last().unwrap_or_default();
    let v = serde_json::from_str(last).unwrap_or_else(|e| panic!("{e}: {text}"));
    (text, v)
}

/// A pendulum blob trained through the library (the same code the bas-train CLI runs) and
/// exported: `episodes` random episodes under `seed`, with `kernel`.
#[allow(dead_code)] // Not every test file trains.
pub fn pendulum_blob(kernel: bas_embedded::Kernel, episodes: usize, seed: u64) -> Vec<u8> {
    let domain = bas_train::plant::Domain::Pendulum;
    let mut cfg = bas_train::train::TrainConfig::thesis(domain, bas_train::train::Method::BasLspi);
    cfg.kernel = kernel;
    let plant = domain.plant();
    let m = bas_train::train::train_domain(
        domain,
        plant.as_ref(),
        episodes,
        seed,
        &cfg,
        vec![],
        |_| {},
    )
    .unwrap();
    bas_train::export::export(&m).unwrap().0
}
