//! One slot: its header, the order of sequence numbers, and checking a blob where it lies.
//!
//! ```text
//! offset size slot header (32 bytes, at the slot's first byte)
//!  0     4    magic "BASS"
//!  4     2    slot format version, little endian (SLOT_FORMAT)
//!  6     2    reserved, 0
//!  8     4    sequence number, little endian (wrapping: see `is_newer`)
//! 12     4    blob length, little endian
//! 16     4    the blob's CRC-32 (its last four bytes), little endian
//! 20     8    reserved, 0
//! 28     4    CRC-32 (ISO-HDLC) of bytes 0..28, little endian
//! ```
//! The blob follows at byte 32, padded with 0xFF to a multiple of 32 bytes.
use embedded_storage::nor_flash::ReadNorFlash;

use super::StoreError;
use crate::blob::{crc32, crc32_update, le16, CRC_LEN, HEADER_LEN, MAGIC};
use crate::error::Error;

/// The first four bytes of a committed slot (a blob starts with `BASC`, a slot with `BASS`).
pub const SLOT_MAGIC: [u8; 4] = *b"BASS";
/// The slot header's format version this build writes and reads.
pub const SLOT_FORMAT: u16 = 1;
/// The slot header's size, and the store's unit of alignment: the blob starts this far into
/// its slot and is padded to a multiple of it, so every read and write of the store is
/// aligned for a flash whose `READ_SIZE` and `WRITE_SIZE` divide it.
pub const SLOT_HEADER_LEN: usize = 32;
/// The smallest blob: a blob header and its CRC.
pub const MIN_BLOB_LEN: usize = HEADER_LEN + CRC_LEN;

/// `SLOT_HEADER_LEN - 1`, for rounding to the unit with a mask.
pub(crate) const UNIT_MASK: usize = SLOT_HEADER_LEN.wrapping_sub(1);
/// The bytes the header's own CRC covers.
const COVERED: usize = 28;

/// What makes a slot's blob a candidate policy: written after the blob, so a slot whose
/// write was cut short has no valid header and is never chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SlotHeader {
    /// Bigger (in wrapping order, [`is_newer`]) is newer: each update takes the active
    /// slot's number plus one.
    pub sequence: u32,
    /// The blob's length in bytes.
    pub blob_len: u32,
    /// The blob's own CRC-32 (its last four bytes): which blob the header was written for.
    pub blob_crc: u32,
}

fn le32(b: &[u8], at: usize) -> u32 {
    b.get(at..at.saturating_add(4))
        .and_then(|s| <[u8; 4]>::try_from(s).ok())
        .map_or(0, u32::from_le_bytes)
}

fn put(b: &mut [u8], at: usize, bytes: &[u8]) {
    for (d, s) in b.iter_mut().skip(at).zip(bytes) {
        *d = *s;
    }
}

impl SlotHeader {
    /// The header as it is written to flash, its CRC included.
    ///
    /// ```
    /// use bas_embedded::store::SlotHeader;
    /// let h = SlotHeader { sequence: 7, blob_len: 300, blob_crc: 0xdead_beef };
    /// assert_eq!(SlotHeader::from_bytes(&h.to_bytes()), Some(h));
    /// ```
    pub fn to_bytes(&self) -> [u8; SLOT_HEADER_LEN] {
        let mut b = [0u8; SLOT_HEADER_LEN];
        put(&mut b, 0, &SLOT_MAGIC);
        put(&mut b, 4, &SLOT_FORMAT.to_le_bytes());
        put(&mut b, 8, &self.sequence.to_le_bytes());
        put(&mut b, 12, &self.blob_len.to_le_bytes());
        put(&mut b, 16, &self.blob_crc.to_le_bytes());
        let crc = crc32(b.get(..COVERED).unwrap_or(&[]));
        put(&mut b, COVERED, &crc.to_le_bytes());
        b
    }

    /// The header in `b`, if `b` holds one: magic, format and the header's CRC all right
    /// (an erased, torn or bit-flipped header is `None`).
    pub fn from_bytes(b: &[u8; SLOT_HEADER_LEN]) -> Option<SlotHeader> {
        let covered = b.get(..COVERED)?;
        if b.get(0..4) != Some(&SLOT_MAGIC[..])
            || le16(b, 4) != Some(SLOT_FORMAT)
            || le32(b, COVERED) != crc32(covered)
        {
            return None;
        }
        Some(SlotHeader {
            sequence: le32(b, 8),
            blob_len: le32(b, 12),
            blob_crc: le32(b, 16),
        })
    }
}

