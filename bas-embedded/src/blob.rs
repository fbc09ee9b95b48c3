//! The wire format of a fixed-point policy.
//!
//! ```text
//! offset size field
//!  0     4    magic "BASC"
//!  4     2    format version, little endian (this build: FORMAT_VERSION)
//!  6     1    state variables
//!  7     1    action dimensions
//!  8     2    weights
//! 10     2    trailer length t, little endian (0: no trailer)
//! 12     4    payload length n, little endian
//! 16     n    payload: the policy, postcard, then the values of every listed dimension
//!             (`Spacing::Listed`, in dimension order): `levels` × f32, little endian
//! 16+n   t    trailer: optional tables read in place from the blob (see `tables`)
//! 16+n+t 4    CRC-32 (ISO-HDLC) of bytes 0..16+n+t, little endian
//! ```
//! The header's counts are checked against the build's capacities *before* decoding, so a
//! blob for another board says which capacity it exceeds. Loading never allocates and never
//! panics; every single-bit flip is caught by the CRC.
use crate::action::{ActionSpace, Spacing};
use crate::error::Error;
use crate::num::Fixed;
use crate::policy::Policy;

/// The first four bytes of every blob.
pub const MAGIC: [u8; 4] = *b"BASC";
/// The format version this build writes (and the newest it reads). Version 2 gave each
/// action dimension a number of levels (2 to 65,536) instead of resolution bits, and the
/// action space a schedule; version 3 gave each dimension a spacing (listed values follow
/// the policy; a version-2 blob is evenly spaced).
pub const FORMAT_VERSION: u16 = 3;
/// The oldest format version this build reads: with the cargo feature `older-formats` (a
/// default), blobs of versions 1 and 2 load and decide exactly as they did; without it
/// only the current version (a firmware's build script rewrites an older blob it embeds
/// with `embed::current`).
pub const OLDEST_FORMAT_VERSION: u16 = if cfg!(feature = "older-formats") {
    1
} else {
    FORMAT_VERSION
};

/// Refuse what follows the policy in the payload unless it is `levels` f32 values per
/// listed dimension (`Decode`: the payload is not a policy and its values); with the
/// feature `host`, also values that are not finite and strictly increasing from the
/// dimension's `min` to its `max`. (A firmware never computes with the values, and the CRC
/// vouches that they are the exporter's, which checked them: it leaves that loop out.)
/// Integer operations only: a float compare links a library routine on Cortex-M.
#[cfg_attr(feature = "host", inline(never))]
pub(crate) fn check_listed<const D: usize>(
    action: &ActionSpace<D>,
    values: &[u8],
) -> Result<(), Error> {
    let listed = action.dims.iter().filter(|d| d.spacing == Spacing::Listed);
    let count: usize = listed.clone().map(|d| d.levels as usize).sum();
    if values.len() != count.wrapping_mul(4) {
        return Err(Error::Decode);
    }
    #[cfg(feature = "host")]
    {
        let mut words = values.chunks_exact(4).map(|w| le32(w, 0));
        for d in listed {
            // The values in f32's total order as integers, so that "increasing" is a compare.
            let mut last = i32::MIN;
            for k in 0..d.levels {
                let bits = words.next().unwrap_or(u32::MAX);
                let key = (bits ^ ((((bits as i32) >> 31) as u32) >> 1)) as i32;
                let finite = (bits >> 23) & 0xFF != 0xFF;
                let first = k != 0 || bits == d.min.to_bits();
                let last_ok = k != d.levels.wrapping_sub(1) || bits == d.max.to_bits();
                if !(finite && key > last && first && last_ok) {
                    return Err(Error::Invalid(
                        "action: listed values not increasing from min to max",
                    ));
                }
                last = key;
            }
        }
    }
    Ok(())
}

/// Value `code` of listed dimension `dim` of `action`, from its `values`.
pub(crate) fn listed_value<const D: usize>(
    action: &ActionSpace<D>,
    values: &[u8],
    dim: usize,
    code: u16,
) -> f32 {
    let before: usize = action
        .dims
        .iter()
        .take(dim)
        .filter(|d| d.spacing == Spacing::Listed)
        .map(|d| d.levels as usize)
        .sum();
    let max = action.dims.get(dim).map_or(0, |d| d.max_code());
    let at = before
        .saturating_add(usize::from(code.min(max)))
        .saturating_mul(4);
    f32::from_bits(le32(values, at))
}
/// Header size in bytes.
pub const HEADER_LEN: usize = 16;
/// Checksum size in bytes.
pub const CRC_LEN: usize = 4;

