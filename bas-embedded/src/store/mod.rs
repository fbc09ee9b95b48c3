//! A policy store on NOR flash that survives a power cut: two slots, A and B, and a new
//! policy is written into the one not in use while the other keeps running.
//!
//! (Cargo feature `store`; any flash with an [`embedded_storage::nor_flash::NorFlash`]
//! driver whose `READ_SIZE` and `WRITE_SIZE` divide 32 bytes.)
//!
//! # Layout
//!
//! Two slots of `slot_len` bytes, A at `base`, B right after it, each starting on an
//! erase-sector boundary ([`Layout`]). A slot is a 32-byte [`SlotHeader`] — magic `BASS`,
//! sequence number, blob length, the blob's CRC-32, and a CRC-32 of the header itself —
//! and then the blob (magic `BASC`, its own CRC-32: see [`crate::blob`]), padded with 0xFF
//! to a multiple of 32 bytes:
//!
//! ```text
//! base            base + 32                           base + slot_len
//! | header A (32) | blob A, padded ...                | header B (32) | blob B ...  |
//! ```
//!
//! # Which slot is active
//!
//! A slot is valid when its header reads back whole (magic, format, its own CRC), its
//! length fits the slot, and its blob passes every check of [`crate::blob::Header::read`]
//! (magic, version, lengths, CRC) with the CRC the header names. Of the valid slots, the
//! one with the newer sequence number ([`is_newer`]: wrapping order, so the count may pass
//! `u32::MAX`) is active; if it is not valid the other one is; if neither is,
//! [`StoreError::NoValidPolicy`]. A flipped bit anywhere in the header or the blob makes a
//! slot invalid, and the other slot is used.
//!
//! # Writing a new policy
//!
//! [`PolicyStore::update`] (or [`begin`](PolicyStore::begin) /
//! [`append`](PolicyStore::append) / [`commit`](PolicyStore::commit), a chunk at a time,
//! as the serial [`protocol`] does):
//!
//! 1. the idle slot (the one not active) is erased, the sector that holds its header
//!    first, so from the first erased byte on it is no candidate;
//! 2. the blob is written into it, in order, 32 bytes at a time;
//! 3. the blob is read back from flash and checked (every check of `Header::read`, and the
//!    CRC announced by `begin`);
//! 4. only then the header is written, with the active slot's sequence number plus one:
//!    the last write of an update, and the one that makes the new slot active.
//!
//! The active slot is never erased or written. So a power cut at any byte of any write, or
//! an erase interrupted anywhere, leaves the old slot as it was and the new slot without a
//! valid header (or, once the header is down, complete): the next start-up runs the old
//! policy or the new one, never none and never a mix. Each update alternates slots, and
//! the previous policy stays in the idle slot as the fall-back until the next update
//! erases it. Only the very first update of an empty store has nothing to fall back on.
//!
//! # Reading the active policy
//!
//! The `NorFlash` trait reads into a buffer: [`PolicyStore::active`] copies the active
//! blob into yours (give it [`Layout::capacity`] bytes, in a `static`) and returns it, for
//! [`crate::Controller::load`]. A firmware whose flash is memory-mapped can instead load
//! the blob in place: [`PolicyStore::active_slot`] checks the slots where they lie and
//! returns the active blob's flash offset ([`SlotInfo::blob_offset`]); the blob is the
//! `blob_len` bytes at the flash's mapped address plus that offset.
//!
//! Nothing here allocates or panics.
use embedded_storage::nor_flash::NorFlash;

use crate::blob::Header;

mod error;
pub mod frame;
pub mod protocol;
#[cfg(feature = "host")]
pub mod sim;
mod slot;
mod update;

pub use error::StoreError;
pub use slot::{is_newer, SlotHeader, MIN_BLOB_LEN, SLOT_FORMAT, SLOT_HEADER_LEN, SLOT_MAGIC};
pub use update::Progress;

use slot::UNIT_MASK;

