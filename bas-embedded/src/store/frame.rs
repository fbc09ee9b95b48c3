//! Frames on a serial line: a message, its CRC-32, COBS-encoded, ended by a zero byte.
//!
//! ```text
//! on the wire: COBS( postcard(message) ‖ CRC-32/ISO-HDLC(postcard bytes), little endian ) 0x00
//! ```
//! COBS leaves no zero byte inside a frame, so a receiver that starts mid-stream, or that
//! dropped or garbled a byte, finds the next frame at the next zero; the CRC-32 refuses a
//! garbled frame (tested: every single-bit error of a frame).
use serde::{Deserialize, Serialize};

use crate::blob::{crc32, CRC_LEN};

/// The longest message before its CRC and COBS: what a chunk of
/// [`MAX_CHUNK`](super::protocol::MAX_CHUNK) bytes needs, with room to spare.
pub const MAX_MESSAGE: usize = 160;
/// The longest frame on the wire: a message, its CRC, the COBS overhead and the closing 0.
pub const MAX_FRAME: usize = MAX_MESSAGE + CRC_LEN + 3;

/// Why a frame was not read or not written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// The message does not fit the buffer (or [`MAX_MESSAGE`]).
    TooLong,
    /// Not valid COBS (a zero code inside, or a block past the end).
    Cobs,
    /// Shorter than a CRC, or the CRC does not match: a garbled frame.
    BadCrc,
    /// The CRC matches but the bytes are no message of this protocol.
    Decode,
}

/// COBS-encode `src` into `dst`; returns the bytes used (at most `src.len() + src.len() /
/// 254 + 1`), or `None` if `dst` is too short.
pub fn cobs_encode(src: &[u8], dst: &mut [u8]) -> Option<usize> {
    let mut code_at = 0usize;
    let mut out = 1usize;
    let mut code = 1u8;
    for &b in src {
        if b != 0 {
            *dst.get_mut(out)? = b;
            out = out.checked_add(1)?;
            code = code.checked_add(1)?;
        }
        if b == 0 || code == 0xFF {
            *dst.get_mut(code_at)? = code;
            code_at = out;
            out = out.checked_add(1)?;
            code = 1;
        }
    }
    *dst.get_mut(code_at)? = code;
    Some(out)
}

/// COBS-decode `buf` (one frame without its closing zero) in place; returns the decoded
/// length, or `None` if it is not valid COBS.
pub fn cobs_decode(buf: &mut [u8]) -> Option<usize> {
    let (mut r, mut w) = (0usize, 0usize);
    let len = buf.len();
    while r < len {
        let code = *buf.get(r)?;
        if code == 0 {
            return None;
        }
        r = r.checked_add(1)?;
        for _ in 1..code {
            let b = *buf.get(r)?;
            if b == 0 {
                return None;
            }
            *buf.get_mut(w)? = b;
            r = r.checked_add(1)?;
            w = w.checked_add(1)?;
        }
        if code != 0xFF && r < len {
            *buf.get_mut(w)? = 0;
            w = w.checked_add(1)?;
        }
    }
    Some(w)
}

/// Write `msg` as one frame into `out` (closing zero included); returns the frame.
///
/// ```
/// use bas_embedded::store::frame::{decode, encode, MAX_FRAME};
/// use bas_embedded::store::protocol::Request;
/// let mut out = [0u8; MAX_FRAME];
/// let frame = encode(&Request::Begin { len: 218, crc: 0x1234_5678 }, &mut out).unwrap();
/// assert_eq!(frame.last(), Some(&0));
/// let mut copy = frame[..frame.len() - 1].to_vec();
/// assert_eq!(decode(&mut copy), Ok(Request::Begin { len: 218, crc: 0x1234_5678 }));
/// ```
///
/// (postcard's serializer keeps a bounds check in its varint writer, a panic path on
/// Cortex-M: the device writes its replies with
/// [`encode_reply`](super::protocol::encode_reply) and [`seal`] instead.)
pub fn encode<'o, T: Serialize>(msg: &T, out: &'o mut [u8]) -> Result<&'o [u8], FrameError> {
    let mut raw = [0u8; MAX_MESSAGE];
    let n = postcard::to_slice(msg, &mut raw)
        .map_err(|_| FrameError::TooLong)?
        .len();
    seal(raw.get(..n).unwrap_or(&[]), out)
}

/// Frame the message bytes `msg` (at most [`MAX_MESSAGE`]) into `out`: their CRC-32
/// after them, COBS, the closing zero. Returns the frame.
pub fn seal<'o>(msg: &[u8], out: &'o mut [u8]) -> Result<&'o [u8], FrameError> {
    let mut raw = [0u8; MAX_MESSAGE + CRC_LEN];
    let crc = crc32(msg);
    let with_crc = msg.len().saturating_add(CRC_LEN);
    let body = raw.get_mut(..with_crc).ok_or(FrameError::TooLong)?;
    for (d, s) in body
        .iter_mut()
        .zip(msg.iter().copied().chain(crc.to_le_bytes()))
    {
        *d = s;
    }
    let m = cobs_encode(body, out).ok_or(FrameError::TooLong)?;
    *out.get_mut(m).ok_or(FrameError::TooLong)? = 0;
    out.get(..=m).ok_or(FrameError::TooLong)
}