/// CRC-32/ISO-HDLC (the zlib, PNG and Ethernet CRC: reflected polynomial 0xEDB88320,
/// initial value and final XOR all ones) of `bytes`, four bits at a time from a 16-entry
/// table (64 bytes of flash): a quarter of the bitwise loop's steps, for a twentieth of the
/// flash a 256-entry table takes. The start-up cost of a blob is this loop over its bytes.
///
/// ```
/// assert_eq!(bas_embedded::blob::crc32(b"123456789"), 0xCBF4_3926);
/// ```
pub fn crc32(bytes: &[u8]) -> u32 {
    !crc32_update(u32::MAX, bytes)
}

/// The CRC-32 register after `bytes`, from `crc`: [`crc32`] a piece at a time (start from
/// `u32::MAX`, complement at the end), for a blob read from flash in pieces.
#[inline(always)]
pub(crate) fn crc32_update(mut crc: u32, bytes: &[u8]) -> u32 {
    for &b in bytes {
        crc ^= u32::from(b);
        // Two nibbles: each shifts four bits out and folds in their remainder.
        for _ in 0..2 {
            let k = (crc & 0xF) as usize;
            crc = (crc >> 4) ^ CRC32_NIBBLES.get(k).copied().unwrap_or(0);
        }
    }
    crc
}

/// The CRC of each nibble value: 4 steps of the bitwise reflected CRC-32 from it.
// Evaluated by the compiler: an index out of range would fail the build, not a decision.
#[allow(clippy::indexing_slicing, clippy::arithmetic_side_effects)]
const CRC32_NIBBLES: [u32; 16] = {
    let mut t = [0u32; 16];
    let mut i = 0;
    while i < 16 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 4 {
            c = if c & 1 == 1 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// The little-endian u16 at `at`, if `b` has it (the blob's and the trailer's reader).
pub(crate) fn le16(b: &[u8], at: usize) -> Option<u16> {
    let x = b.get(at..at.checked_add(2)?)?;
    Some(u16::from_le_bytes(<[u8; 2]>::try_from(x).ok()?))
}

fn le32(b: &[u8], at: usize) -> u32 {
    let x = b
        .get(at..at.saturating_add(4))
        .and_then(|s| <[u8; 4]>::try_from(s).ok())
        .unwrap_or_default();
    u32::from_le_bytes(x)
}

/// `Err(UnsupportedVersion)` unless this build reads format `version`.
pub(crate) fn check_version(version: u16) -> Result<(), Error> {
    if (OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&version) {
        Ok(())
    } else {
        Err(Error::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        })
    }
}

/// The header of a blob, readable without decoding the policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    /// Format version.
    pub version: u16,
    /// State variables.
    pub state_len: u8,
    /// Action dimensions.
    pub action_dims: u8,
    /// Weights.
    pub weights: u16,
    /// Payload bytes.
    pub payload_len: u32,
    /// Trailer bytes (after the payload, covered by the CRC); 0 when there is none.
    pub trailer_len: u16,
}

impl Header {
    /// Read and check the header and checksum of `blob` (magic, version, length, CRC).
    ///
    /// ```
    /// use bas_embedded::blob::Header;
    /// assert!(Header::read(b"not a blob").is_err());
    /// ```
    pub fn read(blob: &[u8]) -> Result<Header, Error> {
        if blob.len() < HEADER_LEN {
            return Err(Error::Truncated {
                needed: HEADER_LEN,
                got: blob.len(),
            });
        }
        if blob.get(0..4) != Some(&MAGIC[..]) {
            return Err(Error::BadMagic);
        }
        let version = le16(blob, 4).unwrap_or(0);
        check_version(version)?;
        let payload_len = le32(blob, 12);
        let trailer_len = le16(blob, 10).unwrap_or(0);
        let body = HEADER_LEN
            .saturating_add(payload_len as usize)
            .saturating_add(usize::from(trailer_len));
        let total = body.saturating_add(CRC_LEN);
        if blob.len() < total {
            return Err(Error::Truncated {
                needed: total,
                got: blob.len(),
            });
        }
        if blob.len() > total {
            return Err(Error::TrailingBytes {
                expected: total,
                got: blob.len(),
            });
        }
        let stored = le32(blob, body);
        let computed = crc32(blob.get(..body).unwrap_or(&[]));
        if stored != computed {
            return Err(Error::BadChecksum { stored, computed });
        }
        Ok(Header {
            version,
            state_len: blob.get(6).copied().unwrap_or(0),
            action_dims: blob.get(7).copied().unwrap_or(0),
            weights: le16(blob, 8).unwrap_or(0),
            payload_len,
            trailer_len,
        })
    }

