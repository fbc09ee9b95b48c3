//! The serial update protocol: the host sends a blob in chunks, the device writes them into
//! the idle slot through the [`PolicyStore`] and commits only when the whole blob checks.
//!
//! Every message is one [`frame`] (postcard, CRC-32, COBS, closing zero) holding a tag and
//! the message: `(tag: u8, Request)` from the host, `(tag, Reply)` back, and every request
//! gets one reply with its tag:
//!
//! | request | device does | reply |
//! | --- | --- | --- |
//! | `Begin { len, crc }` | erase the idle slot ([`PolicyStore::begin`]) | `Ack { next: 0 }` |
//! | `Chunk { offset, bytes }` | append `bytes` at `offset` | `Ack { next }`: bytes held |
//! | `Commit` | check the blob, write the slot header | `Committed { slot, sequence }` |
//! | `Abort` | drop the update | `Ack { next: 0 }` |
//! | `Status` | find the active slot | `Status { sequence, len, crc }` |
//!
//! Anything refused is `Nack { reason, next }`, `next` the offset the device expects. A
//! frame too garbled to read gets `Nack(BadFrame)` with tag [`NO_TAG`] (0, which requests
//! never use). The host numbers its requests 1, 2, … 255, 1, … and sends a request again,
//! with the same tag, when its reply is missing, garbled or `Nack(BadFrame)`; a reply with
//! another tag is stale (the answer to an earlier send) and skipped. The device keeps its
//! last reply: a request repeated with the same tag and bytes is answered with it and not
//! carried out twice (a `Begin` does not erase again, a `Commit` whose reply was lost
//! answers `Committed` again). A chunk that overlaps the end of the bytes held is appended
//! from there, one past it is `Nack(OutOfOrder)` with the offset to resume at. `crc` is
//! the blob's own CRC-32 (its last four bytes): the device commits only a blob whose bytes
//! give that CRC and that passes every check of [`crate::blob::Header::read`].
use embedded_storage::nor_flash::NorFlash;
use serde::{Deserialize, Serialize};

use super::frame::{self, Deframer, FrameError, MAX_FRAME};
use super::{PolicyStore, Slot, StoreError};

/// The most blob bytes one `Chunk` carries (its frame is at most
/// [`MAX_FRAME`] bytes).
pub const MAX_CHUNK: usize = 128;

/// The tag of a reply to a frame too garbled to read its tag; no request has it.
pub const NO_TAG: u8 = 0;

/// `request` as one frame with `tag` (1 to 255; a resend keeps the tag), into `out`
/// ([`MAX_FRAME`] bytes): the host's side.
pub fn encode_request<'o>(
    tag: u8,
    request: &Request<'_>,
    out: &'o mut [u8],
) -> Result<&'o [u8], FrameError> {
    frame::encode(&(tag, request), out)
}

/// `(tag, reply)` as one frame into `out` ([`MAX_FRAME`] bytes): the device's side. The
/// bytes are postcard's, written here without postcard's serializer (whose varint writer
/// keeps a panic path on Cortex-M), so that the device never panics.
pub fn encode_reply<'o>(tag: u8, reply: &Reply, out: &'o mut [u8]) -> Result<&'o [u8], FrameError> {
    let mut w = Writer {
        buf: [0; 24],
        len: 0,
    };
    w.byte(tag);
    // Variant indices and fields in declaration order, integers as LEB128 varints.
    match *reply {
        Reply::Ack { next } => w.varints(&[0, next]),
        Reply::Committed { slot, sequence } => w.varints(&[1, slot as u32, sequence]),
        Reply::Status { sequence, len, crc } => w.varints(&[2, sequence, len, crc]),
        Reply::Nack { reason, next } => w.varints(&[3, reason as u32, next]),
    }
    frame::seal(w.buf.get(..w.len).unwrap_or(&[]), out)
}

/// A reply's bytes: a tag and at most four varints of 5 bytes.
struct Writer {
    buf: [u8; 24],
    len: usize,
}

impl Writer {
    fn byte(&mut self, b: u8) {
        if let Some(d) = self.buf.get_mut(self.len) {
            *d = b;
            self.len = self.len.saturating_add(1);
        }
    }

    fn varints(&mut self, values: &[u32]) {
        for &v in values {
            let mut v = v;
            while v >= 0x80 {
                self.byte((v & 0x7F) as u8 | 0x80);
                v = v.wrapping_shr(7);
            }
            self.byte(v as u8);
        }
    }
}

/// The tag and reply in one frame from the device (without its closing zero): the host's
/// side.
pub fn decode_reply(frame: &mut [u8]) -> Result<(u8, Reply), FrameError> {
    frame::decode(frame)
}