/// One of the two slots.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Slot {
    /// The slot at the layout's base.
    A,
    /// The slot after A.
    B,
}

impl Slot {
    /// The other slot: where the next update goes when this one is active.
    pub fn other(self) -> Slot {
        match self {
            Slot::A => Slot::B,
            Slot::B => Slot::A,
        }
    }
}

/// Where the two slots lie in the flash: A at `base`, B at `base + slot_len`. Both must be
/// multiples of the flash's `ERASE_SIZE` (and of 32), and both slots within the flash.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Flash offset of slot A.
    pub base: u32,
    /// Bytes per slot: the header (32) plus the largest blob, rounded up to sectors.
    pub slot_len: u32,
}

impl Layout {
    /// Slot A at `base`, slot B at `base + slot_len`.
    pub const fn new(base: u32, slot_len: u32) -> Self {
        Layout { base, slot_len }
    }

    /// Flash offset of `slot`'s header.
    pub fn slot_offset(&self, slot: Slot) -> u32 {
        match slot {
            Slot::A => self.base,
            Slot::B => self.base.saturating_add(self.slot_len),
        }
    }

    /// Flash offset of `slot`'s blob (32 bytes after its header).
    pub fn blob_offset(&self, slot: Slot) -> u32 {
        self.slot_offset(slot)
            .saturating_add(SLOT_HEADER_LEN as u32)
    }

    /// The largest blob a slot holds: `slot_len − 32` (what [`PolicyStore::active`]'s
    /// buffer needs at most).
    pub fn capacity(&self) -> usize {
        (self.slot_len as usize).saturating_sub(SLOT_HEADER_LEN)
    }
}

/// The active slot, as [`PolicyStore::active_slot`] found it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SlotInfo {
    /// Which slot.
    pub slot: Slot,
    /// Its sequence number.
    pub sequence: u32,
    /// The blob's flash offset (add the flash's mapped address to load it in place).
    pub blob_offset: u32,
    /// The blob's length.
    pub blob_len: u32,
    /// The blob's CRC-32 (its last four bytes).
    pub blob_crc: u32,
}

/// The slots with a whole header, newest first.
type Candidates = [Option<(Slot, SlotHeader)>; 2];

/// An update begun and not yet committed (see [`PolicyStore::begin`]).
#[derive(Clone, Copy, Debug)]
struct Pending {
    slot: Slot,
    sequence: u32,
    len: usize,
    crc: u32,
    /// Bytes appended (those in `unit` included).
    written: usize,
    /// The last partial 32-byte unit, not yet written.
    unit: [u8; SLOT_HEADER_LEN],
    fill: usize,
}

/// Two policy slots on a NOR flash: the active policy at start-up, and updates that
/// survive a power cut (see the [module docs](self)).
///
/// ```
/// use bas_embedded::store::{sim::SimFlash, Layout, PolicyStore, StoreError};
/// # fn blob() -> Vec<u8> {
/// #     use bas_embedded::{*, policy::*, features::Features};
/// #     let p: AnyPolicyF64 = Policy::from_parts(PolicyParts {
/// #         action: ActionSpace { dims: [Dimension::even(-1.0, 1.0, 256)].into_iter().collect(), schedule: bas_embedded::action::Schedule::Sequential },
/// #         search: Search::BinaryV, state_len: 1,
/// #         state_axes: [StateAxis { row: [1.0].into_iter().collect(), offset: 0.0, limit: 8.0 }].into_iter().collect(),
/// #         action_axes: [ActionAxis { origin: -1.0, step: 2.0 / 510.0 }].into_iter().collect(),
/// #         features: Features::Rbf { kernel: Kernel::Thesis, centres: [[0.0].into_iter().collect(), [0.0].into_iter().collect()].into_iter().collect() },
/// #         weights: [0.5, 1.0].into_iter().collect(), weight_exp: 0,
/// #     }).unwrap();
/// #     let mut buf = vec![0; 4096];
/// #     let n = AnyPolicy::quantise(&p).unwrap().to_blob(&mut buf).unwrap();
/// #     buf.truncate(n);
/// #     buf
/// # }
/// // 8 KiB of flash in 1 KiB sectors; two 4 KiB slots at offset 0.
/// let mut flash = SimFlash::<8192>::new();
/// let mut store = PolicyStore::new(&mut flash, Layout::new(0, 4096))?;
/// assert_eq!(store.active(&mut [0; 4064]), Err(StoreError::NoValidPolicy));
///
/// let blob: Vec<u8> = blob(); // from `bas-train export`
/// let written = store.update(&blob)?;
/// let mut buf = [0u8; 4064]; // Layout::capacity(): a `static` on a microcontroller
/// assert_eq!(store.active(&mut buf)?, &blob[..]);
/// assert_eq!(store.active_slot()?, written);
/// # Ok::<(), StoreError<bas_embedded::store::sim::SimError>>(())
/// ```
#[derive(Debug)]
pub struct PolicyStore<F> {
    flash: F,
    layout: Layout,
    erase_size: u32,
    pending: Option<Pending>,
}

