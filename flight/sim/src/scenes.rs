//! The task models, one module per scene kind, and the table that maps a
//! scene file's `kind` to its builder.
//!
//! [`SCENE_KINDS`] is the one list: a new kind is a module and one row
//! there. A row's builder takes the file's text with what it needs besides
//! ([`SceneSource`]) and returns the scene's description, its start
//! joints, the model and what the seed drew ([`Built`]); the contact
//! scenes whose model is made from its parameters alone share
//! [`insertion::build_scene`], the others have a `build` of their own.

use std::collections::BTreeMap;

use ptwl_common::config::load::ConfigError;
use ptwl_common::spatial::Joints;

use self::insertion::build_scene;
use super::scene::{Draw, Scene, SceneSource, SceneStatus};

#[cfg(doc)]
use super::scene::Prepared;

pub mod berthing;
pub mod door;
pub mod free_space;
pub mod geometry;
pub mod insertion;
pub mod lid;
pub mod plug;
pub mod quick_connect;
pub mod sleeve_on_peg;
pub mod socket_wrench;
pub mod tool_stowage;
pub mod wall;

/// What a builder returns (see [`Prepared::built`]).
#[derive(Debug)]
pub struct Built {
    /// The file's description.
    pub description: String,
    /// The arm's start joints.
    pub start_joints: Joints,
    /// The model.
    pub scene: Box<dyn Scene>,
    /// What the seed drew for it.
    pub draw: Draw,
}

/// Builds a scene from its file's text and the robot's forward kinematics.
pub type BuildFn = fn(&SceneSource<'_>) -> Result<Built, ConfigError>;

/// One scene kind: the `kind` a scene file names and the builder that reads
/// the rest of the file.
#[derive(Clone, Copy, Debug)]
pub struct SceneKind {
    /// The `kind = "…"` of a scene file.
    pub name: &'static str,
    /// Reads the file and makes the model.
    pub build: BuildFn,
}

/// Every scene kind this build knows, in the order listings show them.
pub const SCENE_KINDS: &[SceneKind] = &[
    SceneKind {
        name: "free-space",
        build: free_space::build,
    },
    SceneKind {
        name: "wall",
        build: wall::build,
    },
    SceneKind {
        name: "sleeve-on-peg",
        build: |src| build_scene(src, sleeve_on_peg::SleeveOnPeg::new),
    },
    SceneKind {
        name: "quick-connect",
        build: |src| build_scene(src, quick_connect::QuickConnect::new),
    },
    SceneKind {
        name: "lid",
        build: |src| build_scene(src, lid::Lid::new),
    },
    SceneKind {
        name: "plug",
        build: |src| build_scene(src, plug::PlugScene::new),
    },
    SceneKind {
        name: "socket-wrench",
        build: |src| build_scene(src, socket_wrench::SocketWrench::new),
    },
    SceneKind {
        name: "door",
        build: door::build,
    },
    SceneKind {
        name: "berthing",
        build: berthing::build,
    },
    SceneKind {
        name: "tool-stowage",
        build: tool_stowage::build,
    },
];

/// The names of [`SCENE_KINDS`], for messages and listings.
pub const KINDS: &[&str] = &kind_names::<{ SCENE_KINDS.len() }>();

/// The names column of [`SCENE_KINDS`], computed at compile time.
const fn kind_names<const N: usize>() -> [&'static str; N] {
    let mut names = [""; N];
    let mut i = 0;
    while i < N {
        names[i] = SCENE_KINDS[i].name;
        i += 1;
    }
    names
}

/// The row of [`SCENE_KINDS`] for `kind`.
pub fn find_kind(kind: &str) -> Option<&'static SceneKind> {
    SCENE_KINDS.iter().find(|k| k.name == kind)
}

/// The named figures of a [`SceneStatus`], gathered one at a time.
///
/// Scenes report many figures; this keeps each report a list of names and
/// values (booleans as 0 or 1, so every figure is a number a test can
/// compare).
#[derive(Clone, Debug, Default)]
pub struct Metrics(BTreeMap<String, f64>);

impl Metrics {
    /// Records `value` under `name`.
    pub fn put(&mut self, name: &str, value: f64) {
        self.0.insert(name.to_owned(), value);
    }

    /// Records a yes/no figure as 1 or 0.
    pub fn flag(&mut self, name: &str, value: bool) {
        self.put(name, f64::from(u8::from(value)));
    }

    /// The status with these figures.
    pub fn status(self, success: bool, state: &str) -> SceneStatus {
        SceneStatus {
            success,
            state: state.to_owned(),
            metrics: self.0,
        }
    }
}

/// Builds a scene of `kind` from the file text; an unknown kind is
/// reported at the `kind` line.
pub fn build(kind: &str, src: &SceneSource<'_>) -> Result<Built, ConfigError> {
    let Some(row) = find_kind(kind) else {
        return Err(src.error_at(
            "kind",
            format!(
                "unknown scene kind {kind:?}; known kinds: {}",
                KINDS.join(", ")
            ),
        ));
    };
    (row.build)(src)
}
