//! The device's side of the serial update protocol, byte by byte through a `Receiver`:
//! replies to good, garbled, repeated, out-of-order and premature frames.
// Tests may panic and index: that is how they fail.
#![allow(clippy::restriction)] // the library's restriction lints (no unwrap, no indexing...)
use bas_embedded::store::frame::MAX_FRAME;
use bas_embedded::store::protocol::{
    self, NackReason, Receiver, Reply, Request, MAX_CHUNK, NO_TAG,
};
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

/// The device (a receiver on a store) and the host's next tag.
struct Line<'f> {
    rx: Receiver,
    store: PolicyStore<&'f mut Flash>,
    tag: u8,
}

impl<'f> Line<'f> {
    fn new(flash: &'f mut Flash) -> Self {
        Line {
            rx: Receiver::new(),
            store: PolicyStore::new(flash, LAYOUT).unwrap(),
            tag: 0,
        }
    }

    /// Feed `wire` byte by byte and read the one reply frame: its tag and reply.
    fn ask(&mut self, wire: &[u8]) -> (u8, Reply) {
        let mut out = [0u8; MAX_FRAME];
        let mut replies = Vec::new();
        for &b in wire {
            if let Some(r) = self.rx.feed(b, &mut self.store, &mut out) {
                assert_eq!(r.last(), Some(&0));
                replies.push(protocol::decode_reply(&mut r[..r.len() - 1].to_vec()).unwrap());
            }
        }
        assert_eq!(replies.len(), 1, "{replies:?}");
        replies[0]
    }

    /// `req` as a frame with the next tag.
    fn frame(&mut self, req: Request<'_>) -> Vec<u8> {
        self.tag = self.tag % 255 + 1;
        let mut buf = [0u8; MAX_FRAME];
        protocol::encode_request(self.tag, &req, &mut buf)
            .unwrap()
            .to_vec()
    }

    /// Send `req` with the next tag; the reply, whose tag must be that one.
    fn send(&mut self, req: Request<'_>) -> Reply {
        let wire = self.frame(req);
        let (tag, reply) = self.ask(&wire);
        assert_eq!(tag, self.tag);
        reply
    }
}