impl<F: NorFlash> PolicyStore<F> {
    /// A store of two slots laid out on `flash` by `layout`; reads and writes nothing.
    /// Refuses a layout not aligned to the flash's erase sectors, beyond its capacity, or
    /// too small for a blob, and a flash whose `READ_SIZE` or `WRITE_SIZE` does not divide
    /// 32 bytes.
    pub fn new(flash: F, layout: Layout) -> Result<Self, StoreError<F::Error>> {
        let divides_unit = |n: usize| n != 0 && SLOT_HEADER_LEN.checked_rem(n) == Some(0);
        if !divides_unit(F::READ_SIZE) || !divides_unit(F::WRITE_SIZE) {
            return Err(StoreError::Layout(
                "READ_SIZE and WRITE_SIZE must divide 32 bytes",
            ));
        }
        let erase_size = u32::try_from(F::ERASE_SIZE)
            .ok()
            .filter(|&e| e != 0)
            .ok_or(StoreError::Layout("ERASE_SIZE must be 1 to 2^32 - 1"))?;
        let aligned = |x: u32| x.checked_rem(erase_size) == Some(0) && x as usize & UNIT_MASK == 0;
        if !aligned(layout.base) || !aligned(layout.slot_len) {
            return Err(StoreError::Layout(
                "base and slot_len must be multiples of ERASE_SIZE and of 32",
            ));
        }
        if layout.capacity() < SLOT_HEADER_LEN {
            return Err(StoreError::Layout("slot_len must be at least 64 bytes"));
        }
        let end = layout
            .slot_len
            .checked_mul(2)
            .and_then(|two| layout.base.checked_add(two));
        if end.is_none_or(|end| end as usize > flash.capacity()) {
            return Err(StoreError::Layout("the two slots exceed the flash"));
        }
        Ok(PolicyStore {
            flash,
            layout,
            erase_size,
            pending: None,
        })
    }

    /// The layout the store was made with.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// The flash driver (to read other regions; writing the slots behind the store's back
    /// voids its guarantees).
    pub fn flash(&self) -> &F {
        &self.flash
    }

    /// The flash driver back.
    pub fn into_inner(self) -> F {
        self.flash
    }

    /// The header of `slot`, if it reads back whole and its length fits the slot.
    pub fn header(&mut self, slot: Slot) -> Result<Option<SlotHeader>, StoreError<F::Error>> {
        let mut b = [0u8; SLOT_HEADER_LEN];
        self.flash
            .read(self.layout.slot_offset(slot), &mut b)
            .map_err(StoreError::Flash)?;
        let fits = |h: &SlotHeader| {
            (MIN_BLOB_LEN..=self.layout.capacity()).contains(&(h.blob_len as usize))
        };
        Ok(SlotHeader::from_bytes(&b).filter(fits))
    }