/// Whether sequence number `a` is newer than `b`, in wrapping order: `a` is newer when it
/// is at most 2³¹ − 1 steps after `b`, so the count may wrap past `u32::MAX` to 0.
///
/// ```
/// use bas_embedded::store::is_newer;
/// assert!(is_newer(2, 1));
/// assert!(is_newer(0, u32::MAX));
/// assert!(!is_newer(5, 5));
/// ```
pub fn is_newer(a: u32, b: u32) -> bool {
    (a.wrapping_sub(b) as i32) > 0
}

/// The checks of `blob::Header::read` that need only the blob's first 16 bytes and its
/// length: magic, version, and that the header's lengths add up to `len`.
fn check_head(head: &[u8], len: usize) -> Result<(), Error> {
    if head.get(0..4) != Some(&MAGIC[..]) {
        return Err(Error::BadMagic);
    }
    crate::blob::check_version(le16(head, 4).unwrap_or(0))?;
    let total = HEADER_LEN
        .saturating_add(le32(head, 12) as usize)
        .saturating_add(usize::from(le16(head, 10).unwrap_or(0)))
        .saturating_add(CRC_LEN);
    if total > len {
        return Err(Error::Truncated {
            needed: total,
            got: len,
        });
    }
    if total < len {
        return Err(Error::TrailingBytes {
            expected: total,
            got: len,
        });
    }
    Ok(())
}

/// Check the `len`-byte blob at flash offset `at` where it lies, 32 bytes at a time (no
/// buffer of the blob's size): the checks of `blob::Header::read`, its CRC included.
/// Returns the blob's CRC. `at` is 32-aligned and the padded blob lies within the flash.
pub(crate) fn verify<F: ReadNorFlash>(
    flash: &mut F,
    at: u32,
    len: usize,
) -> Result<u32, StoreError<F::Error>> {
    if len < MIN_BLOB_LEN {
        return Err(StoreError::Blob(Error::Truncated {
            needed: MIN_BLOB_LEN,
            got: len,
        }));
    }
    let body = len.saturating_sub(CRC_LEN);
    let mut digest = u32::MAX;
    let mut stored = [0u8; CRC_LEN];
    let mut unit = [0u8; SLOT_HEADER_LEN];
    let mut pos = 0usize;
    while pos < len {
        let offset = u32::try_from(pos)
            .ok()
            .and_then(|p| at.checked_add(p))
            .ok_or(StoreError::Layout("blob beyond the flash"))?;
        flash.read(offset, &mut unit).map_err(StoreError::Flash)?;
        if pos == 0 {
            check_head(&unit, len).map_err(StoreError::Blob)?;
        }
        let end = pos.saturating_add(SLOT_HEADER_LEN).min(len);
        // Body bytes of this unit go to the CRC, the last four bytes are the stored CRC.
        let body_end = end.min(body);
        if body_end > pos {
            digest = crc32_update(
                digest,
                unit.get(..body_end.saturating_sub(pos)).unwrap_or(&[]),
            );
        }
        for g in pos.max(body)..end {
            if let (Some(d), Some(s)) = (
                stored.get_mut(g.saturating_sub(body)),
                unit.get(g.saturating_sub(pos)),
            ) {
                *d = *s;
            }
        }
        pos = end;
    }
    let stored = u32::from_le_bytes(stored);
    let computed = !digest;
    if stored != computed {
        return Err(StoreError::Blob(Error::BadChecksum { stored, computed }));
    }
    Ok(stored)
}

/// The CRC field of a blob already checked by `blob::Header::read` (its last four bytes).
pub(crate) fn blob_crc(blob: &[u8]) -> u32 {
    le32(blob, blob.len().saturating_sub(CRC_LEN))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_bit_of_a_header_is_covered() {
        let h = SlotHeader {
            sequence: 0x0102_0304,
            blob_len: 777,
            blob_crc: 0xa5a5_5a5a,
        };
        let b = h.to_bytes();
        assert_eq!(SlotHeader::from_bytes(&b), Some(h));
        for i in 0..SLOT_HEADER_LEN * 8 {
            let mut f = b;
            f[i / 8] ^= 1 << (i % 8);
            assert_eq!(SlotHeader::from_bytes(&f), None, "bit {i}");
        }
        assert_eq!(SlotHeader::from_bytes(&[0xFF; SLOT_HEADER_LEN]), None);
        assert_eq!(SlotHeader::from_bytes(&[0; SLOT_HEADER_LEN]), None);
    }

    #[test]
    fn sequence_order_wraps() {
        assert!(is_newer(1, 0));
        assert!(!is_newer(0, 1));
        assert!(is_newer(0, u32::MAX));
        assert!(is_newer(3, u32::MAX - 2));
        assert!(!is_newer(u32::MAX, 0));
        assert!(!is_newer(7, 7));
    }
}
