//! The blob loader's fuzz harness, shared by the libFuzzer target (`fuzz/`) and the short
//! mutational run in `cargo test` (`tests/blobs.rs`).
//!
//! One case is a byte string: a blob as it is (if it starts with the magic `BASC`, so that
//! real blobs are seeds as they are), or a mode byte followed by a blob.
//!
//! - mode bit 0 clear: the bytes are loaded as they are — what a corrupted flash page or a
//!   bad transfer gives. Nearly every mutation is stopped by the CRC.
//! - mode bit 0 set: the payload length (and the trailer length, clamped) and the CRC are
//!   rewritten to match (bit 1 also rewrites magic and version), so mutations reach the
//!   decoders, the trailer's tables and the consistency checks — what a buggy or hostile
//!   exporter gives.
//!
//! The blob is loaded with three builds' capacities (pendulum 2 × 1 × 64, bicycle
//! 4 × 2 × 128, host 8 × 4 × 512), by `from_blob` and by the in-place `load_blob`, which
//! must agree exactly (same policy or same error). Whatever loads must validate, re-encode to a blob that
//! loads back equal, and decide on probe states (zeros, the I16F16 extremes, states made
//! from the input) through the `Controller` (which also reads the trailer's tables, the
//! Gaussian fast path: tables whose layout reads decide the probe states through them,
//! verified or not), with codes inside each dimension's range. Any broken invariant
//! panics, which is how the fuzzer reports it.
use bas_embedded::blob::{CRC_LEN, FORMAT_VERSION, HEADER_LEN, MAGIC};
use bas_embedded::{Controller, DecisionPath, Error, Fixed, Policy, Search};
use fixed::types::I16F16;

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Largest number of leaves an exhaustive-search policy may have for the harness to run
/// its decisions (each decision visits every leaf).
pub const MAX_EXHAUSTIVE_LEAVES: u64 = 1 << 10;

/// What one case did, summed over the three builds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Loads refused (with an error).
    pub refused: u64,
    /// Loads accepted.
    pub loaded: u64,
    /// Decisions made on accepted policies.
    pub decisions: u64,
    /// Accepted exhaustive-search policies with more than [`MAX_EXHAUSTIVE_LEAVES`] leaves
    /// (their decisions were not run).
    pub slow: u64,
    /// Accepted tables (each decided the probe states through them).
    pub lattices: u64,
}

impl Stats {
    /// Add another case's counts.
    pub fn add(&mut self, o: Stats) {
        self.refused += o.refused;
        self.loaded += o.loaded;
        self.decisions += o.decisions;
        self.slow += o.slow;
        self.lattices += o.lattices;
    }
}

/// Make `blob`'s length fields and CRC consistent with its bytes: the trailer length is
/// kept (clamped to what fits), the payload takes the rest. With `header`, the magic and
/// version are made valid too. Too short a blob is left alone.
pub fn seal(blob: &mut [u8], header: bool) {
    let n = blob.len();
    if n < HEADER_LEN + CRC_LEN {
        return;
    }
    if header {
        blob[0..4].copy_from_slice(&MAGIC);
        blob[4..6].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    }
    let room = n - HEADER_LEN - CRC_LEN;
    let trailer = usize::from(u16::from_le_bytes([blob[10], blob[11]])).min(room);
    blob[10..12].copy_from_slice(&(trailer as u16).to_le_bytes());
    blob[12..16].copy_from_slice(&((room - trailer) as u32).to_le_bytes());
    let crc = CRC.checksum(&blob[..n - CRC_LEN]);
    blob[n - CRC_LEN..].copy_from_slice(&crc.to_le_bytes());
}

/// One fuzz case (see the module docs). Panics if an invariant breaks.
pub fn blob_case(data: &[u8]) -> Stats {
    let (mode, body) = match data.split_first() {
        _ if data.starts_with(&MAGIC) => (0, data),
        Some((&mode, body)) => (mode, body),
        None => return Stats::default(),
    };
    let mut blob = body.to_vec();
    if mode & 1 == 1 {
        seal(&mut blob, mode & 2 != 0);
    }
    let mut stats = Stats::default();
    stats.add(check::<2, 1, 64>(&blob));
    stats.add(check::<4, 2, 128>(&blob));
    stats.add(check::<8, 4, 512>(&blob));
    stats
}

