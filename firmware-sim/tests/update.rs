//! A real policy sent over the serial update protocol into a device's A/B store on a
//! simulated flash: through clean, garbled and lossy lines, over a byte stream, and with
//! the power cut at every byte the update writes and erases.
mod common;

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::OnceLock;

use anyhow::Result;
use bas_embedded::num::input_from_f32;
use bas_embedded::store::sim::SimFlash;
use bas_embedded::store::{Layout, PolicyStore, Slot};
use bas_embedded::{AnyController, Kernel};
use firmware_sim::update::{send_policy, Link, SendOptions, SimDevice, StreamLink};

/// 32 KiB of flash, 4-byte writes, 1 KiB sectors; two 8 KiB slots at 8 KiB.
type Flash = SimFlash<32768, 1, 4, 1024>;
const LAYOUT: Layout = Layout::new(8192, 8192);

fn train(kernel: Kernel) -> Vec<u8> {
    common::pendulum_blob(kernel, 300, 1)
}

/// The running policy (thesis kernel, about 220 bytes) and the update (Gaussian, with node
/// tables in its trailer: about 4 KB, 32 chunks), both from `bas-train export`.
fn blobs() -> &'static (Vec<u8>, Vec<u8>) {
    static CELL: OnceLock<(Vec<u8>, Vec<u8>)> = OnceLock::new();
    CELL.get_or_init(|| (train(Kernel::Thesis), train(Kernel::Gaussian)))
}

/// A flash whose slot A runs the old policy.
fn with_old() -> Flash {
    let mut f = Flash::new();
    PolicyStore::new(&mut f, LAYOUT)
        .unwrap()
        .update(&blobs().0)
        .unwrap();
    f
}

fn device(f: &mut Flash) -> SimDevice<&mut Flash> {
    SimDevice::new(PolicyStore::new(f, LAYOUT).unwrap())
}

/// Power on and start up: the active blob.
fn boot(f: &mut Flash) -> Vec<u8> {
    f.power_on();
    let mut store = PolicyStore::new(f, LAYOUT).unwrap();
    let mut buf = vec![0u8; LAYOUT.capacity()];
    store.active(&mut buf).expect("a valid policy").to_vec()
}

#[test]
fn a_real_blob_goes_through_the_protocol_into_the_store() {
    let (old, new) = blobs();
    let mut f = with_old();
    let report = send_policy(&mut device(&mut f), new, SendOptions::default()).unwrap();
    assert_eq!((report.slot, report.sequence), (Some(Slot::B), 2));
    assert_eq!(report.resends, 0);
    assert_eq!(report.frames, 2 + new.len().div_ceil(128));
    let active = boot(&mut f);
    assert_eq!(&active, new);
    // The firmware's controller on the blob from flash decides as on the exported one.
    let (mut from_flash, mut exported) = (AnyController::new(), AnyController::new());
    from_flash.load(&active).unwrap();
    exported.load(new).unwrap();
    for x in [-1.0f32, -0.1, 0.0, 0.3, 2.0] {
        let s = [input_from_f32(x), input_from_f32(0.5 - x)];
        assert_eq!(from_flash.decide(&s), exported.decide(&s));
    }
    // And back to the old one, small chunks: into slot A again, sequence 3.
    let opts = SendOptions {
        chunk: 7,
        retries: 0,
    };
    let report = send_policy(&mut device(&mut f), old, opts).unwrap();
    assert_eq!((report.slot, report.sequence), (Some(Slot::A), 3));
    assert_eq!(&boot(&mut f), old);
}

/// A line that garbles or loses the frames it is told to (by the number of the send).
struct Faulty<L> {
    inner: L,
    sends: usize,
    /// Flip a bit of these requests (the device answers Nack(BadFrame)).
    garble_request: Vec<usize>,
    /// Flip a bit of the reply to these (the sender cannot read it).
    garble_reply: Vec<usize>,
    /// Lose the reply to these (a timeout).
    lose_reply: Vec<usize>,
    /// Restart the device after it carried out these (their reply lost with it).
    restart_after: Vec<usize>,
}