fn push(blob: &[u8], flash: &mut Flash) -> Reply {
    let mut line = Line::new(flash);
    let begin = Request::Begin {
        len: blob.len() as u32,
        crc: crc(blob),
    };
    assert_eq!(line.send(begin), Reply::Ack { next: 0 });
    for (i, c) in blob.chunks(MAX_CHUNK).enumerate() {
        let offset = (i * MAX_CHUNK) as u32;
        let r = line.send(Request::Chunk { offset, bytes: c });
        assert_eq!(
            r,
            Reply::Ack {
                next: offset + c.len() as u32
            }
        );
    }
    line.send(Request::Commit)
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
    let mut line = Line::new(&mut flash);
    let mut buf = vec![0u8; LAYOUT.capacity()];
    assert_eq!(line.store.active(&mut buf).unwrap(), GAUSSIAN);
    assert_eq!(
        line.send(Request::Status),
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
    let mut line = Line::new(&mut flash);
    let chunk0 = Request::Chunk {
        offset: 0,
        bytes: &BLOB[..MAX_CHUNK],
    };
    // Before Begin: nothing to append to, nothing to commit, no policy to report.
    let not_started = Reply::Nack {
        reason: NackReason::NotStarted,
        next: 0,
    };
    assert_eq!(line.send(chunk0), not_started);
    assert_eq!(line.send(Request::Commit), not_started);
    assert_eq!(
        line.send(Request::Status),
        Reply::Nack {
            reason: NackReason::NoPolicy,
            next: 0
        }
    );
    // A blob larger than a slot is refused at Begin.
    assert_eq!(
        line.send(Request::Begin { len: 9000, crc: 0 }),
        Reply::Nack {
            reason: NackReason::TooLarge,
            next: 0
        }
    );
    let begin = line.frame(Request::Begin {
        len: BLOB.len() as u32,
        crc: crc(BLOB),
    });
    assert_eq!(line.ask(&begin).1, Reply::Ack { next: 0 });
    // Its reply lost, Begin sent again: the same reply, and no second erase.
    let erases = line.store.flash().stats().erases;
    assert_eq!(line.ask(&begin).1, Reply::Ack { next: 0 });
    assert_eq!(line.store.flash().stats().erases, erases);

    // Every single-bit error of a chunk's frame: Nack(BadFrame) untagged, nothing appended.
    let wire = line.frame(chunk0);
    let bad_frame = (
        NO_TAG,
        Reply::Nack {
            reason: NackReason::BadFrame,
            next: 0,
        },
    );
    for i in 0..(wire.len() - 1) * 8 {
        let mut bad = wire.clone();
        bad[i / 8] ^= 1 << (i % 8);
        if bad[i / 8] == 0 {
            continue; // a new delimiter: two frames, each refused (tested below)
        }
        assert_eq!(line.ask(&bad), bad_frame, "bit {i}");
    }
    // Split by a stray zero: two garbled frames, two refusals.
    let mut split = wire.clone();
    split[10] = 0;
    let mut out = [0u8; MAX_FRAME];
    let replies = split
        .iter()
        .filter(|&&b| line.rx.feed(b, &mut line.store, &mut out).is_some())
        .count();
    assert_eq!(replies, 2);
    // A frame longer than the receiver holds: refused, not a panic.
    let mut long = vec![7u8; 3 * MAX_FRAME];
    long.push(0);
    assert_eq!(line.ask(&long), bad_frame);

    let tag = line.tag;
    assert_eq!(line.ask(&wire), (tag, Reply::Ack { next: 128 }));
    // Its Ack lost, the host sends it again: acknowledged, not written twice.
    let written = line.store.flash().stats().bytes_written;
    assert_eq!(line.ask(&wire), (tag, Reply::Ack { next: 128 }));
    assert_eq!(line.store.flash().stats().bytes_written, written);
    // The same chunk with a new tag (a host that restarted): held already, acknowledged.
    assert_eq!(line.send(chunk0), Reply::Ack { next: 128 });
    // A chunk past what is held: resume at 128.
    let late = Request::Chunk {
        offset: 200,
        bytes: &BLOB[200..],
    };
    assert_eq!(
        line.send(late),
        Reply::Nack {
            reason: NackReason::OutOfOrder,
            next: 128
        }
    );
    // Commit before the end: resume at 128.
    assert_eq!(
        line.send(Request::Commit),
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
        line.send(overlap),
        Reply::Ack {
            next: BLOB.len() as u32
        }
    );
    let commit = line.frame(Request::Commit);
    let committed = Reply::Committed {
        slot: Slot::A,
        sequence: 1,
    };
    assert_eq!(line.ask(&commit).1, committed);
    // Its reply lost, Commit again: Committed again (not "nothing begun").
    assert_eq!(line.ask(&commit).1, committed);
    let mut buf = vec![0u8; LAYOUT.capacity()];
    assert_eq!(line.store.active(&mut buf).unwrap(), BLOB);
}

#[test]
fn a_blob_whose_crc_differs_from_begin_is_not_committed() {
    let mut flash = Flash::new();
    assert!(matches!(push(BLOB, &mut flash), Reply::Committed { .. }));
    let mut line = Line::new(&mut flash);
    let begin = Request::Begin {
        len: GAUSSIAN.len() as u32,
        crc: crc(GAUSSIAN) ^ 0x100,
    };
    assert_eq!(line.send(begin), Reply::Ack { next: 0 });
    for (i, c) in GAUSSIAN.chunks(MAX_CHUNK).enumerate() {
        let offset = (i * MAX_CHUNK) as u32;
        line.send(Request::Chunk { offset, bytes: c });
    }
    assert_eq!(
        line.send(Request::Commit),
        Reply::Nack {
            reason: NackReason::Verify,
            next: 0
        }
    );
    let mut buf = vec![0u8; LAYOUT.capacity()];
    assert_eq!(line.store.active(&mut buf).unwrap(), BLOB);
}
