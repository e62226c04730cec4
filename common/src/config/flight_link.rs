//! `[link]` of `flight.toml`: the zenoh command link to the ground
//! consoles. Without this table the flight program runs no link (the arm
//! is then commanded by nothing and simply holds).
//!
//! ```toml
//! [link]
//! key_file = "link.key"          # shared HMAC key, relative to flight.toml
//! [link.transport]               # zenoh: robot id, endpoints, delay, …
//! robot = "irb120"
//! listen = ["tcp/0.0.0.0:7447"]
//! one_way_delay_s = 2.0
//! [link.loss]                    # what flight does when the link is lost
//! policy = "finish-current-then-hold"
//! [link.protocol]                # COP window, timers, heartbeats, authority
//! telemetry_rate_hz = 50.0
//! ```
//!
//! Authentication is not optional by accident: exactly one of `key_file`
//! and `development_unauthenticated = true` must be given, so a file that
//! forgets its key is refused rather than run open.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Invalid, Validate};
use crate::link::flight::FlightLinkConfig;
use crate::link::policy::LinkLossConfig;
use crate::link::transport::TransportConfig;

/// `[link]` as written.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlightLinkSection {
    /// The shared HMAC-SHA256 key (64 hex characters), relative to
    /// `flight.toml`'s directory. Ground consoles need the same file.
    pub key_file: Option<PathBuf>,
    /// Accept unauthenticated commands. For development on a closed
    /// machine only; the program says so loudly while it runs.
    pub development_unauthenticated: bool,
    /// Zenoh session settings (flight listens on `listen`).
    pub transport: TransportConfig,
    /// The link-loss policy.
    pub loss: LinkLossConfig,
    /// Protocol, heartbeat, authority and telemetry settings.
    pub protocol: FlightLinkConfig,
}

/// How the link authenticates, resolved against `flight.toml`'s directory.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LinkAuth {
    /// HMAC with the key in this file.
    KeyFile(PathBuf),
    /// No authentication (development mode).
    Unauthenticated,
}

impl FlightLinkSection {
    /// The authentication choice, with the key path made relative to
    /// `config_dir` (the directory of `flight.toml`).
    pub fn auth(&self, config_dir: &Path) -> LinkAuth {
        match &self.key_file {
            Some(p) => LinkAuth::KeyFile(config_dir.join(p)),
            None => LinkAuth::Unauthenticated,
        }
    }
}

impl Validate for FlightLinkSection {
    fn validate(&self) -> Result<(), Invalid> {
        match (&self.key_file, self.development_unauthenticated) {
            (Some(_), true) => {
                return Err(Invalid::new(
                    "development_unauthenticated",
                    "is true but key_file is also given; choose one",
                ));
            }
            (None, false) => {
                return Err(Invalid::new(
                    "key_file",
                    "missing: give the shared link key file (64 hex characters; `ptwl-flight keygen FILE` writes one), or set development_unauthenticated = true to run the link open",
                ));
            }
            (Some(p), false) if p.as_os_str().is_empty() => {
                return Err(Invalid::new("key_file", "must name a file"));
            }
            _ => {}
        }
        let prefixed = |prefix: &str, r: Result<(), Invalid>| {
            r.map_err(|e| Invalid::new(format!("{prefix}.{}", e.key), e.message))
        };
        prefixed("transport", self.transport.validate())?;
        if self.transport.listen.is_empty() {
            return Err(Invalid::new(
                "transport.listen",
                "flight listens for consoles: give at least one endpoint (tcp/0.0.0.0:7447)",
            ));
        }
        prefixed("loss", self.loss.validate())?;
        prefixed("protocol", self.protocol.validate())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::parse_toml;

    fn parse(text: &str) -> Result<FlightLinkSection, crate::config::ConfigError> {
        parse_toml::<FlightLinkSection>(text, Path::new("flight.toml"))
    }

    #[test]
    fn a_key_file_is_resolved_against_the_config_directory() {
        let s = parse("key_file = \"keys/link.key\"\n").unwrap();
        assert_eq!(
            s.auth(Path::new("/etc/ptwl")),
            LinkAuth::KeyFile(PathBuf::from("/etc/ptwl/keys/link.key"))
        );
        assert_eq!(s.protocol.telemetry_rate_hz, 50.0);
    }

    #[test]
    fn no_key_and_no_development_flag_is_refused_naming_the_key() {
        let e = parse("[transport]\nrobot = \"irb120\"\n").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("key_file"), "{e}");
        assert!(e.message.contains("development_unauthenticated"), "{e}");
    }

    #[test]
    fn both_a_key_and_the_development_flag_is_refused() {
        let e = parse("key_file = \"k\"\ndevelopment_unauthenticated = true\n").unwrap_err();
        assert_eq!(
            (e.key.as_deref(), e.line),
            (Some("development_unauthenticated"), Some(2)),
            "{e}"
        );
    }

    #[test]
    fn the_development_flag_alone_runs_open() {
        let s = parse("development_unauthenticated = true\n").unwrap();
        assert_eq!(s.auth(Path::new(".")), LinkAuth::Unauthenticated);
    }

    #[test]
    fn nested_errors_name_their_table_and_line() {
        let e = parse("key_file = \"k\"\n[loss]\npolicy = \"panic\"\n").unwrap_err();
        assert_eq!(e.line, Some(3), "{e}");
        let e =
            parse("key_file = \"k\"\n[transport]\nlisten = [\"not an endpoint\"]\n").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("transport.listen[0]"), "{e}");
        let e = parse("key_file = \"k\"\n[transport]\nlisten = []\n").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("transport.listen"), "{e}");
    }
}
