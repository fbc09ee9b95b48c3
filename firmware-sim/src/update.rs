//! Sending a policy to a device over a serial line: the host's side of
//! `bas_embedded::store::protocol` (frames of `store::frame`), a link over any byte stream
//! (a serial port opened by the caller), and an in-process device — the store on a
//! simulated flash, behind the device's own `Receiver` — to send it to.
//!
//! The sender sends `Begin`, the blob in chunks, then `Commit`, one tagged frame at a time,
//! each answered by the device. A frame with no reply, a garbled reply or
//! `Nack(BadFrame)` is sent again with the same tag (up to [`SendOptions::retries`]
//! times; the device answers a repeat from its last reply, without doing it twice); a
//! reply with another tag is stale and skipped; `Nack(OutOfOrder)` and `Nack(Incomplete)`
//! resume at the offset the device names; any other `Nack` ends the update with the
//! device's reason (its old policy still active). A `Commit` answered "nothing begun" (the
//! device restarted after committing) is confirmed by `Status`.
use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};

use anyhow::{bail, Context, Result};
use bas_embedded::blob::Header;
use bas_embedded::store::frame::MAX_FRAME;
use bas_embedded::store::protocol::{
    self, NackReason, Receiver, Reply, Request, MAX_CHUNK, NO_TAG,
};
use bas_embedded::store::{PolicyStore, Slot};
use embedded_storage::nor_flash::NorFlash;
use serde::Serialize;

/// A serial line to the device, a frame at a time.
pub trait Link {
    /// Send `frame` (closing zero included).
    fn send(&mut self, frame: &[u8]) -> Result<()>;
    /// The next frame from the device, without its closing zero, or `None` when none came
    /// in time.
    fn receive(&mut self) -> Result<Option<Vec<u8>>>;
}

/// How the sender talks.
#[derive(Clone, Copy, Debug)]
pub struct SendOptions {
    /// Blob bytes per chunk, 1 to `MAX_CHUNK` (128).
    pub chunk: usize,
    /// Times a frame is sent again after no reply, a garbled reply or `Nack(BadFrame)`.
    pub retries: usize,
}

impl Default for SendOptions {
    fn default() -> Self {
        SendOptions {
            chunk: MAX_CHUNK,
            retries: 5,
        }
    }
}

/// What an update took, as `send_policy` reports it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct SendReport {
    /// Blob bytes.
    pub bytes: usize,
    /// Frames sent, resends included.
    pub frames: usize,
    /// Frames sent again (no reply, garbled, `Nack(BadFrame)`).
    pub resends: usize,
    /// The slot the policy went into (`None` when only `Status` confirmed it).
    pub slot: Option<Slot>,
    /// Its sequence number.
    pub sequence: u32,
}

/// Make `blob` the device's active policy over `link`. Refuses a blob that
/// `Header::read` refuses before sending anything.
pub fn send_policy<L: Link>(link: &mut L, blob: &[u8], opts: SendOptions) -> Result<SendReport> {
    Header::read(blob).map_err(|e| anyhow::anyhow!("not a policy blob: {e}"))?;
    if !(1..=MAX_CHUNK).contains(&opts.chunk) {
        bail!("chunk size {} is not 1 to {MAX_CHUNK}", opts.chunk);
    }
    let crc = u32::from_le_bytes(blob[blob.len() - 4..].try_into()?);
    let len = u32::try_from(blob.len())?;
    let mut report = SendReport {
        bytes: blob.len(),
        frames: 0,
        resends: 0,
        slot: None,
        sequence: 0,
    };
    let mut s = Session {
        link,
        opts,
        report: &mut report,
        tag: NO_TAG,
    };
    match s.request(&Request::Begin { len, crc })? {
        Reply::Ack { next: 0 } => {}
        other => bail!("Begin: {}", refusal(&other)),
    }
    let mut offset = 0usize;
    loop {
        while offset < blob.len() {
            let end = (offset + opts.chunk).min(blob.len());
            let request = Request::Chunk {
                offset: u32::try_from(offset)?,
                bytes: &blob[offset..end],
            };
            offset = match s.request(&request)? {
                Reply::Ack { next } => next as usize,
                Reply::Nack {
                    reason: NackReason::OutOfOrder,
                    next,
                } => next as usize,
                other => bail!("chunk at {offset}: {}", refusal(&other)),
            };
        }
        match s.request(&Request::Commit)? {
            Reply::Committed { slot, sequence } => {
                s.report.slot = Some(slot);
                s.report.sequence = sequence;
                break;
            }
            Reply::Nack {
                reason: NackReason::Incomplete,
                next,
            } => offset = next as usize,
            // Committed, but the reply was lost and the resent Commit found nothing begun.
            Reply::Nack {
                reason: NackReason::NotStarted,
                ..
            } => match s.request(&Request::Status)? {
                Reply::Status {
                    sequence,
                    len: l,
                    crc: c,
                } if (l, c) == (len, crc) => {
                    s.report.sequence = sequence;
                    break;
                }
                other => bail!("Commit was lost and the device runs another policy: {other:?}"),
            },
            other => bail!("Commit: {}", refusal(&other)),
        }
    }
    Ok(report)
}

