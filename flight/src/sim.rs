//! The simulated IRB120 cell: the ABB controller's servo, the wrist F/T
//! sensor and the task hardware, good enough that the paper's tasks succeed
//! or fail for the paper's reasons, deterministic, and much faster than real
//! time in lockstep.
//!
//! # Layout
//! - [`scene`]: the scene seam (trait, shared scene-file header, loading).
//! - [`scenes`]: the task models, one module per scene kind.
//! - [`contact`]: contact primitives for scenes (Hunt–Crossley normal
//!   force, stick–slip Coulomb friction with a stick anchor).

pub mod contact;
pub mod scene;
pub mod scenes;