/// What the host asks of the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Request<'a> {
    /// Start an update of a `len`-byte blob whose CRC-32 (its last four bytes) is `crc`.
    Begin {
        /// Blob length.
        len: u32,
        /// The blob's CRC-32.
        crc: u32,
    },
    /// Blob bytes at `offset` (at most [`MAX_CHUNK`]).
    Chunk {
        /// Where `bytes` start in the blob.
        offset: u32,
        /// The bytes.
        #[serde(borrow)]
        bytes: &'a [u8],
    },
    /// Check the whole blob and make it the active policy.
    Commit,
    /// Drop the update in progress.
    Abort,
    /// Which policy is active.
    Status,
}

/// Why the device refused a request.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum NackReason {
    /// The frame was garbled (COBS, CRC, or no message): resend it.
    BadFrame,
    /// A chunk or commit with no update begun (or after one failed): begin again.
    NotStarted,
    /// A chunk past the bytes held: resume at `next`.
    OutOfOrder,
    /// The blob is larger than a slot (at `Begin`), or a chunk goes past its length.
    TooLarge,
    /// `Commit` before every byte arrived: resume at `next`.
    Incomplete,
    /// The blob written is invalid, or its CRC is not the one announced: nothing changed.
    Verify,
    /// The flash failed: the update is over, the old policy still active.
    Flash,
    /// `Status` with no valid policy in either slot.
    NoPolicy,
}

/// What the device answers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Reply {
    /// Done; `next` is the number of blob bytes the device holds.
    Ack {
        /// Offset of the next chunk.
        next: u32,
    },
    /// The new policy is active (from the next start-up on, or the next load).
    Committed {
        /// The slot it is in.
        slot: Slot,
        /// Its sequence number.
        sequence: u32,
    },
    /// The active policy.
    Status {
        /// Its sequence number.
        sequence: u32,
        /// Its length.
        len: u32,
        /// Its CRC-32.
        crc: u32,
    },
    /// Refused.
    Nack {
        /// Why.
        reason: NackReason,
        /// Offset of the next chunk the device expects (0 with no update in progress).
        next: u32,
    },
}

fn nack_for<E>(e: &StoreError<E>) -> NackReason {
    match e {
        StoreError::NoValidPolicy => NackReason::NoPolicy,
        StoreError::TooLarge { .. } | StoreError::Overrun { .. } => NackReason::TooLarge,
        StoreError::Blob(_) | StoreError::Mismatch { .. } => NackReason::Verify,
        StoreError::NotStarted => NackReason::NotStarted,
        StoreError::Incomplete { .. } => NackReason::Incomplete,
        _ => NackReason::Flash,
    }
}

fn next_of<F: NorFlash>(store: &PolicyStore<F>) -> u32 {
    store
        .progress()
        .map_or(0, |p| u32::try_from(p.written).unwrap_or(u32::MAX))
}

/// Carry out one request on `store`: the device's side of the protocol.
pub fn handle<F: NorFlash>(store: &mut PolicyStore<F>, request: &Request<'_>) -> Reply {
    let done = match *request {
        Request::Begin { len, crc } => store
            .begin(len as usize, crc)
            .map(|_| Reply::Ack { next: 0 }),
        Request::Chunk { offset, bytes } => chunk(store, offset as usize, bytes),
        Request::Commit => store.commit().map(|s| Reply::Committed {
            slot: s.slot,
            sequence: s.sequence,
        }),
        Request::Abort => {
            store.abort();
            Ok(Reply::Ack { next: 0 })
        }
        Request::Status => store.active_slot().map(|s| Reply::Status {
            sequence: s.sequence,
            len: s.blob_len,
            crc: s.blob_crc,
        }),
    };
    done.unwrap_or_else(|e| Reply::Nack {
        reason: nack_for(&e),
        next: next_of(store),
    })
}

/// A chunk at `offset`: what the store holds already is acknowledged, the rest appended.
fn chunk<F: NorFlash>(
    store: &mut PolicyStore<F>,
    offset: usize,
    bytes: &[u8],
) -> Result<Reply, StoreError<F::Error>> {
    let held = store.progress().ok_or(StoreError::NotStarted)?.written;
    if offset > held {
        return Ok(Reply::Nack {
            reason: NackReason::OutOfOrder,
            next: next_of(store),
        });
    }
    let new = bytes.get(held.saturating_sub(offset)..).unwrap_or(&[]);
    let next = if new.is_empty() {
        held
    } else {
        store.append(new)?
    };
    Ok(Reply::Ack {
        next: u32::try_from(next).unwrap_or(u32::MAX),
    })
}

