//! What can go wrong storing or finding a policy.
use core::fmt;

use crate::error::Error;

/// What went wrong storing or finding a policy. `E` is the flash driver's error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum StoreError<E> {
    /// The flash driver failed (or power was lost).
    Flash(E),
    /// The layout does not fit the flash; says why.
    Layout(&'static str),
    /// Neither slot holds a valid policy (an empty store, or both corrupted).
    NoValidPolicy,
    /// The blob is larger than a slot holds.
    TooLarge {
        /// The blob's length.
        len: usize,
        /// The largest blob a slot holds ([`Layout::capacity`](super::Layout::capacity)).
        capacity: usize,
    },
    /// The caller's buffer is smaller than the active blob.
    BufferTooSmall {
        /// The blob's length.
        needed: usize,
        /// The buffer's length.
        got: usize,
    },
    /// The blob is not a valid blob (as [`crate::blob::Header::read`] says).
    Blob(Error),
    /// The blob written is valid but its CRC is not the one announced by `begin`.
    Mismatch {
        /// The CRC announced.
        expected: u32,
        /// The written blob's CRC.
        found: u32,
    },
    /// `append` or `commit` without an update begun (or after one failed).
    NotStarted,
    /// More bytes than the length announced by `begin`.
    Overrun {
        /// The length announced.
        len: usize,
    },
    /// `commit` before every byte announced was appended.
    Incomplete {
        /// Bytes appended.
        written: usize,
        /// The length announced.
        len: usize,
    },
    /// The slot header written does not read back (a worn or failing sector).
    WriteVerify,
}

impl<E> From<Error> for StoreError<E> {
    fn from(e: Error) -> Self {
        StoreError::Blob(e)
    }
}

impl<E: fmt::Debug> fmt::Display for StoreError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StoreError::Flash(e) => write!(f, "flash error: {e:?}"),
            StoreError::Layout(why) => write!(f, "store layout does not fit the flash: {why}"),
            StoreError::NoValidPolicy => write!(f, "no valid policy in either slot"),
            StoreError::TooLarge { len, capacity } => {
                write!(f, "blob of {len} bytes, a slot holds {capacity}")
            }
            StoreError::BufferTooSmall { needed, got } => {
                write!(f, "buffer of {got} bytes for a blob of {needed}")
            }
            StoreError::Blob(e) => write!(f, "{e}"),
            StoreError::Mismatch { expected, found } => write!(
                f,
                "blob CRC-32 {found:#010x} is not the {expected:#010x} announced"
            ),
            StoreError::NotStarted => write!(f, "no update in progress"),
            StoreError::Overrun { len } => write!(f, "more than the {len} bytes announced"),
            StoreError::Incomplete { written, len } => {
                write!(f, "commit after {written} of {len} bytes")
            }
            StoreError::WriteVerify => write!(f, "the slot header does not read back"),
        }
    }
}

impl<E: fmt::Debug> core::error::Error for StoreError<E> {}
