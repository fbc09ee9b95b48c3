//! The A/B policy store on a simulated NOR flash: a power cut at every byte written and
//! every byte erased during an update, flipped bits, sequence numbers, refusals.
// Tests may panic and index: that is how they fail.
#![allow(clippy::restriction)] // the library's restriction lints (no unwrap, no indexing...)

mod common;
use bas_embedded::num::input_from_f32;
use bas_embedded::store::sim::{SimError, SimFlash};
use bas_embedded::store::{Layout, PolicyStore, Slot, SlotHeader, StoreError, SLOT_HEADER_LEN};
use bas_embedded::{AnyController, AnyPolicy, Dimension, Error};

/// A thesis-kernel RBF policy with two state variables, one 8-bit action dimension and
/// `centres` per axis, exported as a blob (as `blob_refusals.rs` makes them).
fn blob(centres: &[usize], seed: usize) -> Vec<u8> {
    let p = common::two_state_policy(Dimension::even(-1.0, 1.0, 256), centres, seed);
    let mut buf = vec![0u8; 8192];
    let len = AnyPolicy::quantise(&p).unwrap().to_blob(&mut buf).unwrap();
    buf.truncate(len);
    buf
}

/// What was in the idle slot, the running policy, the update (337 bytes).
fn stale() -> Vec<u8> {
    blob(&[2, 2], 3)
}
fn old() -> Vec<u8> {
    blob(&[5, 6], 0)
}
fn new() -> Vec<u8> {
    blob(&[7, 8], 1)
}

/// Byte-wide writes, 256-byte sectors (an SPI NOR), 2 KiB slots.
type Fine = SimFlash<4096, 1, 1, 256>;
/// 8-byte writes, 4-byte reads, 1 KiB sectors (an STM32L4-like), 2 KiB slots.
type Word = SimFlash<4096, 4, 8, 1024>;
/// 32-byte writes and reads, 2 KiB sectors (an STM32H7-like flash word), one sector a slot.
type Wide = SimFlash<4096, 32, 32, 2048>;
const SLOT: u32 = 2048;
const LAYOUT: Layout = Layout::new(0, SLOT);

type Sim<const R: usize, const W: usize, const E: usize> = SimFlash<4096, R, W, E>;

fn store<const R: usize, const W: usize, const E: usize>(
    f: &mut Sim<R, W, E>,
) -> PolicyStore<&mut Sim<R, W, E>> {
    PolicyStore::new(f, LAYOUT).unwrap()
}

/// Power back on and start up: the active blob, checked both ways (copied into a buffer,
/// and in place where memory-mapped flash would show it), which must agree.
fn boot<const R: usize, const W: usize, const E: usize>(
    f: &mut Sim<R, W, E>,
) -> Result<Vec<u8>, StoreError<SimError>> {
    f.power_on();
    let mut s = store(f);
    let mut buf = vec![0u8; LAYOUT.capacity()];
    let copied = s.active(&mut buf).map(<[u8]>::to_vec);
    let in_place = s.active_slot().map(|i| {
        let at = i.blob_offset as usize;
        s.flash().contents()[at..at + i.blob_len as usize].to_vec()
    });
    assert_eq!(copied, in_place, "active and active_slot disagree");
    copied
}

/// A flash whose slot A holds `old` (sequence 3) and slot B `stale` (2), or nothing.
fn with_old<const R: usize, const W: usize, const E: usize>(stale_in_b: bool) -> Sim<R, W, E> {
    let mut f = Sim::<R, W, E>::new();
    let mut s = store(&mut f);
    if stale_in_b {
        assert_eq!(s.update(&stale()).unwrap().slot, Slot::A);
        assert_eq!(s.update(&stale()).unwrap().slot, Slot::B);
    }
    let put = s.update(&old()).unwrap();
    assert_eq!(put.slot, Slot::A);
    f
}

