//! The build script of every board crate: see `boards/build.rs`.
include!("../build.rs");
