//! The one error type of the crate.
use core::fmt;

/// What went wrong loading a blob or making a decision.
// A word-sized tag: no field sits in the bytes after a one-byte tag, so that a copy of an
// error is word moves (with a one-byte tag, the Cortex-M0 build linked a 594-byte memcpy for
// the 3 bytes after it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
#[repr(u32)]
pub enum Error {
    /// The blob is shorter than its header says (or than a header).
    Truncated {
        /// Bytes the blob needs.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// Bytes follow the checksum.
    TrailingBytes {
        /// Bytes the blob should have.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// The first four bytes are not the blob magic `BASC`.
    BadMagic,
    /// The blob's format version is not one this build reads.
    UnsupportedVersion {
        /// Version in the blob.
        found: u16,
        /// Newest version this build reads (it reads every one from
        /// [`OLDEST_FORMAT_VERSION`](crate::blob::OLDEST_FORMAT_VERSION) on).
        supported: u16,
    },
    /// The CRC-32 does not match: the blob is corrupted.
    BadChecksum {
        /// Checksum stored in the blob.
        stored: u32,
        /// Checksum of the bytes.
        computed: u32,
    },
    /// The blob needs more room than this build's capacities give.
    Capacity {
        /// Which capacity.
        what: &'static str,
        /// What the blob needs.
        needed: usize,
        /// What this build has.
        capacity: usize,
    },
    /// The payload does not decode as a policy.
    Decode,
    /// The policy decodes but its parts disagree; names the field.
    Invalid(&'static str),
    /// A decision got the wrong number of state readings.
    StateLength {
        /// Readings the policy takes.
        expected: u8,
        /// Readings given.
        got: usize,
    },
    /// The output buffer is too small for the blob.
    BufferTooSmall,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Truncated { needed, got } => {
                write!(f, "blob truncated: needs {needed} bytes, got {got}")
            }
            Error::TrailingBytes { expected, got } => {
                write!(
                    f,
                    "blob has trailing bytes: expected {expected} bytes, got {got}"
                )
            }
            Error::BadMagic => write!(f, "not a policy blob (magic is not BASC)"),
            Error::UnsupportedVersion { found, supported } => {
                write!(
                    f,
                    "blob format version {found} is not supported (this build reads versions {} to {supported})",
                    crate::blob::OLDEST_FORMAT_VERSION
                )
            }
            Error::BadChecksum { stored, computed } => {
                write!(
                    f,
                    "blob corrupted: CRC-32 {stored:#010x} stored, {computed:#010x} computed"
                )
            }
            Error::Capacity {
                what,
                needed,
                capacity,
            } => {
                write!(
                    f,
                    "blob needs {needed} {what}, this build has room for {capacity}"
                )
            }
            Error::Decode => write!(f, "blob payload does not decode as a policy"),
            Error::Invalid(field) => write!(f, "blob policy is inconsistent: {field}"),
            Error::StateLength { expected, got } => {
                write!(f, "expected {expected} state readings, got {got}")
            }
            Error::BufferTooSmall => write!(f, "output buffer too small for the blob"),
        }
    }
}

impl core::error::Error for Error {}
