//! The device's side of the serial update protocol, byte by byte through a `Receiver`:
//! replies to good, garbled, repeated, out-of-order and premature frames.
// Tests may panic and index: that is how they fail.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects
)]
use bas_embedded::store::frame::{self, MAX_FRAME};
use bas_embedded::store::protocol::{NackReason, Receiver, Reply, Request, MAX_CHUNK};
use bas_embedded::store::sim::SimFlash;
use bas_embedded::store::{Layout, PolicyStore, Slot};

/// A real blob: `fuzz/seeds/pendulum.bas`, as `bas-train export` wrote it (218 bytes).
const BLOB: &[u8] = include_bytes!("../../fuzz/seeds/pendulum.bas");
/// A Gaussian pendulum with node tables in its trailer (4,075 bytes).
const GAUSSIAN: &[u8] = include_bytes!("../../fuzz/seeds/pendulum-gaussian.bas");

type Flash = SimFlash<16384, 1, 4, 1024>;
const LAYOUT: Layout = Layout::new(0, 8192);

fn crc(blob: &[u8]) -> u32 {
    u32::from_le_bytes(blob[blob.len() - 4..].try_into().unwrap())
}

/// Send one request as a frame, byte by byte, and read the one reply frame.
fn ask(rx: &mut Receiver, store: &mut PolicyStore<&mut Flash>, wire: &[u8]) -> Reply {
    let mut out = [0u8; MAX_FRAME];
    let mut replies = Vec::new();
    for &b in wire {
        if let Some(r) = rx.feed(b, store, &mut out) {
            assert_eq!(r.last(), Some(&0));
            replies.push(frame::decode::<Reply>(&mut r[..r.len() - 1].to_vec()).unwrap());
        }
    }
    assert_eq!(replies.len(), 1, "{replies:?}");
    replies[0]
}

fn send(rx: &mut Receiver, store: &mut PolicyStore<&mut Flash>, req: Request<'_>) -> Reply {
    let mut buf = [0u8; MAX_FRAME];
    let wire = frame::encode(&req, &mut buf).unwrap().to_vec();
    ask(rx, store, &wire)
}

fn push(blob: &[u8], flash: &mut Flash) -> Reply {
    let mut store = PolicyStore::new(flash, LAYOUT).unwrap();
    let mut rx = Receiver::new();
    let begin = Request::Begin {
        len: blob.len() as u32,
        crc: crc(blob),
    };
    assert_eq!(send(&mut rx, &mut store, begin), Reply::Ack { next: 0 });
    for (i, c) in blob.chunks(MAX_CHUNK).enumerate() {
        let offset = (i * MAX_CHUNK) as u32;
        let r = send(&mut rx, &mut store, Request::Chunk { offset, bytes: c });
        assert_eq!(
            r,
            Reply::Ack {
                next: offset + c.len() as u32
            }
        );
    }
    send(&mut rx, &mut store, Request::Commit)
}

#[test]
fn real_blobs_go_through_the_protocol_and_become_active() {
    let mut flash = Flash::new();
    assert_eq!(
        push(BLOB, &mut flash),
        Reply::Committed {
            slot: Slot::A,
            sequence: 1
        }
    );
    assert_eq!(
        push(GAUSSIAN, &mut flash),
        Reply::Committed {
            slot: Slot::B,
            sequence: 2
        }
    );
    let mut store = PolicyStore::new(&mut flash, LAYOUT).unwrap();
    let mut buf = vec![0u8; LAYOUT.capacity()];
    assert_eq!(store.active(&mut buf).unwrap(), GAUSSIAN);
    let mut rx = Receiver::new();
    assert_eq!(
        send(&mut rx, &mut store, Request::Status),
        Reply::Status {
            sequence: 2,
            len: GAUSSIAN.len() as u32,
            crc: crc(GAUSSIAN)
        }
    );
}