    /// The slots with a whole header, newest first (not yet checked further).
    fn candidates(&mut self) -> Result<Candidates, StoreError<F::Error>> {
        let a = self.header(Slot::A)?.map(|h| (Slot::A, h));
        let b = self.header(Slot::B)?.map(|h| (Slot::B, h));
        Ok(match (a, b) {
            (Some(x), Some(y)) if is_newer(y.1.sequence, x.1.sequence) => [b, a],
            (None, Some(_)) => [b, None],
            _ => [a, b],
        })
    }

    fn info(&self, slot: Slot, h: SlotHeader) -> SlotInfo {
        SlotInfo {
            slot,
            sequence: h.sequence,
            blob_offset: self.layout.blob_offset(slot),
            blob_len: h.blob_len,
            blob_crc: h.blob_crc,
        }
    }

    /// The active slot, checked where it lies (header, and the blob's every check of
    /// `Header::read` and CRC, read 32 bytes at a time): for a firmware that loads the blob
    /// in place from memory-mapped flash. Falls back to the other slot when the newer one
    /// is not valid.
    pub fn active_slot(&mut self) -> Result<SlotInfo, StoreError<F::Error>> {
        for (slot, h) in self.candidates()?.into_iter().flatten() {
            let at = self.layout.blob_offset(slot);
            match slot::verify(&mut self.flash, at, h.blob_len as usize) {
                Ok(crc) if crc == h.blob_crc => return Ok(self.info(slot, h)),
                Ok(_) | Err(StoreError::Blob(_)) => {}
                Err(e) => return Err(e),
            }
        }
        Err(StoreError::NoValidPolicy)
    }

    /// The active blob, copied into `buf` and checked there by
    /// [`Header::read`](crate::blob::Header::read) (and against its slot header's CRC):
    /// what [`Controller::load`](crate::Controller::load) takes. Falls back to the other
    /// slot when the newer one is not valid. `buf` needs the blob's length, at most
    /// [`Layout::capacity`]; a newer blob that does not fit is
    /// [`StoreError::BufferTooSmall`], never a silent fall-back.
    pub fn active<'b>(&mut self, buf: &'b mut [u8]) -> Result<&'b [u8], StoreError<F::Error>> {
        let mut found = None;
        for (slot, h) in self.candidates()?.into_iter().flatten() {
            let len = h.blob_len as usize;
            let got = buf.len();
            let copy = buf
                .get_mut(..len)
                .ok_or(StoreError::BufferTooSmall { needed: len, got })?;
            self.read_into(self.layout.blob_offset(slot), copy)?;
            if Header::read(copy).is_ok() && slot::blob_crc(copy) == h.blob_crc {
                found = Some(len);
                break;
            }
        }
        found
            .and_then(|len| buf.get(..len))
            .ok_or(StoreError::NoValidPolicy)
    }

    /// Read `dst.len()` bytes at the 32-aligned `offset`: the whole units straight into
    /// `dst`, the last partial one through a unit buffer (reads stay aligned).
    fn read_into(&mut self, offset: u32, dst: &mut [u8]) -> Result<(), StoreError<F::Error>> {
        let bulk = dst.len() & !UNIT_MASK;
        let (head, tail) = dst.split_at_mut_checked(bulk).unwrap_or((&mut [], &mut []));
        if !head.is_empty() {
            self.flash.read(offset, head).map_err(StoreError::Flash)?;
        }
        if !tail.is_empty() {
            let mut unit = [0xFFu8; SLOT_HEADER_LEN];
            let at = u32::try_from(bulk)
                .ok()
                .and_then(|b| offset.checked_add(b))
                .ok_or(StoreError::Layout("blob beyond the flash"))?;
            self.flash.read(at, &mut unit).map_err(StoreError::Flash)?;
            for (d, s) in tail.iter_mut().zip(unit) {
                *d = s;
            }
        }
        Ok(())
    }
}