impl<L> Faulty<L> {
    fn new(inner: L) -> Self {
        Faulty {
            inner,
            sends: 0,
            garble_request: vec![],
            garble_reply: vec![],
            lose_reply: vec![],
            restart_after: vec![],
        }
    }
    fn last(&self, faults: &[usize]) -> bool {
        faults.contains(&(self.sends - 1))
    }
}

impl<F: embedded_storage::nor_flash::NorFlash> Link for Faulty<SimDevice<F>> {
    fn send(&mut self, frame: &[u8]) -> Result<()> {
        self.sends += 1;
        let mut frame = frame.to_vec();
        if self.last(&self.garble_request) {
            frame[3] ^= 0x04;
        }
        self.inner.send(&frame)?;
        if self.last(&self.restart_after) {
            self.inner.restart();
        }
        Ok(())
    }

    fn receive(&mut self) -> Result<Option<Vec<u8>>> {
        let reply = self.inner.receive()?;
        if self.last(&self.lose_reply) {
            return Ok(None);
        }
        Ok(reply.map(|mut r| {
            if self.last(&self.garble_reply) {
                r[1] ^= 0x20;
            }
            r
        }))
    }
}

#[test]
fn a_corrupted_frame_is_nacked_and_resent() {
    let new = &blobs().1;
    let mut f = with_old();
    let mut line = Faulty::new(device(&mut f));
    // Begin garbled, chunk 3 garbled and its resend's reply lost, a later reply garbled.
    line.garble_request = vec![0, 4];
    line.lose_reply = vec![5];
    line.garble_reply = vec![13];
    let report = send_policy(&mut line, new, SendOptions::default()).unwrap();
    assert_eq!(report.resends, 4);
    assert_eq!(report.frames, 2 + new.len().div_ceil(128) + 4);
    assert_eq!((report.slot, report.sequence), (Some(Slot::B), 2));
    // Begin was carried out once: two erases (the header's sector first, then the rest).
    let erases_before = with_old().stats().erases;
    assert_eq!(line.inner.store.flash().stats().erases, erases_before + 2);
    drop(line);
    assert_eq!(&boot(&mut f), new);
}

#[test]
fn a_lost_commit_reply_is_answered_again_and_a_restart_confirmed_by_status() {
    let new = &blobs().1;
    let commit = 1 + new.len().div_ceil(128);
    // The reply lost: Commit again, and the device answers Committed from its last reply.
    let mut f = with_old();
    let mut line = Faulty::new(device(&mut f));
    line.lose_reply = vec![commit];
    let report = send_policy(&mut line, new, SendOptions::default()).unwrap();
    assert_eq!(
        (report.slot, report.sequence, report.resends),
        (Some(Slot::B), 2, 1)
    );
    drop(line);
    assert_eq!(&boot(&mut f), new);
    // The device restarted right after committing: Commit again finds nothing begun, and
    // Status shows the blob active.
    let mut f = with_old();
    let mut line = Faulty::new(device(&mut f));
    line.restart_after = vec![commit];
    let report = send_policy(&mut line, new, SendOptions::default()).unwrap();
    assert_eq!((report.slot, report.sequence, report.resends), (None, 2, 1));
    drop(line);
    assert_eq!(&boot(&mut f), new);
}

#[test]
fn a_line_that_garbles_everything_gives_up_with_a_sentence() {
    let mut f = with_old();
    let mut line = Faulty::new(device(&mut f));
    line.garble_request = (0..100).collect();
    let e = send_policy(&mut line, &blobs().1, SendOptions::default()).unwrap_err();
    assert!(e.to_string().contains("no answer to Begin"), "{e}");
    assert_eq!(&boot(&mut f), &blobs().0);
}