    /// The trailer of `blob` (empty when there is none); `blob` is the one read.
    pub fn trailer<'a>(&self, blob: &'a [u8]) -> &'a [u8] {
        let start = HEADER_LEN.saturating_add(self.payload_len as usize);
        blob.get(start..start.saturating_add(usize::from(self.trailer_len)))
            .unwrap_or(&[])
    }
}

/// The checks every load starts with: header, CRC, then the capacities S, D and F.
pub(crate) fn check_blob<const S: usize, const D: usize, const F: usize>(
    blob: &[u8],
) -> Result<Header, Error> {
    let header = Header::read(blob)?;
    if usize::from(header.state_len) > S {
        return Err(Error::Capacity {
            what: "state variables",
            needed: header.state_len.into(),
            capacity: S,
        });
    }
    if usize::from(header.action_dims) > D {
        return Err(Error::Capacity {
            what: "action dimensions",
            needed: header.action_dims.into(),
            capacity: D,
        });
    }
    if usize::from(header.weights) > F {
        return Err(Error::Capacity {
            what: "weights",
            needed: header.weights.into(),
            capacity: F,
        });
    }
    Ok(header)
}

impl<const S: usize, const D: usize, const F: usize> Policy<Fixed, S, D, F> {
    /// Load a policy from a blob made by `bas-train export`.
    ///
    /// Checks, in order: length, magic, version, CRC, the capacities S, D and F, the
    /// payload, and the consistency of the decoded policy. Allocates nothing. Reads every
    /// format version from [`OLDEST_FORMAT_VERSION`] to [`FORMAT_VERSION`].
    ///
    /// ```
    /// use bas_embedded::{blob::FORMAT_VERSION, Error, PendulumPolicy};
    /// let mut blob = *b"BASC\x07\x00\x02\x01\x1f\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00";
    /// assert_eq!(PendulumPolicy::from_blob(&blob[..3]), Err(Error::Truncated { needed: 16, got: 3 }));
    /// assert_eq!(
    ///     PendulumPolicy::from_blob(&blob),
    ///     Err(Error::UnsupportedVersion { found: 7, supported: FORMAT_VERSION })
    /// );
    /// blob[0] = b'X';
    /// assert_eq!(PendulumPolicy::from_blob(&blob), Err(Error::BadMagic));
    /// ```
    pub fn from_blob(blob: &[u8]) -> Result<Self, Error> {
        let header = check_blob::<S, D, F>(blob)?;
        if header.version != FORMAT_VERSION {
            // An older layout: the in-place reader knows every version.
            let mut policy = Self::EMPTY;
            policy.load_blob(blob)?;
            return Ok(policy);
        }
        let end = HEADER_LEN.saturating_add(header.payload_len as usize);
        let payload = blob.get(HEADER_LEN..end).ok_or(Error::Decode)?;
        let (policy, rest): (Self, &[u8]) =
            postcard::take_from_bytes(payload).map_err(|_| Error::Decode)?;
        if usize::from(policy.state_len) != usize::from(header.state_len)
            || policy.action.dims.len() != usize::from(header.action_dims)
            || policy.weights.len() != usize::from(header.weights)
        {
            return Err(Error::Invalid("header: counts differ from the payload"));
        }
        policy.validate()?;
        check_listed(&policy.action, rest)?;
        Ok(policy)
    }

    /// Write the policy as a blob into `buf`; returns the number of bytes used (a policy
    /// with listed dimensions needs their values: [`to_blob_parts`](Self::to_blob_parts)).
    pub fn to_blob(&self, buf: &mut [u8]) -> Result<usize, Error> {
        self.to_blob_parts(&[], &[], buf)
    }