fn power_cut_at_every_write_offset<const R: usize, const W: usize, const E: usize>() {
    let (old, new) = (old(), new());
    for stale_in_b in [false, true] {
        let base = with_old::<R, W, E>(stale_in_b);
        let mut done = base.clone();
        let before = done.stats();
        assert_eq!(store(&mut done).update(&new).unwrap().slot, Slot::B);
        let total = done.stats().bytes_written - before.bytes_written;
        assert!(total >= new.len() + SLOT_HEADER_LEN);
        let mut became_new = 0;
        for n in 0..total {
            let mut f = base.clone();
            f.cut_after_written(n);
            let r = store(&mut f).update(&new);
            assert_eq!(r, Err(StoreError::Flash(SimError::PowerLost)), "cut at {n}");
            let booted = boot(&mut f).unwrap_or_else(|e| panic!("cut at {n}: {e}"));
            if booted == new {
                became_new += 1;
                // Only the header's last bytes can be torn and still read back whole.
                assert!(
                    n >= total - SLOT_HEADER_LEN,
                    "new before its header, cut at {n}"
                );
            } else {
                assert_eq!(
                    booted, old,
                    "cut at byte {n} of {total}: neither old nor new"
                );
            }
        }
        // Every byte of the blob and the header's first bytes: the old policy.
        assert!(became_new <= 4, "{became_new}");
        assert_eq!(boot(&mut done).unwrap(), new);
    }
}

#[test]
fn power_cut_at_every_write_offset_boots_the_old_or_the_new_policy() {
    power_cut_at_every_write_offset::<1, 1, 256>();
    power_cut_at_every_write_offset::<4, 8, 1024>();
    power_cut_at_every_write_offset::<32, 32, 2048>();
}

fn power_cut_at_every_erase_offset<const R: usize, const W: usize, const E: usize>() {
    let (old, new) = (old(), new());
    for descending in [false, true] {
        let mut base = with_old::<R, W, E>(true);
        base.erase_descending(descending);
        let mut done = base.clone();
        let before = done.stats();
        store(&mut done).update(&new).unwrap();
        let total = done.stats().bytes_erased - before.bytes_erased;
        assert!(total >= E, "{total}");
        for n in 0..total {
            let mut f = base.clone();
            f.cut_after_erased(n);
            let r = store(&mut f).update(&new);
            assert_eq!(r, Err(StoreError::Flash(SimError::PowerLost)), "cut at {n}");
            assert_eq!(boot(&mut f).unwrap(), old, "erase cut at {n} of {total}");
            // And the update, tried again after the restart, goes through.
            if n % 97 == 0 {
                store(&mut f).update(&new).unwrap();
                assert_eq!(boot(&mut f).unwrap(), new);
            }
        }
    }
}

#[test]
fn power_cut_at_every_erase_offset_boots_the_old_policy() {
    power_cut_at_every_erase_offset::<1, 1, 256>();
    power_cut_at_every_erase_offset::<4, 8, 1024>();
    power_cut_at_every_erase_offset::<32, 32, 2048>();
}

#[test]
fn power_cut_then_the_update_again_succeeds_from_the_same_state() {
    let base = with_old::<1, 1, 256>(true);
    for n in [0, 1, 100, 250, 333, 360] {
        let mut f = base.clone();
        f.cut_after_written(n);
        assert!(store(&mut f).update(&new()).is_err());
        f.power_on();
        let put = store(&mut f).update(&new()).unwrap();
        // The torn slot is the idle one again, and the sequence goes on from the old one.
        assert_eq!((put.slot, put.sequence), (Slot::B, 4));
        assert_eq!(boot(&mut f).unwrap(), new());
    }
}

#[test]
fn power_cut_during_the_first_update_of_an_empty_store_is_no_valid_policy() {
    let mut done = Fine::new();
    store(&mut done).update(&old()).unwrap();
    let total = done.stats().bytes_written;
    for n in (0..total).step_by(7) {
        let mut f = Fine::new();
        f.cut_after_written(n);
        assert!(store(&mut f).update(&old()).is_err());
        // Nothing to fall back on: said so, not a panic and not a half policy.
        assert_eq!(boot(&mut f), Err(StoreError::NoValidPolicy), "cut at {n}");
    }
}

#[test]
fn a_flipped_bit_in_any_byte_of_the_active_slot_falls_back_to_the_other() {
    let mut base = with_old::<4, 8, 1024>(false);
    store(&mut base).update(&new()).unwrap();
    assert_eq!(boot(&mut base).unwrap(), new());
    let b = LAYOUT.slot_offset(Slot::B) as usize;
    for byte in 0..SLOT_HEADER_LEN + new().len() {
        for bit in 0..8 {
            let mut f = base.clone();
            f.flip(b + byte, bit);
            assert_eq!(boot(&mut f).unwrap(), old(), "byte {byte} bit {bit}");
        }
    }
    // Past the blob (its padding, the rest of the slot) nothing is read: still the new one.
    for byte in SLOT_HEADER_LEN + new().len()..SLOT as usize {
        let mut f = base.clone();
        f.flip(b + byte, (byte % 8) as u8);
        assert_eq!(boot(&mut f).unwrap(), new(), "byte {byte}");
    }
    // A flip in the inactive slot changes nothing either.
    for byte in (0..SLOT_HEADER_LEN + old().len()).step_by(3) {
        let mut f = base.clone();
        f.flip(byte, 5);
        assert_eq!(boot(&mut f).unwrap(), new(), "byte {byte} of slot A");
    }
}