/// What a reply other than the one expected says.
fn refusal(reply: &Reply) -> String {
    match reply {
        Reply::Nack { reason, next } => {
            let why = match reason {
                NackReason::Flash => "the device's flash failed (its old policy is still active)",
                NackReason::TooLarge => "the blob is larger than the device's slots",
                NackReason::Verify => "the blob written does not check (nothing changed)",
                NackReason::NotStarted => "the device has no update in progress",
                _ => "refused",
            };
            format!("{why} ({reason:?}, device at byte {next})")
        }
        other => format!("unexpected reply {other:?}"),
    }
}

struct Session<'a, L> {
    link: &'a mut L,
    opts: SendOptions,
    report: &'a mut SendReport,
    /// The last request's tag (1 to 255, then 1 again).
    tag: u8,
}

impl<L: Link> Session<'_, L> {
    /// Send `request` with a new tag, again with the same tag until its reply comes back.
    fn request(&mut self, request: &Request<'_>) -> Result<Reply> {
        self.tag = self.tag % 255 + 1;
        let mut buf = [0u8; MAX_FRAME];
        let wire = protocol::encode_request(self.tag, request, &mut buf)
            .map_err(|e| anyhow::anyhow!("frame: {e:?}"))?
            .to_vec();
        for attempt in 0..=self.opts.retries {
            self.report.frames += 1;
            if attempt > 0 {
                self.report.resends += 1;
            }
            self.link.send(&wire)?;
            // Read until this tag's reply; stale replies (other tags) are skipped; no reply,
            // a garbled one or an untagged Nack(BadFrame) sends again.
            while let Some(mut raw) = self.link.receive()? {
                match protocol::decode_reply(&mut raw) {
                    Ok((tag, reply)) if tag == self.tag => return Ok(reply),
                    Ok((NO_TAG, _)) | Err(_) => break,
                    Ok(_) => {}
                }
            }
        }
        bail!(
            "no answer to {request:?} after {} tries",
            self.opts.retries + 1
        )
    }
}

/// A link over a byte stream (a serial port, a pipe): writes each frame, reads until the
/// reply's closing zero. A read that times out (`TimedOut`, `WouldBlock`) is no reply.
pub struct StreamLink<S> {
    stream: S,
}

impl<S: Read + Write> StreamLink<S> {
    /// A link over `stream` (set its read timeout first, for a serial port).
    pub fn new(stream: S) -> Self {
        StreamLink { stream }
    }

    /// The stream back.
    pub fn into_inner(self) -> S {
        self.stream
    }
}

impl<S: Read + Write> Link for StreamLink<S> {
    fn send(&mut self, frame: &[u8]) -> Result<()> {
        self.stream.write_all(frame).context("writing a frame")?;
        self.stream.flush().context("writing a frame")
    }

    fn receive(&mut self) -> Result<Option<Vec<u8>>> {
        let mut reply = Vec::new();
        let mut byte = [0u8; 1];
        loop {
            match self.stream.read(&mut byte) {
                Ok(0) => bail!("the line closed"),
                Ok(_) if byte[0] == 0 && reply.is_empty() => {}
                Ok(_) if byte[0] == 0 => return Ok(Some(reply)),
                // Longer than any frame: garbage; the frame after it is still found.
                Ok(_) if reply.len() > MAX_FRAME => reply.clear(),
                Ok(_) => reply.push(byte[0]),
                Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) => {
                    return Ok(None)
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(e).context("reading a reply"),
            }
        }
    }
}

/// The device in-process: a `PolicyStore` on `F` (a simulated flash in the tests) behind
/// the firmware's own `Receiver`, fed a byte at a time as a UART would; its replies wait
/// to be received.
pub struct SimDevice<F: NorFlash> {
    /// The device's store.
    pub store: PolicyStore<F>,
    rx: Receiver,
    replies: VecDeque<Vec<u8>>,
}

impl<F: NorFlash> SimDevice<F> {
    /// A device running the store `store`.
    pub fn new(store: PolicyStore<F>) -> Self {
        SimDevice {
            store,
            rx: Receiver::new(),
            replies: VecDeque::new(),
        }
    }

    /// Feed `bytes` from the line; the reply frames the device sent, closing zeros
    /// included (not queued for [`Link::receive`]).
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<u8> {
        let mut out = [0u8; MAX_FRAME];
        let mut sent = Vec::new();
        for &b in bytes {
            if let Some(reply) = self.rx.feed(b, &mut self.store, &mut out) {
                sent.extend_from_slice(reply);
            }
        }
        sent
    }

    /// The firmware restarted: the update in progress and the receiver's last reply are
    /// gone (what is in flash stays).
    pub fn restart(&mut self) {
        self.store.abort();
        self.rx = Receiver::new();
        self.replies.clear();
    }

    /// The store back (the device powered off).
    pub fn into_store(self) -> PolicyStore<F> {
        self.store
    }
}

impl<F: NorFlash> Link for SimDevice<F> {
    fn send(&mut self, frame: &[u8]) -> Result<()> {
        let sent = self.feed(frame);
        self.replies.extend(
            sent.split(|&b| b == 0)
                .filter(|f| !f.is_empty())
                .map(<[u8]>::to_vec),
        );
        Ok(())
    }

    fn receive(&mut self) -> Result<Option<Vec<u8>>> {
        Ok(self.replies.pop_front())
    }
}