#[test]
fn power_cut_at_every_byte_of_a_transfer_keeps_the_old_policy_booting() {
    let (old, new) = blobs();
    let base = with_old();
    let mut done = base.clone();
    let before = done.stats().bytes_written;
    send_policy(&mut device(&mut done), new, SendOptions::default()).unwrap();
    let total = done.stats().bytes_written - before;
    assert!(total > new.len());
    for n in 0..total {
        let mut f = base.clone();
        f.cut_after_written(n);
        let e = send_policy(&mut device(&mut f), new, SendOptions::default()).unwrap_err();
        assert!(e.to_string().contains("flash failed"), "cut at {n}: {e}");
        let booted = boot(&mut f);
        assert!(
            &booted == old || (&booted == new && n + 32 >= total),
            "cut at byte {n} of {total}"
        );
        // Sent again after the restart, the update goes through.
        if n % 331 == 0 {
            send_policy(&mut device(&mut f), new, SendOptions::default()).unwrap();
            assert_eq!(&boot(&mut f), new);
        }
    }
}

#[test]
fn power_cut_at_every_byte_of_the_erase_keeps_the_old_policy_booting() {
    let (old, new) = blobs();
    let base = with_old();
    let mut done = base.clone();
    send_policy(&mut device(&mut done), new, SendOptions::default()).unwrap();
    let total = done.stats().bytes_erased - base.stats().bytes_erased;
    assert_eq!(total % 1024, 0);
    for n in 0..total {
        let mut f = base.clone();
        f.cut_after_erased(n);
        assert!(send_policy(&mut device(&mut f), new, SendOptions::default()).is_err());
        assert_eq!(&boot(&mut f), old, "erase cut at {n} of {total}");
    }
}

/// A serial line in memory: what the host writes goes to the device byte by byte, what the
/// device answers waits to be read; nothing to read is a timeout. Before every third frame
/// the line carries noise (a burst of garbage and a zero), which the device answers with an
/// untagged Nack(BadFrame) that the host reads before the real reply.
struct Loopback<'f> {
    device: SimDevice<&'f mut Flash>,
    to_host: VecDeque<u8>,
    writes: usize,
}

impl Write for Loopback<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.writes += 1;
        if self.writes.is_multiple_of(3) {
            let noise = self.device.feed(&[0x55, 0x13, 0xAA, 0]);
            assert!(!noise.is_empty());
            self.to_host.extend(noise);
        }
        let sent = self.device.feed(buf);
        self.to_host.extend(sent);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Read for Loopback<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let Some(d) = buf.first_mut() else {
            return Ok(0);
        };
        match self.to_host.pop_front() {
            Some(b) => {
                *d = b;
                Ok(1)
            }
            None => Err(io::ErrorKind::TimedOut.into()),
        }
    }
}

#[test]
fn the_stream_link_carries_the_protocol_over_a_noisy_byte_stream() {
    let new = &blobs().1;
    let mut f = with_old();
    let line = Loopback {
        device: device(&mut f),
        to_host: VecDeque::new(),
        writes: 0,
    };
    let mut link = StreamLink::new(line);
    let report = send_policy(&mut link, new, SendOptions::default()).unwrap();
    assert_eq!((report.slot, report.sequence), (Some(Slot::B), 2));
    // Each noisy frame was sent again once; the stale replies that left were skipped.
    assert!(report.resends > 0, "{report:?}");
    assert_eq!(report.frames - report.resends, 2 + new.len().div_ceil(128));
    drop(link);
    assert_eq!(&boot(&mut f), new);
}

#[test]
fn a_blob_too_large_for_the_device_is_refused_with_its_reason() {
    let mut f = Flash::new();
    let small = Layout::new(0, 2048);
    let mut dev = SimDevice::new(PolicyStore::new(&mut f, small).unwrap());
    let e = send_policy(&mut dev, &blobs().1, SendOptions::default()).unwrap_err();
    assert!(
        e.to_string().contains("larger than the device's slots"),
        "{e}"
    );
    let e = send_policy(&mut dev, b"not a blob", SendOptions::default()).unwrap_err();
    assert!(e.to_string().contains("not a policy blob"), "{e}");
}