#[test]
fn flipped_bits_in_both_slots_are_no_valid_policy_and_the_next_update_fixes_it() {
    let mut f = with_old::<1, 1, 256>(false);
    store(&mut f).update(&new()).unwrap();
    f.flip(40, 0); // slot A's blob
    f.flip(SLOT as usize + 3, 7); // slot B's header
    assert_eq!(boot(&mut f), Err(StoreError::NoValidPolicy));
    let put = store(&mut f).update(&old()).unwrap();
    assert_eq!((put.slot, put.sequence), (Slot::A, 1));
    assert_eq!(boot(&mut f).unwrap(), old());
}

#[test]
fn after_a_fall_back_the_next_update_overwrites_the_corrupted_slot() {
    let mut f = with_old::<1, 1, 256>(false);
    store(&mut f).update(&new()).unwrap(); // B, sequence 2
    f.flip(SLOT as usize + 100, 2);
    assert_eq!(boot(&mut f).unwrap(), old());
    // The running policy (A) stays; the update goes where the corrupted one was.
    let put = store(&mut f).update(&stale()).unwrap();
    assert_eq!((put.slot, put.sequence), (Slot::B, 2));
    assert_eq!(boot(&mut f).unwrap(), stale());
}

#[test]
fn sequence_numbers_increase_and_updates_alternate_slots() {
    let mut f = Word::new();
    let blobs = [old(), new(), stale(), old(), new()];
    for (i, b) in blobs.iter().enumerate() {
        let mut s = store(&mut f);
        let put = s.update(b).unwrap();
        let want = if i % 2 == 0 { Slot::A } else { Slot::B };
        assert_eq!((put.slot, put.sequence), (want, i as u32 + 1));
        assert_eq!(s.active_slot().unwrap(), put);
        let h = s.header(want).unwrap().unwrap();
        assert_eq!((h.sequence, h.blob_len as usize), (i as u32 + 1, b.len()));
        // The previous policy is still there, one behind.
        if i > 0 {
            let prev = s.header(want.other()).unwrap().unwrap();
            assert_eq!(prev.sequence, i as u32);
        }
        assert_eq!(boot(&mut f).unwrap(), *b);
    }
}

/// Rewrite `slot`'s header with sequence number `seq` (the same blob).
fn set_sequence(f: &mut Fine, slot: Slot, seq: u32) {
    let at = LAYOUT.slot_offset(slot) as usize;
    let mut h = [0u8; SLOT_HEADER_LEN];
    h.copy_from_slice(&f.contents()[at..at + SLOT_HEADER_LEN]);
    let mut header = SlotHeader::from_bytes(&h).unwrap();
    header.sequence = seq;
    f.contents_mut()[at..at + SLOT_HEADER_LEN].copy_from_slice(&header.to_bytes());
}

#[test]
fn sequence_numbers_wrap_past_u32_max() {
    let mut base = with_old::<1, 1, 256>(false);
    store(&mut base).update(&new()).unwrap();
    let mut f = base.clone();
    set_sequence(&mut f, Slot::A, u32::MAX);
    set_sequence(&mut f, Slot::B, 0);
    assert_eq!(boot(&mut f).unwrap(), new(), "0 comes after u32::MAX");
    let put = store(&mut f).update(&stale()).unwrap();
    assert_eq!((put.slot, put.sequence), (Slot::A, 1));

    let mut f = base.clone();
    set_sequence(&mut f, Slot::A, 0);
    set_sequence(&mut f, Slot::B, u32::MAX);
    assert_eq!(boot(&mut f).unwrap(), old());
    let mut f = base.clone();
    set_sequence(&mut f, Slot::A, u32::MAX - 1);
    set_sequence(&mut f, Slot::B, u32::MAX);
    assert_eq!(boot(&mut f).unwrap(), new());
    let put = store(&mut f).update(&stale()).unwrap();
    assert_eq!((put.slot, put.sequence), (Slot::A, 0));
    assert_eq!(boot(&mut f).unwrap(), stale());
}

