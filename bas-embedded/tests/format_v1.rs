//! Blobs of format version 1 (every dimension 2^bits codes, one schedule) still load and
//! decide as recorded: the fixtures are blobs the exporter wrote before version 2 (thesis,
//! Gaussian node tables, the full Gaussian grid, the double integrator's Q form, the
//! two-dimensional bicycle), each with the codes `bas-train act` answered on
//! closed-loop-like, saturated and non-finite readings. The codes were recorded then and
//! changed once, on purpose: when the thesis kernel's lookup went to Q7.25 nodes, 4 of the
//! pendulum's and 155 of the bicycle's codes moved by one, each to its f64 twin's decision
//! (the fixtures' headers say so). The thesis kernel's fixtures now decide as their f64
//! twins on every case.
// Tests may panic and index: that is how they fail.
#![allow(clippy::restriction)]

use bas_embedded::blob::{Header, FORMAT_VERSION};
use bas_embedded::num::input_from_f64;
use bas_embedded::{AnyController, AnyPolicy};

const FIXTURES: [&str; 5] = [
    "pendulum",
    "pendulum-gaussian",
    "pendulum-full",
    "double-integrator",
    "bicycle",
];

/// Readings and the codes answered to them.
type Case = (Vec<f64>, Vec<u16>);

fn fixture(name: &str) -> (Vec<u8>, Vec<Case>) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/v1/");
    let blob = std::fs::read(format!("{dir}{name}.bas")).unwrap();
    let text = std::fs::read_to_string(format!("{dir}{name}.decisions")).unwrap();
    let cases = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let (s, c) = l.split_once(';').unwrap();
            let s = s.split_whitespace().map(|x| x.parse().unwrap()).collect();
            let c = c.split_whitespace().map(|x| x.parse().unwrap()).collect();
            (s, c)
        })
        .collect();
    (blob, cases)
}

fn decide(controller: &AnyController<'_>, readings: &[f64]) -> Vec<u16> {
    let r: Vec<_> = readings.iter().map(|&x| input_from_f64(x)).collect();
    controller.decide(&r).unwrap().codes.to_vec()
}

#[test]
fn version_one_blobs_decide_as_they_did() {
    for name in FIXTURES {
        let (blob, cases) = fixture(name);
        assert_eq!(Header::read(&blob).unwrap().version, 1, "{name}");
        let controller = AnyController::from_blob(&blob).unwrap();
        // Version 1 knew only 2^bits levels and the sequential schedule.
        for d in &controller.action_space().dims {
            assert!(d.levels.is_power_of_two(), "{name}");
        }
        assert!(cases.len() > 300, "{name}");
        let twin = AnyPolicy::from_blob(&blob).unwrap().dequantise();
        for (i, (s, want)) in cases.iter().enumerate() {
            assert_eq!(&decide(&controller, s), want, "{name}, case {}", i + 1);
            if matches!(name, "pendulum" | "bicycle") {
                let r: Vec<f64> = s.iter().map(|&x| input_from_f64(x).to_num()).collect();
                let f64_codes = twin.decide(&r).unwrap().codes;
                assert_eq!(want[..], f64_codes[..], "{name}, case {}: f64", i + 1);
            }
        }
    }
}

/// The same policy written again is a version-2 blob that decides the same.
#[test]
fn version_one_policies_rewrite_as_version_two() {
    for name in FIXTURES {
        let (blob, cases) = fixture(name);
        let policy = AnyPolicy::from_blob(&blob).unwrap();
        let mut buf = vec![0u8; 64 * 1024];
        let n = policy.to_blob_with_tables(&[], &mut buf).unwrap();
        assert_eq!(Header::read(&buf[..n]).unwrap().version, FORMAT_VERSION);
        let again = AnyController::from_blob(&buf[..n]).unwrap();
        assert_eq!(again.policy(), &policy, "{name}");
        for (s, want) in &cases {
            assert_eq!(&decide(&again, s), want, "{name}");
        }
    }
}
