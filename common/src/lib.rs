//! Types shared by the PTWL flight and ground programs, with no I/O.
//!
//! The flight side runs an admittance controller with a virtual attractor
//! moved by three behaviours (PTWL, RWE, Dither); the ground side queues
//! behaviour commands across a delayed link. Both speak in the types here.
//!
//! # Layout
//! - [`spatial`]: poses, twists and wrenches tagged with their frame; 6×6 gains.
//! - [`command`]: behaviour commands, their validation, exit conditions.
//! - [`config`]: robot description, control parameters, gain profiles and
//!   dither presets, parsed strictly with file/line/key errors.
//! - [`language`]: the operator command language of the console and of
//!   script files: parsing with unit checks, and canonical formatting.

pub mod command;
pub mod config;
pub mod language;
pub mod spatial;