#[test]
fn a_too_large_blob_is_refused_cleanly_and_the_old_policy_stays() {
    // 384-byte slots hold 352 bytes of blob: the 337-byte one fits, a 373-byte one does not.
    let layout = Layout::new(0, 384);
    let mut f = SimFlash::<1024, 1, 1, 128>::new();
    let mut s = PolicyStore::new(&mut f, layout).unwrap();
    s.update(&old()).unwrap();
    s.update(&new()).unwrap();
    let big = blob(&[8, 8], 0);
    assert_eq!(big.len(), 373);
    let erases = s.flash().stats().erases;
    assert_eq!(
        s.update(&big),
        Err(StoreError::TooLarge {
            len: 373,
            capacity: 352
        })
    );
    assert_eq!(
        s.begin(big.len(), 0),
        Err(StoreError::TooLarge {
            len: 373,
            capacity: 352
        })
    );
    assert_eq!(s.flash().stats().erases, erases, "nothing erased");
    let mut buf = [0u8; 352];
    assert_eq!(s.active(&mut buf).unwrap(), &new()[..]);
    // A buffer too small for the active blob is said, not a fall-back to the older one.
    assert_eq!(
        s.active(&mut buf[..300]),
        Err(StoreError::BufferTooSmall {
            needed: 337,
            got: 300
        })
    );
}

#[test]
fn an_invalid_blob_is_refused_before_anything_is_erased() {
    let mut f = with_old::<1, 1, 256>(false);
    let erases = f.stats().erases;
    let mut s = store(&mut f);
    let mut bad = new();
    bad[50] ^= 1;
    assert!(matches!(
        s.update(&bad),
        Err(StoreError::Blob(Error::BadChecksum { .. }))
    ));
    assert_eq!(
        s.update(b"BASC"),
        Err(StoreError::Blob(Error::Truncated { needed: 16, got: 4 }))
    );
    assert_eq!(s.flash().stats().erases, erases);
    assert_eq!(boot(&mut f).unwrap(), old());
}

#[test]
fn a_streamed_update_commits_only_the_blob_announced() {
    let new = new();
    let crc = u32::from_le_bytes(new[new.len() - 4..].try_into().unwrap());
    let base = with_old::<1, 1, 256>(true);

    // The right bytes, another CRC announced: refused, the old policy stays.
    let mut f = base.clone();
    let mut s = store(&mut f);
    s.begin(new.len(), crc ^ 1).unwrap();
    s.append(&new).unwrap();
    assert_eq!(
        s.commit(),
        Err(StoreError::Mismatch {
            expected: crc ^ 1,
            found: crc
        })
    );
    assert_eq!(s.commit(), Err(StoreError::NotStarted));
    assert_eq!(boot(&mut f).unwrap(), old());

    // A corrupted byte on the way: the blob's own CRC refuses it.
    let mut f = base.clone();
    let mut s = store(&mut f);
    s.begin(new.len(), crc).unwrap();
    let mut bad = new.clone();
    bad[200] ^= 0x10;
    s.append(&bad).unwrap();
    assert!(matches!(
        s.commit(),
        Err(StoreError::Blob(Error::BadChecksum { .. }))
    ));
    assert_eq!(boot(&mut f).unwrap(), old());

    // Too few bytes, then too many, then the rest.
    let mut f = base.clone();
    let mut s = store(&mut f);
    assert_eq!(s.append(&new), Err(StoreError::NotStarted));
    s.begin(new.len(), crc).unwrap();
    s.append(&new[..100]).unwrap();
    assert_eq!(
        s.commit(),
        Err(StoreError::Incomplete {
            written: 100,
            len: new.len()
        })
    );
    assert_eq!(
        s.append(&new[..new.len() - 99]),
        Err(StoreError::Overrun { len: new.len() })
    );
    assert_eq!(s.progress().unwrap().written, 100);
    assert_eq!(s.append(&new[100..]).unwrap(), new.len());
    assert_eq!(s.commit().unwrap().slot, Slot::B);
    assert_eq!(boot(&mut f).unwrap(), new);

    // An aborted update leaves the old policy.
    let mut f = base.clone();
    let mut s = store(&mut f);
    s.begin(new.len(), crc).unwrap();
    s.append(&new[..200]).unwrap();
    s.abort();
    assert_eq!(s.commit(), Err(StoreError::NotStarted));
    assert_eq!(boot(&mut f).unwrap(), old());
}

