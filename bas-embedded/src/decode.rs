//! Loading a blob *in place*: the postcard payload decoded straight into an existing
//! [`Policy`], with no copy of it on the stack.
//!
//! [`Policy::from_blob`] returns the policy by value through serde, whose visitors hold the
//! fields (and the whole policy, and the `Result` around it) in stack frames: a few
//! kilobytes on a Cortex-M. [`Policy::load_blob`] reads the same wire format (postcard:
//! LEB128 varints for lengths and enum variants, zigzag varints for signed integers and the
//! fixed-point numbers' bits, little-endian `f32`, raw bytes for `u8`/`i8`) into the fields
//! of a policy that already exists — a `static` initialised with [`Policy::EMPTY`], say —
//! with a stack of a few dozen bytes. It accepts exactly the blobs `from_blob` accepts and
//! loads the same policy (tested on exported blobs and on corrupted payloads).
use fixed::types::{I12F20, I24F40, I8F24};
use heapless::Vec;

use crate::action::{Dimension, Schedule, Spacing};
use crate::blob::{check_blob, HEADER_LEN};
use crate::error::Error;
use crate::features::Features;
use crate::kernel::Kernel;
use crate::num::Fixed;
use crate::policy::{ActionAxis, Policy, Search, StateAxis};

/// A cursor over the payload.
struct Reader<'a> {
    bytes: &'a [u8],
}

impl Reader<'_> {
    fn byte(&mut self) -> Option<u8> {
        let (first, rest) = self.bytes.split_first()?;
        self.bytes = rest;
        Some(*first)
    }

    /// A LEB128 varint of at most `max_bytes` bytes whose last byte may not carry more than
    /// `last_max` (postcard's rule); `bits` is the width of the result.
    fn varint(&mut self, max_bytes: u32, last_max: u8) -> Option<u64> {
        let mut out = 0u64;
        for i in 0..max_bytes {
            let b = self.byte()?;
            out |= u64::from(b & 0x7F) << (7u32.wrapping_mul(i) & 63);
            if b & 0x80 == 0 {
                if i == max_bytes.wrapping_sub(1) && b > last_max {
                    return None;
                }
                return Some(out);
            }
        }
        None
    }

    fn u32(&mut self) -> Option<u32> {
        Some(self.varint(5, 0x0F)? as u32)
    }

    /// A length (postcard's `usize`: a `u64` varint on 64-bit hosts, `u32` on 32-bit targets).
    fn len(&mut self) -> Option<usize> {
        #[cfg(target_pointer_width = "64")]
        let n = self.varint(10, 0x01)?;
        #[cfg(not(target_pointer_width = "64"))]
        let n = u64::from(self.u32()?);
        usize::try_from(n).ok()
    }

    fn i32(&mut self) -> Option<i32> {
        let z = self.u32()?;
        Some(((z >> 1) as i32) ^ ((z & 1) as i32).wrapping_neg())
    }

    fn i64(&mut self) -> Option<i64> {
        let z = self.varint(10, 0x01)?;
        Some(((z >> 1) as i64) ^ ((z & 1) as i64).wrapping_neg())
    }

    fn f32(&mut self) -> Option<f32> {
        let mut b = [0u8; 4];
        for x in &mut b {
            *x = self.byte()?;
        }
        Some(f32::from_le_bytes(b))
    }

    fn coord(&mut self) -> Option<I8F24> {
        Some(I8F24::from_bits(self.i32()?))
    }
}

/// Push or fail (a length above a capacity is a decoding error, as in serde's heapless).
fn push<T, const N: usize>(v: &mut Vec<T, N>, x: T) -> Option<()> {
    v.push(x).ok()
}

impl<const S: usize, const D: usize, const F: usize> Policy<Fixed, S, D, F> {
    /// [`from_blob`](Self::from_blob) into `self`, in place: the same checks, the same
    /// errors, the same policy, but no copy of the policy on the stack (for a `static` on a
    /// microcontroller). On `Err`, `self` is left empty.
    pub fn load_blob(&mut self, blob: &[u8]) -> Result<(), Error> {
        self.load_blob_values(blob).map(|_| ())
    }

