//! A simulated NOR flash for host tests of the store (feature `host`): erase sets bytes to
//! 0xFF, a write only clears bits and only into erased words, alignment and bounds are
//! checked as `embedded-storage` says, and it can lose power after any number of bytes
//! written or erased, and flip bits.
//!
//! `N` bytes of flash; `R`, `W`, `E`: its `READ_SIZE`, `WRITE_SIZE`, `ERASE_SIZE`.
use embedded_storage::nor_flash::{
    check_erase, check_read, check_write, ErrorType, NorFlash, NorFlashError, NorFlashErrorKind,
    ReadNorFlash,
};

/// Why the simulated flash refused an operation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimError {
    /// Offset or length not a multiple of the operation's size.
    NotAligned,
    /// Beyond the flash.
    OutOfBounds,
    /// Power was lost (see [`SimFlash::cut_after_written`]); every operation fails until
    /// [`SimFlash::power_on`].
    PowerLost,
    /// A write into a word that is not erased (NOR cannot set bits, and
    /// `embedded-storage` forbids writing a word twice).
    NotErased,
}

impl NorFlashError for SimError {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            SimError::NotAligned => NorFlashErrorKind::NotAligned,
            SimError::OutOfBounds => NorFlashErrorKind::OutOfBounds,
            SimError::PowerLost | SimError::NotErased => NorFlashErrorKind::Other,
        }
    }
}

fn refused(kind: NorFlashErrorKind) -> SimError {
    match kind {
        NorFlashErrorKind::NotAligned => SimError::NotAligned,
        _ => SimError::OutOfBounds,
    }
}

/// What the flash has done since it was made: for tests that cut power at every offset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Calls of `write`.
    pub writes: usize,
    /// Bytes programmed.
    pub bytes_written: usize,
    /// Calls of `erase`.
    pub erases: usize,
    /// Bytes erased.
    pub bytes_erased: usize,
}

/// A NOR flash in RAM that can lose power mid-operation (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct SimFlash<const N: usize, const R: usize = 1, const W: usize = 4, const E: usize = 1024> {
    mem: [u8; N],
    write_budget: Option<usize>,
    erase_budget: Option<usize>,
    erase_descending: bool,
    dead: bool,
    stats: Stats,
}

impl<const N: usize, const R: usize, const W: usize, const E: usize> Default
    for SimFlash<N, R, W, E>
{
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize, const R: usize, const W: usize, const E: usize> SimFlash<N, R, W, E> {
    /// An erased flash (every byte 0xFF) with power on.
    pub const fn new() -> Self {
        SimFlash {
            mem: [0xFF; N],
            write_budget: None,
            erase_budget: None,
            erase_descending: false,
            dead: false,
            stats: Stats {
                writes: 0,
                bytes_written: 0,
                erases: 0,
                bytes_erased: 0,
            },
        }
    }

    /// Lose power after `n` more bytes are programmed: the next byte is left half
    /// programmed (only the zero bits of its low nibble applied) and the write fails.
    pub fn cut_after_written(&mut self, n: usize) {
        self.write_budget = Some(n);
    }

    /// Lose power after `n` more bytes are erased: an erase stops part-way through a
    /// sector (the bytes erased so far are 0xFF, the rest as they were) and fails.
    pub fn cut_after_erased(&mut self, n: usize) {
        self.erase_budget = Some(n);
    }

    /// Erase from the end of the range to its start (a flash may erase its sectors in any
    /// order; the store must not depend on it).
    pub fn erase_descending(&mut self, descending: bool) {
        self.erase_descending = descending;
    }

    /// Power back on (a reboot): operations work again, no cut is pending.
    pub fn power_on(&mut self) {
        self.dead = false;
        self.write_budget = None;
        self.erase_budget = None;
    }

    /// Whether power was lost.
    pub fn is_dead(&self) -> bool {
        self.dead
    }

    /// Flip bit `bit` (0-7) of the byte at `offset`: a retention error or a stray write.
    pub fn flip(&mut self, offset: usize, bit: u8) {
        if let Some(b) = self.mem.get_mut(offset) {
            *b ^= 1u8.wrapping_shl(u32::from(bit));
        }
    }

    /// The flash's contents (what memory-mapped flash would show).
    pub fn contents(&self) -> &[u8] {
        &self.mem
    }

    /// The flash's contents, to change behind the driver's back (tests only).
    pub fn contents_mut(&mut self) -> &mut [u8] {
        &mut self.mem
    }

    /// What the flash has done so far.
    pub fn stats(&self) -> Stats {
        self.stats
    }

    fn alive(&self) -> Result<(), SimError> {
        if self.dead {
            Err(SimError::PowerLost)
        } else {
            Ok(())
        }
    }
}

impl<const N: usize, const R: usize, const W: usize, const E: usize> ErrorType
    for SimFlash<N, R, W, E>
{
    type Error = SimError;
}

impl<const N: usize, const R: usize, const W: usize, const E: usize> ReadNorFlash
    for SimFlash<N, R, W, E>
{
    const READ_SIZE: usize = R;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), SimError> {
        self.alive()?;
        check_read(self, offset, bytes.len()).map_err(refused)?;
        let at = offset as usize;
        let src = self
            .mem
            .get(at..at.saturating_add(bytes.len()))
            .ok_or(SimError::OutOfBounds)?;
        bytes.copy_from_slice(src);
        Ok(())
    }

    fn capacity(&self) -> usize {
        N
    }
}

impl<const N: usize, const R: usize, const W: usize, const E: usize> NorFlash
    for SimFlash<N, R, W, E>
{
    const WRITE_SIZE: usize = W;
    const ERASE_SIZE: usize = E;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), SimError> {
        self.alive()?;
        check_erase(self, from, to).map_err(refused)?;
        self.stats.erases = self.stats.erases.saturating_add(1);
        let range = self
            .mem
            .get_mut(from as usize..to as usize)
            .ok_or(SimError::OutOfBounds)?;
        let mut step = |b: &mut u8| match self.erase_budget {
            Some(0) => Err(()),
            budget => {
                *b = 0xFF;
                self.erase_budget = budget.map(|n| n.saturating_sub(1));
                self.stats.bytes_erased = self.stats.bytes_erased.saturating_add(1);
                Ok(())
            }
        };
        let done = if self.erase_descending {
            range.iter_mut().rev().try_for_each(&mut step)
        } else {
            range.iter_mut().try_for_each(&mut step)
        };
        if done.is_err() {
            self.dead = true;
            return Err(SimError::PowerLost);
        }
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), SimError> {
        self.alive()?;
        check_write(self, offset, bytes.len()).map_err(refused)?;
        let at = offset as usize;
        let cells = self
            .mem
            .get_mut(at..at.saturating_add(bytes.len()))
            .ok_or(SimError::OutOfBounds)?;
        if cells
            .chunks(W.max(1))
            .any(|word| word.iter().any(|&b| b != 0xFF))
        {
            return Err(SimError::NotErased);
        }
        self.stats.writes = self.stats.writes.saturating_add(1);
        for (cell, &b) in cells.iter_mut().zip(bytes) {
            if self.write_budget == Some(0) {
                *cell &= b | 0xF0;
                self.dead = true;
                return Err(SimError::PowerLost);
            }
            *cell &= b;
            self.write_budget = self.write_budget.map(|n| n.saturating_sub(1));
            self.stats.bytes_written = self.stats.bytes_written.saturating_add(1);
        }
        Ok(())
    }
}
