//! Spacings in the blob: listed values travel after the policy and read back through the
//! controller; a spacing changes no decision (the search works on codes); listed values that
//! are not a strictly increasing set from `min` to `max` are refused, CRC or not; and a
//! version-2 blob (no spacing) still loads, evenly spaced, and decides as before.
// Tests may panic and index: that is how they fail.
#![allow(clippy::restriction)]

mod common;
use bas_embedded::action::Spacing;
use bas_embedded::blob::{CRC_LEN, HEADER_LEN};
use bas_embedded::num::input_from_f64;
use bas_embedded::{AnyController, AnyPolicy, Dimension, Error};

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
const FIVE: [f32; 5] = [-50.0, -12.0, 0.0, 12.0, 50.0];

/// A two-state, one-action RBF policy over `dim` (its search points spread evenly over
/// `[min, max]`, whatever the spacing), quantised.
fn policy(dim: Dimension) -> AnyPolicy {
    AnyPolicy::quantise(&common::two_state_policy(dim, &[5, 6], 0)).unwrap()
}

fn listed() -> Dimension {
    Dimension {
        spacing: Spacing::Listed,
        ..Dimension::even(-50.0, 50.0, 5)
    }
}

fn write(p: &AnyPolicy, values: &[&[f32]]) -> Result<Vec<u8>, Error> {
    let mut buf = vec![0u8; 8192];
    let n = p.to_blob_parts(values, &[], &mut buf)?;
    buf.truncate(n);
    Ok(buf)
}

fn reseal(b: &mut [u8]) {
    let body = b.len() - CRC_LEN;
    let crc = CRC.checksum(&b[..body]);
    b[body..].copy_from_slice(&crc.to_le_bytes());
}

fn states() -> Vec<[f64; 2]> {
    (0..400)
        .map(|i| {
            let t = f64::from(i);
            [(t * 0.37).sin() * 1.2, (t * 0.11).cos() * 3.0]
        })
        .collect()
}

fn codes(c: &AnyController<'_>) -> Vec<u16> {
    states()
        .iter()
        .map(|s| {
            let r: Vec<_> = s.iter().map(|&x| input_from_f64(x)).collect();
            c.decide(&r).unwrap().codes[0]
        })
        .collect()
}

#[test]
fn listed_values_read_back_and_change_no_decision() {
    let p = policy(listed());
    let blob = write(&p, &[&FIVE]).unwrap();
    let c = AnyController::from_blob(&blob).unwrap();
    let got: Vec<f64> = (0..5).map(|k| c.action_value(0, k)).collect();
    assert_eq!(got, [-50.0, -12.0, 0.0, 12.0, 50.0]);
    assert_eq!(
        c.action_value(0, 9),
        50.0,
        "past the largest code reads the largest"
    );
    assert!(c.action_value(1, 0).is_nan());
    // Same weights, evenly spaced: the same codes for every state.
    let even = write(&policy(Dimension::even(-50.0, 50.0, 5)), &[]).unwrap();
    let e = AnyController::from_blob(&even).unwrap();
    let (a, b) = (codes(&c), codes(&e));
    assert_eq!(a, b);
    assert!(
        a.iter().any(|&k| k != a[0]),
        "a policy that always says one code"
    );
    assert_eq!(e.action_value(0, 1), -25.0);
    // The owned loader reads the same policy.
    assert_eq!(AnyPolicy::from_blob(&blob).unwrap(), *c.policy());
}

#[test]
fn named_spacings_are_computed_not_stored() {
    for spacing in [Spacing::Cubic, Spacing::Logarithmic] {
        let d = Dimension {
            spacing,
            ..Dimension::even(-50.0, 50.0, 1000)
        };
        let blob = write(&policy(d), &[]).unwrap();
        let even = write(&policy(Dimension::even(-50.0, 50.0, 1000)), &[]).unwrap();
        assert_eq!(blob.len(), even.len());
        let c = AnyController::from_blob(&blob).unwrap();
        for k in (0..1000).step_by(37) {
            assert_eq!(c.action_value(0, k), d.value(k).unwrap());
        }
        assert_eq!(codes(&c), codes(&AnyController::from_blob(&even).unwrap()));
    }
}

