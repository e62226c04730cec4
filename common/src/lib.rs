//! Types shared by the PTWL flight and ground programs, with no I/O.
//!
//! The flight side runs an admittance controller with a virtual attractor
//! moved by three behaviours (PTWL, RWE, Dither); the ground side queues
//! behaviour commands across a delayed link. Both speak in the types here.
//!
//! # Layout
//! - [`spatial`]: poses, twists and wrenches tagged with their frame; 6×6 gains.
//! - [`time`]: seconds tagged with their clock (flight or link).
//! - [`command`]: behaviour commands, their validation, exit conditions.
//! - [`config`]: robot description, control parameters, gain profiles and
//!   dither presets, parsed strictly with file/line/key errors.
//! - [`language`]: the operator command language of the console and of
//!   script files: parsing with unit checks, and canonical formatting.
//! - [`program`]: on-board programs (state machines of behaviours): their
//!   model, checker, text form and the sans-IO runner flight drives.
//!
//! # Example
//!
//! A console line in the command language becomes a validated command,
//! and a mistake is reported at its column before anything could be sent:
//!
//! ```
//! use ptwl_common::command::{BehaviourCommand, Command};
//! use ptwl_common::config::DitherPresets;
//! use ptwl_common::language::{LanguageContext, format_command, parse_line};
//!
//! let presets: DitherPresets = toml::from_str("[presets]").unwrap();
//! let ctx = LanguageContext::new(presets);
//! let cmd = parse_line("ptwl z=40mm force=12N torque=2Nm", &ctx).unwrap().unwrap();
//! let Command::Behaviour(BehaviourCommand::Ptwl(p)) = &cmd else { panic!() };
//! assert!((p.translation_m.z - 0.040).abs() < 1e-12);
//! // The canonical line parses back to the same command.
//! assert_eq!(parse_line(&format_command(&cmd), &ctx).unwrap(), Some(cmd));
//!
//! // A length without its unit is refused, naming the column of `30`.
//! let errors = parse_line("ptwl z=30", &ctx).unwrap_err();
//! assert_eq!(errors[0].column, 8);
//! ```

pub mod command;
pub mod config;
#[cfg(any(test, feature = "fuzz"))]
pub mod fuzz;
pub mod language;
pub mod program;
pub mod spatial;
pub mod time;

#[cfg(test)]
mod bad_input;