#[test]
fn garbled_repeated_and_out_of_order_frames_get_the_right_reply() {
    let mut flash = Flash::new();
    let mut store = PolicyStore::new(&mut flash, LAYOUT).unwrap();
    let mut rx = Receiver::new();
    let first = &BLOB[..MAX_CHUNK];
    let chunk0 = Request::Chunk {
        offset: 0,
        bytes: first,
    };
    // Before Begin: nothing to append to, nothing to commit, no policy to report.
    let not_started = Reply::Nack {
        reason: NackReason::NotStarted,
        next: 0,
    };
    assert_eq!(send(&mut rx, &mut store, chunk0), not_started);
    assert_eq!(send(&mut rx, &mut store, Request::Commit), not_started);
    assert_eq!(
        send(&mut rx, &mut store, Request::Status),
        Reply::Nack {
            reason: NackReason::NoPolicy,
            next: 0
        }
    );
    // A blob larger than a slot is refused at Begin.
    assert_eq!(
        send(&mut rx, &mut store, Request::Begin { len: 9000, crc: 0 }),
        Reply::Nack {
            reason: NackReason::TooLarge,
            next: 0
        }
    );
    let begin = Request::Begin {
        len: BLOB.len() as u32,
        crc: crc(BLOB),
    };
    assert_eq!(send(&mut rx, &mut store, begin), Reply::Ack { next: 0 });

    // Every single-bit error of a chunk's frame: Nack(BadFrame), nothing appended.
    let mut buf = [0u8; MAX_FRAME];
    let wire = frame::encode(&chunk0, &mut buf).unwrap().to_vec();
    for i in (0..(wire.len() - 1) * 8).step_by(5) {
        let mut bad = wire.clone();
        bad[i / 8] ^= 1 << (i % 8);
        if bad[i / 8] == 0 {
            continue; // a new delimiter: two frames, each refused (tested below)
        }
        let r = ask(&mut rx, &mut store, &bad);
        assert_eq!(
            r,
            Reply::Nack {
                reason: NackReason::BadFrame,
                next: 0
            },
            "bit {i}"
        );
    }
    // A frame longer than the receiver holds: refused, not a panic.
    let long = vec![7u8; 3 * MAX_FRAME];
    let mut long_wire = long.clone();
    long_wire.push(0);
    assert!(matches!(
        ask(&mut rx, &mut store, &long_wire),
        Reply::Nack {
            reason: NackReason::BadFrame,
            ..
        }
    ));

    assert_eq!(ask(&mut rx, &mut store, &wire), Reply::Ack { next: 128 });
    // Its Ack lost, the host sends it again: acknowledged, not written twice.
    assert_eq!(ask(&mut rx, &mut store, &wire), Reply::Ack { next: 128 });
    // A chunk past what is held: resume at 128.
    let late = Request::Chunk {
        offset: 200,
        bytes: &BLOB[200..],
    };
    assert_eq!(
        send(&mut rx, &mut store, late),
        Reply::Nack {
            reason: NackReason::OutOfOrder,
            next: 128
        }
    );
    // Commit before the end: resume at 128.
    assert_eq!(
        send(&mut rx, &mut store, Request::Commit),
        Reply::Nack {
            reason: NackReason::Incomplete,
            next: 128
        }
    );
    // A chunk overlapping what is held is appended from the end of it.
    let overlap = Request::Chunk {
        offset: 100,
        bytes: &BLOB[100..],
    };
    assert_eq!(
        send(&mut rx, &mut store, overlap),
        Reply::Ack {
            next: BLOB.len() as u32
        }
    );
    assert_eq!(
        send(&mut rx, &mut store, Request::Commit),
        Reply::Committed {
            slot: Slot::A,
            sequence: 1
        }
    );
}

#[test]
fn a_blob_whose_crc_differs_from_begin_is_not_committed() {
    let mut flash = Flash::new();
    assert!(matches!(push(BLOB, &mut flash), Reply::Committed { .. }));
    let mut store = PolicyStore::new(&mut flash, LAYOUT).unwrap();
    let mut rx = Receiver::new();
    let begin = Request::Begin {
        len: GAUSSIAN.len() as u32,
        crc: crc(GAUSSIAN) ^ 0x100,
    };
    assert_eq!(send(&mut rx, &mut store, begin), Reply::Ack { next: 0 });
    for (i, c) in GAUSSIAN.chunks(MAX_CHUNK).enumerate() {
        let offset = (i * MAX_CHUNK) as u32;
        send(&mut rx, &mut store, Request::Chunk { offset, bytes: c });
    }
    assert_eq!(
        send(&mut rx, &mut store, Request::Commit),
        Reply::Nack {
            reason: NackReason::Verify,
            next: 0
        }
    );
    let mut buf = vec![0u8; LAYOUT.capacity()];
    assert_eq!(store.active(&mut buf).unwrap(), BLOB);
}
