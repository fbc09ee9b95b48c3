//! Which check of the loader refuses a corrupted blob: every single-bit flip and every
//! truncation of a blob gets the error of the one check that must catch it.
//!
//! The header is read in order (see `bas_embedded::blob`): a flip in the magic is the
//! magic's, in the version the version's, in the trailer or payload length the length
//! check's (the blob is then shorter or longer than its header says), anywhere else (the
//! counts, the payload, the trailer, the CRC itself) the CRC's. A truncation is always the
//! length check's.
use bas_embedded::blob::{CRC_LEN, FORMAT_VERSION, HEADER_LEN, OLDEST_FORMAT_VERSION};
use bas_embedded::Error;

/// The check that must refuse a corrupted blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Check {
    /// Bytes 0..4.
    Magic,
    /// Bytes 4..6.
    Version,
    /// The lengths: the header asks for `needed` bytes, the blob has `got`.
    Length {
        /// Bytes the header (or the header's own size) asks for.
        needed: usize,
        /// Bytes there are.
        got: usize,
    },
    /// The CRC-32.
    Crc,
}

fn le(b: &[u8], at: usize, n: usize) -> usize {
    b[at..at + n]
        .iter()
        .rev()
        .fold(0usize, |acc, x| acc << 8 | usize::from(*x))
}

/// The blob's total length as its header says it (payload at 12..16, trailer at 10..12).
fn total(b: &[u8]) -> usize {
    HEADER_LEN + le(b, 12, 4) + le(b, 10, 2) + CRC_LEN
}

impl Check {
    /// The check that refuses `blob` with bit `bit` of byte `byte` flipped.
    pub fn of_flip(blob: &[u8], byte: usize, bit: u8) -> Check {
        match byte {
            0..4 => Check::Magic,
            4..6 => {
                // A flip that lands on another version this build reads (3 → 2, say) is
                // the CRC's to catch.
                let mut c = blob.to_vec();
                c[byte] ^= 1 << bit;
                let v = u16::from_le_bytes([c[4], c[5]]);
                if (OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&v) {
                    Check::Crc
                } else {
                    Check::Version
                }
            }
            10..16 => {
                let mut c = blob.to_vec();
                c[byte] ^= 1 << bit;
                Check::Length {
                    needed: total(&c),
                    got: c.len(),
                }
            }
            _ => Check::Crc,
        }
    }

    /// The check that refuses the first `n` bytes of `blob` (n < its length).
    pub fn of_truncation(blob: &[u8], n: usize) -> Check {
        Check::Length {
            needed: if n < HEADER_LEN {
                HEADER_LEN
            } else {
                total(blob)
            },
            got: n,
        }
    }

    /// Whether `e` is this check's error (with its numbers, for the length check).
    pub fn refused(&self, e: &Error) -> bool {
        match (*self, e) {
            (Check::Magic, Error::BadMagic) => true,
            (Check::Version, Error::UnsupportedVersion { .. }) => true,
            (Check::Crc, Error::BadChecksum { stored, computed }) => stored != computed,
            (Check::Length { needed, got }, Error::Truncated { needed: n, got: g }) => {
                needed > got && (*n, *g) == (needed, got)
            }
            (Check::Length { needed, got }, Error::TrailingBytes { expected, got: g }) => {
                needed < got && (*expected, *g) == (needed, got)
            }
            _ => false,
        }
    }
}

/// Every single-bit flip and every truncation of `blob` (which `load` accepts) is refused by
/// `load` with the error of the check that must catch it; one byte more is trailing bytes.
/// Returns how many corruptions each check refused (magic, version, length, CRC).
pub fn assert_every_corruption_refused(
    blob: &[u8],
    load: impl Fn(&[u8]) -> Result<(), Error>,
) -> [usize; 4] {
    assert_eq!(load(blob), Ok(()), "the blob itself must load");
    let mut counts = [0usize; 4];
    let mut tally = |check: Check, e: Error, what: &str| {
        assert!(check.refused(&e), "{what}: expected {check:?}, got {e:?}");
        counts[match check {
            Check::Magic => 0,
            Check::Version => 1,
            Check::Length { .. } => 2,
            Check::Crc => 3,
        }] += 1;
    };
    for i in 0..blob.len() {
        for bit in 0..8u8 {
            let mut c = blob.to_vec();
            c[i] ^= 1 << bit;
            let e = load(&c).expect_err("a flipped blob loaded");
            tally(
                Check::of_flip(blob, i, bit),
                e,
                &format!("byte {i} bit {bit}"),
            );
        }
    }
    for n in 0..blob.len() {
        let e = load(&blob[..n]).expect_err("a truncated blob loaded");
        tally(
            Check::of_truncation(blob, n),
            e,
            &format!("truncated to {n}"),
        );
    }
    let mut longer = blob.to_vec();
    longer.push(0);
    let e = load(&longer).expect_err("a longer blob loaded");
    let check = Check::Length {
        needed: blob.len(),
        got: longer.len(),
    };
    tally(check, e, "one byte more");
    counts
}