fn leaves<const S: usize, const D: usize, const F: usize>(p: &Policy<Fixed, S, D, F>) -> u64 {
    p.action()
        .dims
        .iter()
        .fold(1u64, |acc, d| acc.saturating_mul(u64::from(d.levels)))
}

fn check<const S: usize, const D: usize, const F: usize>(blob: &[u8]) -> Stats {
    let mut stats = Stats::default();
    let loaded = Policy::<Fixed, S, D, F>::from_blob(blob);
    // The in-place loader is a second decoder: it must agree with `from_blob` exactly, the
    // same policy or the same error (and an empty policy on error).
    let mut in_place = Policy::<Fixed, S, D, F>::EMPTY;
    match (&loaded, in_place.load_blob(blob)) {
        (Ok(p), Ok(())) => assert_eq!(&in_place, p, "load_blob and from_blob decode differently"),
        (Err(a), Err(b)) => {
            assert_eq!(*a, b, "load_blob and from_blob refuse differently");
            assert_eq!(
                in_place,
                Policy::<Fixed, S, D, F>::EMPTY,
                "load_blob left a policy behind"
            );
        }
        (a, b) => panic!("from_blob gives {a:?}, load_blob {b:?}"),
    }
    let p = match loaded {
        Err(e) => {
            // Every error must say something.
            assert!(!e.to_string().is_empty());
            assert!(
                !matches!(e, Error::StateLength { .. } | Error::BufferTooSmall),
                "a load error that belongs to decisions or writing: {e:?}"
            );
            stats.refused += 1;
            return stats;
        }
        Ok(p) => p,
    };
    stats.loaded += 1;
    assert_eq!(p.validate(), Ok(()), "a loaded policy must validate");
    // Decode → encode → decode is the identity.
    let mut buf = vec![0u8; blob.len().max(64) * 2 + 64];
    let n = p.to_blob(&mut buf).expect("a loaded policy must re-encode");
    let back = Policy::<Fixed, S, D, F>::from_blob(&buf[..n]).expect("a re-encoded blob loads");
    assert_eq!(back, p, "decode(encode(p)) != p");
    if p.search() == Search::Exhaustive && leaves(&p) > MAX_EXHAUSTIVE_LEAVES {
        stats.slow += 1;
        return stats;
    }
    let len = usize::from(p.state_len());
    let mut probes: Vec<Vec<I16F16>> = vec![
        vec![I16F16::ZERO; len],
        vec![I16F16::MAX; len],
        vec![I16F16::MIN; len],
        (0..len)
            .map(|i| if i % 2 == 0 { I16F16::MAX } else { I16F16::MIN })
            .collect(),
    ];
    // States from the blob's own bytes: arbitrary bit patterns.
    for chunk in blob.chunks(4 * len.max(1)).take(4) {
        let s: Vec<I16F16> = (0..len)
            .map(|i| {
                let mut b = [0u8; 4];
                for (k, x) in b.iter_mut().enumerate() {
                    *x = chunk.get(4 * i + k).copied().unwrap_or(0x5A);
                }
                I16F16::from_bits(i32::from_le_bytes(b))
            })
            .collect();
        probes.push(s);
    }
    // The controller: the policy again, and the tables of the trailer (their layout, what a
    // firmware checks); `verify` also recomputes their values from the weights (what the
    // host tools add). A load refuses what the policy loader refuses, the same error.
    let mut controller = Controller::<S, D, F>::new();
    match controller.load(blob) {
        Ok(()) => assert_eq!(
            controller.policy(),
            &p,
            "the controller loads another policy"
        ),
        Err(e) => {
            assert!(!e.to_string().is_empty());
            assert_eq!(
                controller.path(),
                DecisionPath::Unloaded,
                "a refused load left a path"
            );
            assert!(
                controller.decide(&probes[0]).is_err(),
                "an unloaded controller decides"
            );
            stats.refused += 1;
            return stats;
        }
    }
    if matches!(
        controller.path(),
        DecisionPath::NodeTables | DecisionPath::Factored
    ) {
        stats.lattices += 1;
        // Tables of the right layout whose values are not the policy's: the host refuses
        // them, a firmware (which does not verify) decides through them all the same.
        let _ = controller.verify();
    }
    // Decisions through whatever loaded: codes in range, never a panic.
    for s in &probes {
        let a = controller
            .decide(s)
            .expect("a state of the right length gets a decision");
        assert_eq!(a.codes.len(), p.action().dims.len());
        for (c, d) in a.codes.iter().zip(&p.action().dims) {
            let top = match p.search() {
                Search::Discrete { count } => u16::from(count).saturating_sub(1),
                _ => d.max_code(),
            };
            assert!(*c <= top, "code {c} above {top}");
        }
        stats.decisions += 1;
    }
    // A wrong number of readings is an error, not a panic.
    assert!(controller.decide(&vec![I16F16::ZERO; len + 1]).is_err());
    stats
}

