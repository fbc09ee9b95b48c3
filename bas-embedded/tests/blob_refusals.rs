//! A blob the firmware cannot run is refused with an error that says why: a newer format
//! version, another action dimensionality, more state variables or weights than the
//! build's capacities. (Every bit flip and truncation of a real blob, and which check
//! refuses it, is the workspace's end-to-end test `tests/tests/blobs.rs`.)
// Tests may panic and index: that is how they fail.
#![allow(clippy::restriction)] // the library's restriction lints (no unwrap, no indexing...)

mod common;
use bas_embedded::blob::{Header, CRC_LEN, FORMAT_VERSION, HEADER_LEN};
use bas_embedded::policy::{ActionAxis, StateAxis};
use bas_embedded::{
    ActionSpace, AnyPolicy, BicyclePolicy, Dimension, Error, Fixed, PendulumPolicy, Policy,
    PolicyParts, Search, F64,
};

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// An RBF policy with `s` state variables (one coordinate), `dims` 8-bit action dimensions,
/// `centres` per axis, exported as a blob (built with capacities 8 × 4 × 512).
fn blob(s: usize, dims: usize, centres: &[usize]) -> Vec<u8> {
    let features = common::thesis_rbf(centres);
    let n = features.len();
    let p: Policy<F64, 8, 4, 512> = Policy::from_parts(PolicyParts {
        action: ActionSpace {
            dims: (0..dims).map(|_| Dimension::even(-1.0, 1.0, 256)).collect(),
            schedule: bas_embedded::action::Schedule::Sequential,
        },
        search: Search::BinaryV,
        state_len: s as u8,
        state_axes: [StateAxis {
            row: (0..s).map(|k| 1.0 / (k + 1) as f64).collect(),
            offset: 0.0,
            limit: 8.0,
        }]
        .into_iter()
        .collect(),
        action_axes: (0..dims)
            .map(|_| ActionAxis {
                origin: -1.0,
                step: 2.0 / 510.0,
            })
            .collect(),
        features,
        weights: (0..n).map(|i| ((i * 37 % 11) as f64 - 5.0) / 5.0).collect(),
        weight_exp: 0,
    })
    .unwrap();
    let q = AnyPolicy::quantise(&p).unwrap();
    let mut buf = vec![0u8; 8192];
    let len = q.to_blob(&mut buf).unwrap();
    buf.truncate(len);
    buf
}

fn pendulum_blob() -> Vec<u8> {
    blob(2, 1, &[5, 6])
}

/// Rewrite the CRC after editing a blob, so that only the edit is wrong.
fn reseal(b: &mut [u8]) {
    let body = b.len() - CRC_LEN;
    let crc = CRC.checksum(&b[..body]);
    b[body..].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn a_real_shaped_blob_loads() {
    let b = pendulum_blob();
    let p = PendulumPolicy::from_blob(&b).unwrap();
    assert_eq!(p.weights().len(), 31);
    let h = Header::read(&b).unwrap();
    assert_eq!(
        (h.version, h.state_len, h.action_dims, h.weights),
        (FORMAT_VERSION, 2, 1, 31)
    );
}

#[test]
fn a_newer_format_version_is_refused_as_such() {
    for newer in [0, FORMAT_VERSION + 1, FORMAT_VERSION + 7, u16::MAX] {
        let mut b = pendulum_blob();
        b[4..6].copy_from_slice(&newer.to_le_bytes());
        reseal(&mut b);
        let want = Error::UnsupportedVersion {
            found: newer,
            supported: FORMAT_VERSION,
        };
        assert_eq!(PendulumPolicy::from_blob(&b), Err(want));
        assert_eq!(AnyPolicy::from_blob(&b), Err(want));
        assert!(want.to_string().contains(&format!(
            "format version {newer} is not supported (this build reads versions 1 to {FORMAT_VERSION})"
        )));
        // Whatever a newer version puts after its header: still named as the version.
        let mut longer = b.clone();
        longer.splice(HEADER_LEN..HEADER_LEN, [0xA5u8; 40]);
        longer[12..16].copy_from_slice(&[0xFF; 4]);
        assert_eq!(PendulumPolicy::from_blob(&longer), Err(want));
        assert_eq!(PendulumPolicy::from_blob(&b[..HEADER_LEN]), Err(want));
    }
}

#[test]
fn a_blob_for_two_action_dimensions_is_refused_by_a_one_dimension_build() {
    let b = blob(2, 2, &[3, 3, 3]);
    let err = PendulumPolicy::from_blob(&b).unwrap_err();
    assert_eq!(
        err,
        Error::Capacity {
            what: "action dimensions",
            needed: 2,
            capacity: 1
        }
    );
    assert_eq!(
        err.to_string(),
        "blob needs 2 action dimensions, this build has room for 1"
    );
    // The bicycle's build (2 dimensions) takes it.
    assert!(BicyclePolicy::from_blob(&b).is_ok());
}

#[test]
fn a_blob_with_more_state_variables_than_the_build_is_refused() {
    let b = blob(4, 2, &[3, 3, 3]);
    let err = PendulumPolicy::from_blob(&b).unwrap_err();
    assert_eq!(
        err,
        Error::Capacity {
            what: "state variables",
            needed: 4,
            capacity: 2
        }
    );
    assert!(err.to_string().contains("4 state variables"));
    assert!(BicyclePolicy::from_blob(&b).is_ok());
}

#[test]
fn a_blob_with_more_weights_than_the_build_is_refused() {
    // 1 + 8 × 8 = 65 weights, one more than the pendulum build's 64.
    let b = blob(2, 1, &[8, 8]);
    let err = PendulumPolicy::from_blob(&b).unwrap_err();
    assert_eq!(
        err,
        Error::Capacity {
            what: "weights",
            needed: 65,
            capacity: 64
        }
    );
    assert_eq!(
        err.to_string(),
        "blob needs 65 weights, this build has room for 64"
    );
    assert!(Policy::<Fixed, 2, 1, 65>::from_blob(&b).is_ok());
    // The capacities are checked on the header, before decoding: even a payload that would
    // not decode is named by the capacity it exceeds.
    let mut broken = b.clone();
    for x in &mut broken[HEADER_LEN..b.len() - CRC_LEN] {
        *x = 0xFF;
    }
    reseal(&mut broken);
    assert_eq!(PendulumPolicy::from_blob(&broken), Err(err));
}
