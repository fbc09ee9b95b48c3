//! Writing a new policy into the idle slot: erase, blob, check, header last.
use embedded_storage::nor_flash::NorFlash;

use super::slot::{self, SlotHeader, MIN_BLOB_LEN, SLOT_HEADER_LEN, UNIT_MASK};
use super::{Pending, PolicyStore, Slot, SlotInfo, StoreError};
use crate::blob::Header;
use crate::error::Error;

/// How far an update has come: what [`PolicyStore::progress`] says (the serial protocol's
/// next expected offset).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Progress {
    /// The slot being written.
    pub slot: Slot,
    /// Bytes appended so far: the offset the next chunk starts at.
    pub written: usize,
    /// The length announced.
    pub len: usize,
    /// The CRC announced.
    pub crc: u32,
}

/// `base + by`, or the layout error (the layout's checks keep every slot offset in range).
fn offset<E>(base: u32, by: usize) -> Result<u32, StoreError<E>> {
    u32::try_from(by)
        .ok()
        .and_then(|b| base.checked_add(b))
        .ok_or(StoreError::Layout("offset beyond the flash"))
}

/// Append `bytes` to `p`, writing each whole 32-byte unit to the blob at `blob_at`.
fn append_units<F: NorFlash>(
    flash: &mut F,
    p: &mut Pending,
    blob_at: u32,
    mut rest: &[u8],
) -> Result<usize, StoreError<F::Error>> {
    if p.fill > 0 {
        let free = p.unit.get_mut(p.fill..).unwrap_or(&mut []);
        let take = free.len().min(rest.len());
        let (now, later) = rest.split_at_checked(take).unwrap_or((rest, &[]));
        for (d, s) in free.iter_mut().zip(now) {
            *d = *s;
        }
        p.fill = p.fill.saturating_add(take);
        p.written = p.written.saturating_add(take);
        rest = later;
        if p.fill == SLOT_HEADER_LEN {
            let at = offset(blob_at, p.written.saturating_sub(SLOT_HEADER_LEN))?;
            flash.write(at, &p.unit).map_err(StoreError::Flash)?;
            p.unit = [0xFF; SLOT_HEADER_LEN];
            p.fill = 0;
        }
    }
    if p.fill == 0 {
        let (whole, tail) = rest
            .split_at_checked(rest.len() & !UNIT_MASK)
            .unwrap_or((&[], rest));
        if !whole.is_empty() {
            flash
                .write(offset(blob_at, p.written)?, whole)
                .map_err(StoreError::Flash)?;
            p.written = p.written.saturating_add(whole.len());
        }
        for (d, s) in p.unit.iter_mut().zip(tail) {
            *d = *s;
        }
        p.fill = tail.len();
        p.written = p.written.saturating_add(tail.len());
    }
    Ok(p.written)
}

impl<F: NorFlash> PolicyStore<F> {
    /// Store `blob` as the new active policy: checks it ([`Header::read`]), then
    /// [`begin`](Self::begin), [`append`](Self::append) and [`commit`](Self::commit). A
    /// blob that is invalid or larger than a slot is refused before anything is erased.
    /// On `Err` the policy that was active still is (and stays so after a power cut at any
    /// point).
    ///
    /// ```
    /// use bas_embedded::store::{sim::SimFlash, Layout, PolicyStore, Slot, StoreError};
    /// use bas_embedded::Error;
    /// let mut flash = SimFlash::<4096>::new();
    /// let mut store = PolicyStore::new(&mut flash, Layout::new(0, 2048))?;
    /// assert_eq!(store.update(b"not a blob at all"), Err(StoreError::Blob(Error::BadMagic)));
    /// assert_eq!(store.flash().stats().erases, 0);
    /// # Ok::<(), StoreError<bas_embedded::store::sim::SimError>>(())
    /// ```
    pub fn update(&mut self, blob: &[u8]) -> Result<SlotInfo, StoreError<F::Error>> {
        self.pending = None;
        let capacity = self.layout.capacity();
        if blob.len() > capacity {
            return Err(StoreError::TooLarge {
                len: blob.len(),
                capacity,
            });
        }
        Header::read(blob)?;
        self.begin(blob.len(), slot::blob_crc(blob))?;
        self.append(blob)?;
        self.commit()
    }