/// The device's side on a serial line: bytes in, a reply frame out at the end of each
/// request frame. Holds the frame being received ([`MAX_FRAME`] bytes) and the last reply.
///
/// ```
/// use bas_embedded::store::frame::MAX_FRAME;
/// use bas_embedded::store::protocol::{self, NackReason, Receiver, Reply, Request};
/// use bas_embedded::store::{sim::SimFlash, Layout, PolicyStore};
/// let mut flash = SimFlash::<4096>::new();
/// let mut store = PolicyStore::new(&mut flash, Layout::new(0, 2048)).unwrap();
/// let mut rx = Receiver::new();
/// let (mut frame, mut reply) = ([0u8; MAX_FRAME], [0u8; MAX_FRAME]);
/// let sent = protocol::encode_request(1, &Request::Commit, &mut frame).unwrap();
/// let mut answer = None;
/// for &b in sent {
///     if let Some(r) = rx.feed(b, &mut store, &mut reply) {
///         answer = Some(protocol::decode_reply(&mut r[..r.len() - 1].to_vec()).unwrap());
///     }
/// }
/// let nack = Reply::Nack { reason: NackReason::NotStarted, next: 0 };
/// assert_eq!(answer, Some((1, nack)));
/// ```
#[derive(Clone, Debug, Default)]
pub struct Receiver {
    deframer: Deframer<MAX_FRAME>,
    /// The last request's tag and frame CRC, and the reply it got.
    last: Option<(u8, u32, Reply)>,
}

impl Receiver {
    /// A receiver waiting for a frame.
    pub const fn new() -> Self {
        Receiver {
            deframer: Deframer::new(),
            last: None,
        }
    }

    /// Take one byte from the line; at the end of a frame, carry out its request on `store`
    /// (unless it repeats the last one) and return the reply frame (in `out`,
    /// [`MAX_FRAME`] bytes) to send back. A garbled frame gets `Nack(BadFrame)`.
    pub fn feed<'o, F: NorFlash>(
        &mut self,
        byte: u8,
        store: &mut PolicyStore<F>,
        out: &'o mut [u8],
    ) -> Option<&'o [u8]> {
        let raw = self.deframer.push(byte)?;
        let bad = Reply::Nack {
            reason: NackReason::BadFrame,
            next: next_of(store),
        };
        let answer = match frame::open(raw) {
            Ok((body, crc)) => match postcard::from_bytes::<(u8, Request<'_>)>(body) {
                Ok((tag, request)) => match self.last {
                    // A resend of the last request: its reply again, not the work again.
                    Some((t, c, reply)) if (t, c) == (tag, crc) => (tag, reply),
                    _ => {
                        let reply = handle(store, &request);
                        self.last = (tag != NO_TAG).then_some((tag, crc, reply));
                        (tag, reply)
                    }
                },
                Err(_) => (NO_TAG, bad),
            },
            Err(_) => (NO_TAG, bad),
        };
        encode_reply(answer.0, &answer.1, out).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_are_written_as_postcard_writes_them() {
        let edge = [0, 1, 127, 128, 16383, 16384, 0x1F_FFFF, 0x20_0000, u32::MAX];
        let reasons = [
            NackReason::BadFrame,
            NackReason::NotStarted,
            NackReason::OutOfOrder,
            NackReason::TooLarge,
            NackReason::Incomplete,
            NackReason::Verify,
            NackReason::Flash,
            NackReason::NoPolicy,
        ];
        let mut replies = Vec::new();
        for &x in &edge {
            replies.push(Reply::Ack { next: x });
            for slot in [Slot::A, Slot::B] {
                replies.push(Reply::Committed { slot, sequence: x });
            }
            replies.push(Reply::Status {
                sequence: x,
                len: x ^ 0x5555,
                crc: x.rotate_left(9),
            });
            for reason in reasons {
                replies.push(Reply::Nack { reason, next: x });
            }
        }
        for reply in replies {
            for tag in [0u8, 1, 200, 255] {
                let (mut ours, mut theirs) = ([0u8; MAX_FRAME], [0u8; MAX_FRAME]);
                let a = encode_reply(tag, &reply, &mut ours).unwrap();
                let b = frame::encode(&(tag, reply), &mut theirs).unwrap();
                assert_eq!(a, b, "{reply:?}");
                let mut read = a[..a.len() - 1].to_vec();
                assert_eq!(decode_reply(&mut read), Ok((tag, reply)));
            }
        }
    }
}