/// Check one frame (`frame`: the bytes before its closing zero, COBS-decoded in place):
/// returns the message's bytes and their CRC.
pub fn open(frame: &mut [u8]) -> Result<(&[u8], u32), FrameError> {
    let n = cobs_decode(frame).ok_or(FrameError::Cobs)?;
    let body_len = n.checked_sub(CRC_LEN).ok_or(FrameError::BadCrc)?;
    let (body, rest) = frame.split_at_checked(body_len).ok_or(FrameError::BadCrc)?;
    let stored = rest
        .get(..CRC_LEN)
        .and_then(|c| <[u8; 4]>::try_from(c).ok())
        .map(u32::from_le_bytes)
        .ok_or(FrameError::BadCrc)?;
    if stored != crc32(body) {
        return Err(FrameError::BadCrc);
    }
    Ok((body, stored))
}

/// Read one frame (`frame`: the bytes before its closing zero, decoded in place) as a
/// message, after checking its CRC.
pub fn decode<'a, T: Deserialize<'a>>(frame: &'a mut [u8]) -> Result<T, FrameError> {
    let (body, _) = open(frame)?;
    postcard::from_bytes(body).map_err(|_| FrameError::Decode)
}

/// Collects bytes from a serial line into frames (zero-delimited), `N` bytes at most each.
/// A frame longer than `N` is dropped whole and reported as an empty frame (so the receiver
/// answers it, and the sender resends); empty frames between zeros are skipped.
#[derive(Clone, Debug)]
pub struct Deframer<const N: usize = MAX_FRAME> {
    buf: [u8; N],
    len: usize,
    overflow: bool,
}

impl<const N: usize> Default for Deframer<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Deframer<N> {
    /// An empty deframer.
    pub const fn new() -> Self {
        Deframer {
            buf: [0; N],
            len: 0,
            overflow: false,
        }
    }

    /// Take one byte from the line; at a frame's closing zero, the frame (without it) for
    /// [`decode`]: empty when the frame overflowed the buffer.
    pub fn push(&mut self, byte: u8) -> Option<&mut [u8]> {
        if byte != 0 {
            match self.buf.get_mut(self.len) {
                Some(b) => {
                    *b = byte;
                    self.len = self.len.saturating_add(1);
                }
                None => self.overflow = true,
            }
            return None;
        }
        let len = core::mem::take(&mut self.len);
        if core::mem::take(&mut self.overflow) {
            return Some(&mut []);
        }
        if len == 0 {
            return None;
        }
        self.buf.get_mut(..len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cobs_round_trips_every_length_and_has_no_zero_inside() {
        for len in 0..600usize {
            for fill in [0u8, 1, 0xFF] {
                let src: Vec<u8> = (0..len)
                    .map(|i| {
                        if i % 7 == 3 {
                            fill
                        } else {
                            (i % 251) as u8 + 1
                        }
                    })
                    .collect();
                let mut enc = vec![0u8; len + len / 254 + 2];
                let n = cobs_encode(&src, &mut enc).unwrap();
                assert!(n <= len + len / 254 + 1, "length {len}");
                assert!(!enc[..n].contains(&0), "length {len}");
                let mut buf = enc[..n].to_vec();
                let m = cobs_decode(&mut buf).unwrap();
                assert_eq!(&buf[..m], &src[..], "length {len}");
                // One byte too little room is refused, not a panic.
                assert_eq!(cobs_encode(&src, &mut enc[..n - 1]), None);
            }
        }
    }

    #[test]
    fn bad_cobs_and_bad_crcs_are_refused() {
        assert_eq!(cobs_decode(&mut [0, 1]), None);
        assert_eq!(cobs_decode(&mut [5, 1, 2]), None);
        let mut out = [0u8; MAX_FRAME];
        let frame = encode(&(7u32, 9u8), &mut out).unwrap().to_vec();
        let body = &frame[..frame.len() - 1];
        for i in 0..body.len() * 8 {
            let mut f = body.to_vec();
            f[i / 8] ^= 1 << (i % 8);
            assert!(decode::<(u32, u8)>(&mut f).is_err(), "bit {i}");
        }
        assert_eq!(decode::<(u32, u8)>(&mut body.to_vec()), Ok((7, 9)));
        assert_eq!(decode::<(u32, u8)>(&mut [1, 1]), Err(FrameError::BadCrc));
    }

    #[test]
    fn the_deframer_splits_at_zeros_and_reports_an_overflow() {
        let mut d = Deframer::<4>::new();
        let mut frames = Vec::new();
        for &b in &[0, 0, 1, 2, 0, 9, 9, 9, 9, 9, 0, 3, 0] {
            if let Some(f) = d.push(b) {
                frames.push(f.to_vec());
            }
        }
        assert_eq!(frames, vec![vec![1, 2], vec![], vec![3]]);
    }
}