    /// Begin an update of `len` bytes whose blob CRC (its last four bytes) is `crc`: erases
    /// the idle slot, the sector of its header first. Returns the slot being written. An
    /// update already in progress is dropped (its slot stays without a header).
    pub fn begin(&mut self, len: usize, crc: u32) -> Result<Slot, StoreError<F::Error>> {
        self.pending = None;
        let capacity = self.layout.capacity();
        if len > capacity {
            return Err(StoreError::TooLarge { len, capacity });
        }
        if len < MIN_BLOB_LEN {
            return Err(StoreError::Blob(Error::Truncated {
                needed: MIN_BLOB_LEN,
                got: len,
            }));
        }
        let (slot, sequence) = match self.active_slot() {
            Ok(active) => (active.slot.other(), active.sequence.wrapping_add(1)),
            Err(StoreError::NoValidPolicy) => (Slot::A, 1),
            Err(e) => return Err(e),
        };
        // Header and padded blob, in whole sectors (within the slot: len ≤ capacity).
        let span = SLOT_HEADER_LEN
            .saturating_add(len.saturating_add(UNIT_MASK) & !UNIT_MASK)
            .checked_next_multiple_of(self.erase_size as usize)
            .ok_or(StoreError::Layout("slot beyond the flash"))?;
        let start = self.layout.slot_offset(slot);
        let first = start.saturating_add(self.erase_size);
        let end = offset(start, span)?;
        self.flash.erase(start, first).map_err(StoreError::Flash)?;
        if end > first {
            self.flash.erase(first, end).map_err(StoreError::Flash)?;
        }
        self.pending = Some(Pending {
            slot,
            sequence,
            len,
            crc,
            written: 0,
            unit: [0xFF; SLOT_HEADER_LEN],
            fill: 0,
        });
        Ok(slot)
    }

    /// The update in progress, if any: how many bytes it has.
    pub fn progress(&self) -> Option<Progress> {
        self.pending.as_ref().map(|p| Progress {
            slot: p.slot,
            written: p.written,
            len: p.len,
            crc: p.crc,
        })
    }

    /// Drop the update in progress (its slot stays without a header: not a candidate).
    pub fn abort(&mut self) {
        self.pending = None;
    }

    /// Append the next `bytes` of the blob to the update in progress; returns the bytes
    /// appended so far. Whole 32-byte units go to flash at once, the rest waits for the
    /// next chunk (or [`commit`](Self::commit)), so chunks may have any length. More bytes
    /// than announced are [`StoreError::Overrun`] (nothing appended, the update goes on); a
    /// flash error ends the update.
    pub fn append(&mut self, bytes: &[u8]) -> Result<usize, StoreError<F::Error>> {
        let p = self.pending.as_mut().ok_or(StoreError::NotStarted)?;
        if bytes.len() > p.len.saturating_sub(p.written) {
            return Err(StoreError::Overrun { len: p.len });
        }
        let blob_at = self.layout.blob_offset(p.slot);
        let written = append_units(&mut self.flash, p, blob_at, bytes);
        if written.is_err() {
            self.pending = None;
        }
        written
    }

    /// Finish the update in progress: write its last partial unit, read the whole blob back
    /// from flash and check it (every check of `Header::read`, and the CRC announced), and
    /// only then write the slot header — the write that makes the new slot active. On
    /// `Err` the slot stays without a header and the old policy active; the update is over
    /// (except [`StoreError::Incomplete`]: append the rest and commit again).
    pub fn commit(&mut self) -> Result<SlotInfo, StoreError<F::Error>> {
        let p = self.pending.take().ok_or(StoreError::NotStarted)?;
        if p.written != p.len {
            self.pending = Some(p);
            return Err(StoreError::Incomplete {
                written: p.written,
                len: p.len,
            });
        }
        let blob_at = self.layout.blob_offset(p.slot);
        if p.fill > 0 {
            let at = offset(blob_at, p.written.saturating_sub(p.fill))?;
            self.flash.write(at, &p.unit).map_err(StoreError::Flash)?;
        }
        let found = slot::verify(&mut self.flash, blob_at, p.len)?;
        if found != p.crc {
            return Err(StoreError::Mismatch {
                expected: p.crc,
                found,
            });
        }
        let header = SlotHeader {
            sequence: p.sequence,
            blob_len: u32::try_from(p.len).map_err(|_| StoreError::Layout("blob over 4 GiB"))?,
            blob_crc: p.crc,
        };
        self.flash
            .write(self.layout.slot_offset(p.slot), &header.to_bytes())
            .map_err(StoreError::Flash)?;
        if self.header(p.slot)? != Some(header) {
            return Err(StoreError::WriteVerify);
        }
        Ok(self.info(p.slot, header))
    }
}