    /// [`to_blob`](Self::to_blob) with the values of every listed dimension (one list per
    /// listed dimension, in dimension order) after the policy, and `trailer` after the
    /// payload (its length in the header, covered by the CRC). A trailer holds tables a
    /// decision reads in place from the blob, such as the tables of the Gaussian fast path.
    pub fn to_blob_parts(
        &self,
        listed: &[&[f32]],
        trailer: &[u8],
        buf: &mut [u8],
    ) -> Result<usize, Error> {
        self.validate()?;
        let t16 =
            u16::try_from(trailer.len()).map_err(|_| Error::Invalid("trailer: over 64 KiB"))?;
        if buf.len() < HEADER_LEN.saturating_add(CRC_LEN) {
            return Err(Error::BufferTooSmall);
        }
        let (head, rest) = buf.split_at_mut(HEADER_LEN);
        let room = rest.len().saturating_sub(CRC_LEN);
        let mut n = postcard::to_slice(self, rest.get_mut(..room).ok_or(Error::BufferTooSmall)?)
            .map_err(|_| Error::BufferTooSmall)?
            .len();
        let policy_end = n;
        for v in listed.iter().flat_map(|l| l.iter()) {
            let at = n.saturating_add(4);
            rest.get_mut(n..at)
                .filter(|_| at <= room)
                .ok_or(Error::BufferTooSmall)?
                .copy_from_slice(&v.to_le_bytes());
            n = at;
        }
        check_listed(&self.action, rest.get(policy_end..n).unwrap_or(&[]))?;
        head.copy_from_slice(&[0u8; HEADER_LEN]);
        head.get_mut(0..4)
            .ok_or(Error::BufferTooSmall)?
            .copy_from_slice(&MAGIC);
        head.get_mut(4..6)
            .ok_or(Error::BufferTooSmall)?
            .copy_from_slice(&FORMAT_VERSION.to_le_bytes());
        if let Some(b) = head.get_mut(6) {
            *b = self.state_len;
        }
        if let Some(b) = head.get_mut(7) {
            *b = (self.action.dims.len() & 0xFF) as u8;
        }
        let w = u16::try_from(self.weights.len())
            .map_err(|_| Error::Invalid("weights: more than 65535"))?;
        head.get_mut(8..10)
            .ok_or(Error::BufferTooSmall)?
            .copy_from_slice(&w.to_le_bytes());
        let n32 = u32::try_from(n).map_err(|_| Error::BufferTooSmall)?;
        head.get_mut(12..16)
            .ok_or(Error::BufferTooSmall)?
            .copy_from_slice(&n32.to_le_bytes());
        head.get_mut(10..12)
            .ok_or(Error::BufferTooSmall)?
            .copy_from_slice(&t16.to_le_bytes());
        let at = HEADER_LEN.saturating_add(n);
        let body = at.saturating_add(trailer.len());
        buf.get_mut(at..body)
            .ok_or(Error::BufferTooSmall)?
            .copy_from_slice(trailer);
        let crc = crc32(buf.get(..body).ok_or(Error::BufferTooSmall)?);
        buf.get_mut(body..body.saturating_add(CRC_LEN))
            .ok_or(Error::BufferTooSmall)?
            .copy_from_slice(&crc.to_le_bytes());
        Ok(body.saturating_add(CRC_LEN))
    }
}

#[cfg(test)]
mod tests {
    use super::crc32;
    use proptest::prelude::*;

    const REFERENCE: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

    /// The nibble-table CRC is the CRC-32/ISO-HDLC of the `crc` crate, on every single byte
    /// and the empty input.
    #[test]
    fn crc32_is_iso_hdlc() {
        assert_eq!(crc32(&[]), REFERENCE.checksum(&[]));
        for b in 0..=255u8 {
            assert_eq!(crc32(&[b]), REFERENCE.checksum(&[b]), "byte {b}");
        }
    }

    proptest! {
        /// … and on any input up to 8 KB (a blob's size).
        #[test]
        fn crc32_matches_the_reference(bytes in proptest::collection::vec(any::<u8>(), 0..8192)) {
            prop_assert_eq!(crc32(&bytes), REFERENCE.checksum(&bytes));
        }
    }
}
