//! The EGM wire structs, generated at build time by `prost-build` from
//! `proto/egm.proto` (see `build.rs`).
//!
//! They mirror the protobuf schema exactly — degrees, millimetres, every
//! field optional — and never leave the `egm` module: the typed API in
//! `types` is what the rest of the crate sees. Only decoding goes through
//! them; encoding is done by hand in `encode` so the hot path does not
//! allocate.

#![allow(missing_docs, dead_code, clippy::all)]

include!(concat!(env!("OUT_DIR"), "/abb.egm.rs"));