#[test]
fn bad_listed_values_are_refused() {
    let p = policy(listed());
    let values = Error::Invalid("action: listed values not increasing from min to max");
    let count = Error::Decode;
    // At writing.
    assert_eq!(write(&p, &[]), Err(count));
    assert_eq!(write(&p, &[&FIVE[..4]]), Err(count));
    assert_eq!(write(&p, &[&FIVE, &FIVE]), Err(count));
    for bad in [
        [-50.0, 12.0, 0.0, 12.0, 50.0],
        [-50.0, -12.0, -12.0, 12.0, 50.0],
        [-50.0, -12.0, f32::NAN, 12.0, 50.0],
        [-49.0, -12.0, 0.0, 12.0, 50.0],
        [-50.0, -12.0, 0.0, 12.0, 51.0],
    ] {
        assert_eq!(write(&p, &[&bad]), Err(values), "{bad:?}");
    }
    // In a blob whose CRC was made to match: by both loaders.
    let good = write(&p, &[&FIVE]).unwrap();
    let at = good.len() - CRC_LEN - 4 * 5;
    for (k, v) in [(2usize, 13.0f32), (0, f32::INFINITY), (4, 0.0)] {
        let mut b = good.clone();
        b[at + 4 * k..at + 4 * k + 4].copy_from_slice(&v.to_le_bytes());
        reseal(&mut b);
        assert_eq!(AnyController::from_blob(&b).err(), Some(values), "{k} {v}");
        assert_eq!(AnyPolicy::from_blob(&b).err(), Some(values), "{k} {v}");
    }
    // A policy that says "listed" with its values cut off (payload shortened, resealed).
    let mut b = good[..at].to_vec();
    b.extend_from_slice(&[0; CRC_LEN]);
    let n = u32::from_le_bytes(b[12..16].try_into().unwrap()) - 20;
    b[12..16].copy_from_slice(&n.to_le_bytes());
    reseal(&mut b);
    assert_eq!(AnyController::from_blob(&b).err(), Some(count));
    assert_eq!(AnyPolicy::from_blob(&b).err(), Some(count));
}

/// A version-2 blob is the version-3 one without the spacing of each dimension: it loads
/// evenly spaced and decides the same codes.
#[test]
fn version_2_blobs_load_evenly_spaced() {
    let v3 = write(&policy(Dimension::even(-50.0, 50.0, 256)), &[]).unwrap();
    // Payload: dimension count (1 byte), min and max (8), levels 256 (varint, 2 bytes),
    // then the spacing (1 byte, 0 = even).
    let spacing_at = HEADER_LEN + 1 + 8 + 2;
    assert_eq!(v3[spacing_at], 0);
    let mut v2 = v3.clone();
    v2.remove(spacing_at);
    v2[4..6].copy_from_slice(&2u16.to_le_bytes());
    let n = u32::from_le_bytes(v2[12..16].try_into().unwrap()) - 1;
    v2[12..16].copy_from_slice(&n.to_le_bytes());
    reseal(&mut v2);
    let old = AnyController::from_blob(&v2).unwrap();
    let new = AnyController::from_blob(&v3).unwrap();
    assert_eq!(old.policy(), new.policy());
    assert_eq!(codes(&old), codes(&new));
    assert_eq!(old.action_space().dims[0].spacing, Spacing::Even);
    // And a firmware's build script rewrites it as the current version, byte for byte.
    let mut buf = vec![0u8; 8192];
    assert_eq!(
        bas_embedded::embed::current(&v2, &mut buf).unwrap(),
        &v3[..]
    );
}
