//! What a firmware's build script needs from the blob it embeds: the capacities to build
//! the controller with, the cargo features its decision path and kernel need, and the Rust
//! source that puts the blob in flash. The QEMU firmware and every board crate build
//! through it, so they size and check a blob the same way.
use core::fmt;

use crate::controller::DecisionPath;
use crate::error::Error;

/// `blob` in the current format version, for a firmware built without the feature
/// `older-formats`: the blob itself when it is current, else the same policy and its tables
/// written again into `buf` (it decides exactly as the older blob: tested on version-1
/// fixtures). A build script calls it before [`Embedding::of`] and embeds what it returns.
///
/// ```
/// # let blob: &[u8] = &[];
/// let mut buf = vec![0u8; 64 * 1024];
/// match bas_embedded::embed::current(blob, &mut buf) {
///     Ok(current) => println!("embed {} bytes", current.len()),
///     Err(e) => println!("not a policy: {e}"),
/// }
/// ```
pub fn current<'b>(blob: &'b [u8], buf: &'b mut [u8]) -> Result<&'b [u8], Error> {
    if crate::blob::Header::read(blob)?.version == crate::blob::FORMAT_VERSION {
        return Ok(blob);
    }
    let policy = crate::AnyPolicy::from_blob(blob)?;
    // (Older formats have no listed values.)
    let n = policy.to_blob_with_tables(&[], buf)?;
    buf.get(..n).ok_or(Error::BufferTooSmall)
}

/// A blob as a firmware build sees it.
///
/// ```
/// # let blob: &[u8] = &[];
/// use bas_embedded::embed::Embedding;
/// match Embedding::of(blob) {
///     Ok(e) => println!("needs {:?}; {}", e.features, e.source("FwController", "policy.bas")),
///     Err(e) => println!("not a policy: {e}"),
/// }
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Embedding {
    /// State variables (the controller's `S`).
    pub state_len: usize,
    /// Action dimensions (`D`).
    pub dims: usize,
    /// Weights (`F`).
    pub weights: usize,
    /// The path its decisions take.
    pub path: DecisionPath,
    /// The cargo features of bas-embedded it needs: its decision path's, then its kernel's
    /// (or `poly`'s); the same one twice when they coincide.
    pub features: [&'static str; 2],
    /// The blob's length in bytes.
    pub len: usize,
    /// Whether the controller decides in f32 (bas-embedded feature `f32`; see
    /// [`in_f32`](Self::in_f32)).
    pub f32: bool,
}

impl Embedding {
    /// Read `blob` as the firmware will load it (header, CRC, decode, tables).
    pub fn of(blob: &[u8]) -> Result<Embedding, Error> {
        let header = crate::blob::Header::read(blob)?;
        let controller = crate::AnyController::from_blob(blob)?;
        let kernel = controller.policy().features().cargo_feature();
        Ok(Embedding {
            state_len: usize::from(header.state_len),
            dims: usize::from(header.action_dims),
            weights: usize::from(header.weights),
            path: controller.path(),
            features: [controller.path().cargo_feature(), kernel],
            len: blob.len(),
            f32: false,
        })
    }

    /// The blob as an f32 controller (`F32Controller`, bas-embedded feature `f32`) decides
    /// it: by the general search whatever tables it carries, so that path's feature, and the
    /// generated controller type in f32.
    pub fn in_f32(self) -> Embedding {
        Embedding {
            path: DecisionPath::General,
            features: [DecisionPath::General.cargo_feature(), self.features[1]],
            f32: true,
            ..self
        }
    }

    /// The first needed feature that `enabled` says the build lacks.
    pub fn missing_feature(&self, enabled: impl Fn(&str) -> bool) -> Option<&'static str> {
        self.features.iter().copied().find(|f| !enabled(f))
    }

    /// Rust source for `include!`: the constants `STATE_LEN`, `DIMS`, `WEIGHTS`, the type
    /// `<controller>` (a [`Controller`](crate::Controller) sized exactly for the blob) and
    /// `BLOB`, the blob 4-byte aligned in flash, read from `OUT_DIR/<file>` (the including
    /// crate defines `struct Aligned<T>(T)` with `#[repr(align(4))]`).
    pub fn source<'a>(&'a self, controller: &'a str, file: &'a str) -> impl fmt::Display + 'a {
        Source {
            e: self,
            controller,
            file,
        }
    }
}

struct Source<'a> {
    e: &'a Embedding,
    controller: &'a str,
    file: &'a str,
}

impl fmt::Display for Source<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let e = self.e;
        writeln!(f, "/// State variables of the embedded policy.")?;
        writeln!(f, "pub const STATE_LEN: usize = {};", e.state_len)?;
        writeln!(f, "/// Action dimensions of the embedded policy.")?;
        writeln!(f, "pub const DIMS: usize = {};", e.dims)?;
        writeln!(f, "/// Weights of the embedded policy.")?;
        writeln!(f, "pub const WEIGHTS: usize = {};", e.weights)?;
        writeln!(f, "/// The controller type, sized exactly for the blob.")?;
        let arith = if e.f32 { ", bas_embedded::F32" } else { "" };
        writeln!(
            f,
            "pub type {} = bas_embedded::Controller<'static, STATE_LEN, DIMS, WEIGHTS{arith}>;",
            self.controller
        )?;
        writeln!(f, "/// The blob, in flash, 4-byte aligned.")?;
        writeln!(
            f,
            "pub static BLOB: &crate::Aligned<[u8; {}]> = &crate::Aligned(*include_bytes!(concat!(env!(\"OUT_DIR\"), \"/{}\")));",
            e.len, self.file
        )
    }
}