#[test]
fn chunks_of_any_size_write_the_same_slot() {
    let new = new();
    let crc = u32::from_le_bytes(new[new.len() - 4..].try_into().unwrap());
    let base = with_old::<4, 8, 1024>(false);
    let mut reference = base.clone();
    store(&mut reference).update(&new).unwrap();
    for size in (1..=70).chain([127, 128, 336, 337]) {
        let mut f = base.clone();
        let mut s = store(&mut f);
        s.begin(new.len(), crc).unwrap();
        for c in new.chunks(size) {
            s.append(c).unwrap();
        }
        s.commit().unwrap();
        assert_eq!(f.contents(), reference.contents(), "chunks of {size}");
    }
}

#[test]
fn the_active_blob_loads_into_a_controller_and_decides_as_the_original() {
    let mut f = Wide::new();
    let mut s = PolicyStore::new(&mut f, LAYOUT).unwrap();
    s.update(&new()).unwrap();
    let mut buf = [0u8; 2016];
    let active = s.active(&mut buf).unwrap();
    let (mut from_flash, mut original) = (AnyController::new(), AnyController::new());
    from_flash.load(active).unwrap();
    let blob = new();
    original.load(&blob).unwrap();
    for x in [-3.0f32, -0.4, 0.0, 0.2, 1.7] {
        let state = [input_from_f32(x), input_from_f32(-x / 2.0)];
        assert_eq!(from_flash.decide(&state), original.decide(&state));
    }
}

#[test]
fn an_empty_store_has_no_valid_policy() {
    let mut f = Fine::new();
    assert_eq!(boot(&mut f), Err(StoreError::NoValidPolicy));
    let mut s = store(&mut f);
    assert_eq!(s.header(Slot::A), Ok(None));
    assert_eq!(s.active_slot(), Err(StoreError::NoValidPolicy));
}

#[test]
fn a_layout_that_does_not_fit_the_flash_is_refused() {
    let layout = |f: &mut Fine, base, len| PolicyStore::new(f, Layout::new(base, len)).err();
    let mut f = Fine::new();
    assert!(
        matches!(layout(&mut f, 128, 1024), Some(StoreError::Layout(_))),
        "unaligned base"
    );
    assert!(
        matches!(layout(&mut f, 0, 1000), Some(StoreError::Layout(_))),
        "part of a sector"
    );
    assert!(
        matches!(layout(&mut f, 1024, 2048), Some(StoreError::Layout(_))),
        "past the end"
    );
    assert!(
        matches!(layout(&mut f, 0, 0), Some(StoreError::Layout(_))),
        "empty slots"
    );
    assert!(layout(&mut f, 1024, 1536).is_none());
    // 64-byte writes do not divide the 32-byte unit.
    let mut w = SimFlash::<4096, 1, 64, 256>::new();
    assert!(matches!(
        PolicyStore::new(&mut w, LAYOUT).err(),
        Some(StoreError::Layout(_))
    ));
    // Tiny sectors need slots of at least 64 bytes.
    let mut t = SimFlash::<4096, 1, 1, 32>::new();
    assert!(matches!(
        PolicyStore::new(&mut t, Layout::new(0, 32)).err(),
        Some(StoreError::Layout(_))
    ));
    assert!(PolicyStore::new(&mut t, Layout::new(0, 64)).is_ok());
}

#[test]
fn the_simulated_flash_behaves_like_nor() {
    use embedded_storage::nor_flash::{NorFlash, ReadNorFlash};
    let mut f = Word::new();
    assert_eq!(f.write(4, &[0; 8]), Err(SimError::NotAligned));
    assert_eq!(f.write(0, &[0; 4]), Err(SimError::NotAligned));
    assert_eq!(f.erase(0, 512), Err(SimError::NotAligned));
    assert_eq!(f.read(2, &mut [0; 4]), Err(SimError::NotAligned));
    assert_eq!(f.read(4096, &mut [0; 4]), Err(SimError::OutOfBounds));
    f.write(0, &[0x0F, 0xF0, 0, 0xFF, 1, 2, 3, 4]).unwrap();
    assert_eq!(&f.contents()[..4], &[0x0F, 0xF0, 0, 0xFF]);
    // A word is written once; erasing makes it writable again.
    assert_eq!(f.write(0, &[0xFF; 8]), Err(SimError::NotErased));
    f.erase(0, 1024).unwrap();
    assert!(f.contents()[..1024].iter().all(|&b| b == 0xFF));
    f.cut_after_erased(10);
    f.write(8, &[0; 8]).unwrap();
    assert_eq!(f.erase(0, 1024), Err(SimError::PowerLost));
    assert_eq!(f.read(0, &mut [0; 4]), Err(SimError::PowerLost));
    f.power_on();
    assert_eq!(&f.contents()[8..12], &[0xFF, 0xFF, 0, 0], "half erased");
}