/// A small deterministic mutator for the stable-Rust run: no coverage feedback, seeded
/// with real blobs; each case applies 1 to 4 of bit flips, byte sets (random and
/// "interesting" values), inserts, deletes, truncations, duplications and splices with
/// another seed, then picks a mode.
pub struct Mutator {
    state: u64,
}

impl Mutator {
    /// A mutator with a seed.
    pub fn new(seed: u64) -> Mutator {
        Mutator {
            state: seed ^ 0x9E37_79B9_7F4A_7C15,
        }
    }

    fn next(&mut self) -> u64 {
        // xorshift64*
        let mut x = self.state;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.state = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    /// A mutated case (mode byte first) from one of the `seeds` (blobs without mode byte).
    pub fn case(&mut self, seeds: &[Vec<u8>]) -> Vec<u8> {
        let mut b = seeds[self.below(seeds.len())].clone();
        for _ in 0..1 + self.below(4) {
            let n = b.len();
            match self.below(9) {
                0 | 1 if n > 0 => {
                    let i = self.below(n);
                    b[i] ^= 1 << self.below(8);
                }
                2 if n > 0 => {
                    let i = self.below(n);
                    b[i] = self.next() as u8;
                }
                3 if n > 0 => {
                    let i = self.below(n);
                    b[i] = [0x00, 0x01, 0x7F, 0x80, 0xFF, 0x10, 0x20, 0x40][self.below(8)];
                }
                4 => {
                    let i = self.below(n + 1);
                    let x = self.next() as u8;
                    b.insert(i, x);
                }
                5 if n > 0 => {
                    let i = self.below(n);
                    b.remove(i);
                }
                6 => {
                    let l = self.below(n + 1);
                    b.truncate(l);
                }
                7 if n > 1 => {
                    let i = self.below(n);
                    let l = 1 + self.below((n - i).min(16));
                    let chunk: Vec<u8> = b[i..i + l].to_vec();
                    let at = self.below(b.len() + 1);
                    b.splice(at..at, chunk);
                }
                _ => {
                    let other = &seeds[self.below(seeds.len())];
                    if !other.is_empty() {
                        let i = self.below(other.len());
                        let l = 1 + self.below((other.len() - i).min(32));
                        let at = self.below(b.len() + 1);
                        let end = (at + l).min(b.len());
                        b.splice(at..end, other[i..i + l].iter().copied());
                    }
                }
            }
        }
        // Mostly sealed cases, so the decoder sees them; a quarter raw.
        let mode = match self.below(4) {
            0 => 0,
            1 => 1,
            _ => 3,
        };
        let mut out = Vec::with_capacity(b.len() + 1);
        out.push(mode);
        out.extend(b);
        out
    }
}