    /// [`load_blob`](Self::load_blob), returning the listed values that follow the policy
    /// (in place, in `blob`; empty when no dimension is listed).
    pub(crate) fn load_blob_values<'b>(&mut self, blob: &'b [u8]) -> Result<&'b [u8], Error> {
        let result = self.load_blob_inner(blob);
        if result.is_err() {
            self.clear();
        }
        result
    }

    /// Back to [`EMPTY`](Self::EMPTY), in place. Not inlined: three callers.
    #[inline(never)]
    pub(crate) fn clear(&mut self) {
        self.action.dims.clear();
        self.action.schedule = Schedule::Sequential;
        self.search = Search::BinaryV;
        self.state_len = 0;
        self.state_axes.clear();
        self.action_axes.clear();
        match &mut self.features {
            Features::Rbf { kernel, centres } => {
                *kernel = Kernel::Thesis;
                centres.clear();
            }
            Features::Poly { .. } => {
                self.features = Features::Rbf {
                    kernel: Kernel::Thesis,
                    centres: Vec::new(),
                }
            }
        }
        self.weights.clear();
        self.weight_exp = 0;
    }

    fn load_blob_inner<'b>(&mut self, blob: &'b [u8]) -> Result<&'b [u8], Error> {
        let header = check_blob::<S, D, F>(blob)?;
        let end = HEADER_LEN.saturating_add(header.payload_len as usize);
        let payload = blob.get(HEADER_LEN..end).ok_or(Error::Decode)?;
        self.clear();
        let mut r = Reader { bytes: payload };
        // Every failure to decode is the one error `Decode`: the reader's steps return `None`
        // (a `?` on a whole error, at every step, was a fifth of the loader's code).
        self.read_payload(&mut r, header.version)
            .ok_or(Error::Decode)?;
        if usize::from(self.state_len) != usize::from(header.state_len)
            || self.action.dims.len() != usize::from(header.action_dims)
            || self.weights.len() != usize::from(header.weights)
        {
            return Err(Error::Invalid("header: counts differ from the payload"));
        }
        self.validate()?;
        // After `validate`: the levels are at most 65,536.
        crate::blob::check_listed(&self.action, r.bytes)?;
        Ok(r.bytes)
    }

    /// The payload's fields into `self` (cleared), in postcard's order; `None` where the
    /// bytes do not decode.
    fn read_payload(&mut self, r: &mut Reader<'_>, version: u16) -> Option<()> {
        for _ in 0..r.len()? {
            let (min, max) = (r.f32()?, r.f32()?);
            #[cfg(feature = "older-formats")]
            let levels = if version == 1 {
                // Format 1: resolution bits, 2^bits levels (1 to 16 bits; anything else
                // reads as no levels, which validation refuses).
                let bits = r.byte()?;
                if (1..=16).contains(&bits) {
                    1u32 << bits
                } else {
                    0
                }
            } else {
                r.u32()?
            };
            #[cfg(not(feature = "older-formats"))]
            let levels = r.u32()?;
            // Formats 1 and 2 had even spacing only.
            let spacing = if cfg!(feature = "older-formats") && version < 3 {
                Spacing::Even
            } else {
                // A varint, as postcard reads it (it takes a longer form of a small index).
                match r.u32()? {
                    0 => Spacing::Even,
                    1 => Spacing::Cubic,
                    2 => Spacing::Logarithmic,
                    3 => Spacing::Listed,
                    _ => return None,
                }
            };
            push(
                &mut self.action.dims,
                Dimension {
                    min,
                    max,
                    levels,
                    spacing,
                },
            )?;
        }
        // Format 1 searched the dimensions one after the other.
        self.action.schedule = if cfg!(feature = "older-formats") && version == 1 {
            Schedule::Sequential
        } else {
            match r.u32()? {
                0 => Schedule::Sequential,
                1 => Schedule::Interleaved,
                _ => return None,
            }
        };
        self.search = match r.u32()? {
            0 => Search::BinaryV,
            1 => Search::BinaryQ,
            2 => Search::Exhaustive,
            3 => Search::Discrete { count: r.byte()? },
            _ => return None,
        };
        self.state_len = r.byte()?;
        for _ in 0..r.len()? {
            push(
                &mut self.state_axes,
                StateAxis {
                    row: Vec::new(),
                    offset: I8F24::ZERO,
                    limit: I8F24::ZERO,
                },
            )?;
            let axis = self.state_axes.last_mut()?;
            for _ in 0..r.len()? {
                push(&mut axis.row, I12F20::from_bits(r.i32()?))?;
            }
            axis.offset = r.coord()?;
            axis.limit = r.coord()?;
        }
        for _ in 0..r.len()? {
            let origin = r.coord()?;
            let step = I24F40::from_bits(r.i64()?);
            push(&mut self.action_axes, ActionAxis { origin, step })?;
        }
        match r.u32()? {
            0 => {
                let kernel = match r.u32()? {
                    0 => Kernel::Thesis,
                    1 => Kernel::Gaussian,
                    _ => return None,
                };
                if !matches!(self.features, Features::Rbf { .. }) {
                    self.features = Features::Rbf {
                        kernel,
                        centres: Vec::new(),
                    };
                }
                let Features::Rbf { kernel: k, centres } = &mut self.features else {
                    return None;
                };
                *k = kernel;
                for _ in 0..r.len()? {
                    push(centres, Vec::new())?;
                    let axis = centres.last_mut()?;
                    for _ in 0..r.len()? {
                        push(axis, r.coord()?)?;
                    }
                }
            }
            1 => {
                if !matches!(self.features, Features::Poly { .. }) {
                    self.features = Features::Poly { terms: Vec::new() };
                }
                let Features::Poly { terms } = &mut self.features else {
                    return None;
                };
                for _ in 0..r.len()? {
                    push(terms, Vec::new())?;
                    let term = terms.last_mut()?;
                    for _ in 0..r.len()? {
                        push(term, r.byte()?)?;
                    }
                }
            }
            _ => return None,
        }
        for _ in 0..r.len()? {
            push(&mut self.weights, r.i32()?)?;
        }
        self.weight_exp = r.byte()? as i8;
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ActionSpace, AnyPolicy};

    /// A small valid policy of each feature family, through `to_blob`.
    fn blobs() -> std::vec::Vec<std::vec::Vec<u8>> {
        let mut out = vec![];
        let rbf: Policy<Fixed, 8, 4, 512> = Policy {
            action: ActionSpace {
                dims: [
                    Dimension::even(-50.0, 50.0, 256),
                    Dimension {
                        spacing: Spacing::Cubic,
                        ..Dimension::even(-0.02, 0.02, 8)
                    },
                ]
                .into_iter()
                .collect(),
                schedule: crate::action::Schedule::Sequential,
            },
            search: Search::BinaryV,
            state_len: 3,
            state_axes: [StateAxis {
                row: [0.5, -1.25, 1000.0]
                    .iter()
                    .map(|&x| I12F20::from_num(x))
                    .collect(),
                offset: I8F24::from_num(-0.1),
                limit: I8F24::from_num(8),
            }]
            .into_iter()
            .collect(),
            action_axes: [
                ActionAxis {
                    origin: I8F24::from_num(-1),
                    step: I24F40::from_num(1.0 / 255.0),
                },
                ActionAxis {
                    origin: I8F24::from_num(-1),
                    step: I24F40::from_num(-1.0 / 7.0),
                },
            ]
            .into_iter()
            .collect(),
            features: Features::Rbf {
                kernel: Kernel::Gaussian,
                centres: [&[-1.0, 0.0, 1.0][..], &[-1.0, 1.0], &[0.0, 0.5]]
                    .iter()
                    .map(|cs| cs.iter().map(|&c| I8F24::from_num(c)).collect())
                    .collect(),
            },
            weights: (0..13).map(|i| (i - 6) * 1_234_567 + 3).collect(),
            weight_exp: -3,
        };
        let mut poly = rbf.clone();
        poly.search = Search::Discrete { count: 3 };
        poly.action.dims.truncate(1);
        poly.action_axes.truncate(1);
        poly.features = Features::Poly {
            // Discrete search: features of the state axis only.
            terms: [[0u8], [1], [2], [3]]
                .iter()
                .map(|t| t.iter().copied().collect())
                .collect(),
        };
        poly.state_axes[0].limit = I8F24::from_num(1);
        poly.weights = (0..12).map(|i| -i * 99_999).collect();
        for p in [rbf, poly] {
            let mut buf = vec![0u8; 4096];
            let n = p
                .to_blob(&mut buf)
                .unwrap_or_else(|e| panic!("to_blob: {e}"));
            buf.truncate(n);
            out.push(buf);
        }
        out
    }

    #[test]
    fn loads_what_from_blob_loads() {
        for blob in blobs() {
            let want = AnyPolicy::from_blob(&blob).expect("from_blob");
            let mut got = AnyPolicy::EMPTY;
            got.load_blob(&blob).expect("load_blob");
            assert_eq!(got, want);
        }
    }

    /// Every payload byte changed (with the CRC fixed up, so that decoding runs): `load_blob`
    /// and `from_blob` accept and refuse together, and agree on what they load.
    #[test]
    fn agrees_with_from_blob_on_corrupted_payloads() {
        let crc = crc::Crc::<u32, crc::NoTable>::new(&crc::CRC_32_ISO_HDLC);
        for blob in blobs() {
            let body = blob.len() - 4;
            for at in HEADER_LEN..body {
                for x in [0x00u8, 0x01, 0x7F, 0x80, 0xFF, blob[at] ^ 0x40] {
                    let mut b = blob.clone();
                    b[at] = x;
                    let c = crc.checksum(&b[..body]);
                    b[body..].copy_from_slice(&c.to_le_bytes());
                    let want = AnyPolicy::from_blob(&b);
                    let mut got = AnyPolicy::EMPTY;
                    let r = got.load_blob(&b);
                    match (&want, &r) {
                        (Ok(p), Ok(())) => assert_eq!(&got, p, "byte {at} = {x:#x}"),
                        (Err(_), Err(_)) => assert_eq!(got, AnyPolicy::EMPTY),
                        _ => panic!("byte {at} = {x:#x}: from_blob {want:?}, load_blob {r:?}"),
                    }
                }
            }
        }
    }
}
