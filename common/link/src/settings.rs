//! `[link]` of `flight.toml`: the zenoh command link to the ground
//! consoles. Without this table the flight program runs no link (the arm
//! is then commanded by nothing and simply holds).
//!
//! ```toml
//! [link]
//! key_file = "link.key"          # shared HMAC key, relative to flight.toml
//! [link.transport]               # zenoh: robot id, endpoints, delay, …
//! robot = "irb120"
//! listen = ["tcp/127.0.0.1:7447"]
//! one_way_delay_s = 2.0
//! [link.loss]                    # what flight does when the link is lost
//! policy = "finish-current-then-hold"
//! [link.protocol]                # COP window, timers, heartbeats, authority
//! telemetry_rate_hz = 50.0       # samples per second
//! telemetry_batch_s = 0.2        # how long samples wait to share a frame
//! ```
//!
//! `preset = "lunar"` in `[link]` takes the telemetry rate and batch period
//! from that preset's `[lunar.telemetry]` in `links.toml` beside
//! `flight.toml` (see [`crate::profile`]), over `[link.protocol]`'s.
//!
//! Authentication is not optional by accident: exactly one of `key_file`
//! and `development_unauthenticated = true` must be given, so a file that
//! forgets its key is refused rather than run open.
//!
//! The transport settings ([`TransportConfig`], `[link.transport]`) live
//! here, beside the protocol's, so that `check-config` validates a whole
//! `flight.toml` without a zenoh build; the zenoh driver
//! (`ptwl-link-zenoh`) turns them into a session. Endpoints are checked
//! for their shape here and parsed for real by zenoh when the session
//! opens.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::flight::FlightLinkConfig;
use crate::ids::ConsoleId;
use crate::policy::LinkLossConfig;
use crate::profile::LinkPresets;

/// Kept at the path they had when they lived here; they are
/// [`crate::ids`]'s, beside the console names that share their rule.
pub use crate::ids::{InvalidRobotId, RobotId};
use ptwl_common::config::{Invalid, Validate, check_range};

/// The `[link.transport]` settings both programs read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TransportConfig {
    /// Robot id: every key expression starts `ptwl/<robot>/`.
    pub robot: String,
    /// Zenoh endpoints flight listens on. The default is the loopback
    /// (`tcp/127.0.0.1:7447`): serving every interface in plain TCP is
    /// something a config says explicitly (`tcp/0.0.0.0:7447`), never a
    /// default. Empty when flight dials a router named in `zenoh_config`.
    pub listen: Vec<String>,
    /// Zenoh endpoints ground dials (flight's address).
    pub connect: Vec<String>,
    /// The real link's one-way delay, seconds, from which zenoh's timeouts
    /// are derived. Emulated delay (the link emulator) happens above zenoh
    /// and needs no allowance here.
    pub one_way_delay_s: f64,
    /// Multicast scouting; off, since both ends know their endpoints.
    pub multicast_scouting: bool,
    /// A zenoh JSON5 configuration merged under these settings (routers,
    /// access control, anything else zenoh offers); in `flight.toml`,
    /// relative to that file.
    pub zenoh_config: Option<PathBuf>,
    /// TLS with mutual authentication (`[link.transport.tls]`): when given,
    /// every endpoint is `tls/…` and a peer must show a certificate signed
    /// by `ca`. In `flight.toml`, paths are relative to that file.
    pub tls: Option<TlsFiles>,
    /// Flight only: the consoles it serves, by the common names of their
    /// TLS certificates (`ptwl-flight certgen --console NAME`). Given, the
    /// flight's zenoh session grants each of them exactly its own keys
    /// (zenoh access control, [`TransportConfig::validate`] requires TLS):
    /// a console may subscribe to `down/all/*` and `down/to/<itself>/*`
    /// only, and any other peer, certified or not, hears nothing. Not
    /// given, every certified console may read every frame.
    pub consoles: Option<Vec<String>>,
}

/// The three PEM files of one end of a TLS link, as `ptwl-flight certgen`
/// writes them: the authority both ends trust, and this end's certificate
/// and private key.
///
/// Both ends check the other (mutual TLS): flight refuses a console whose
/// certificate the authority did not sign, and a console refuses a flight
/// whose certificate does not name the host it dialled.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsFiles {
    /// The certificate authority (PEM) whose signature a peer must show.
    pub ca: PathBuf,
    /// This end's certificate (PEM), signed by `ca`.
    pub certificate: PathBuf,
    /// This end's private key (PEM). Keep it readable by this program only.
    pub private_key: PathBuf,
}

impl TlsFiles {
    /// The authority file in a `certgen` folder.
    pub const CA_FILE: &'static str = "ca.pem";

    /// The files `certgen` wrote into `dir` for the end called `name`
    /// (`flight`, or a console's id): `ca.pem`, `NAME.pem`, `NAME.key`.
    pub fn in_dir(dir: &Path, name: &str) -> Self {
        Self {
            ca: dir.join(Self::CA_FILE),
            certificate: dir.join(format!("{name}.pem")),
            private_key: dir.join(format!("{name}.key")),
        }
    }

    /// The same files with relative paths taken from `dir`.
    pub fn relative_to(&self, dir: &Path) -> Self {
        Self {
            ca: dir.join(&self.ca),
            certificate: dir.join(&self.certificate),
            private_key: dir.join(&self.private_key),
        }
    }

    /// Each file with the key that names it, for checks and messages.
    pub fn named(&self) -> [(&'static str, &Path); 3] {
        [
            ("ca", &self.ca),
            ("certificate", &self.certificate),
            ("private_key", &self.private_key),
        ]
    }
}

impl Validate for TlsFiles {
    fn validate(&self) -> Result<(), Invalid> {
        for (key, path) in self.named() {
            if path.as_os_str().is_empty() {
                return Err(Invalid::new(key, "must name a PEM file"));
            }
        }
        Ok(())
    }
}

/// Endpoints of TLS, as zenoh names them.
const TLS_PROTOCOL: &str = "tls";

fn protocol(endpoint: &str) -> &str {
    endpoint.split_once('/').map_or("", |(p, _)| p)
}

/// With TLS configured, each endpoint of `list` (`key` in the file) must
/// be a TLS one (a plain listener beside it would let a peer in without a
/// certificate; a plain dial would skip TLS); `files_only` checks only
/// that a TLS endpoint has its files from somewhere: `tls` or the zenoh
/// file.
fn check_tls_endpoints(
    cfg: &TransportConfig,
    key: &str,
    list: &[String],
    files_only: bool,
) -> Result<(), Invalid> {
    for (i, e) in list.iter().enumerate() {
        let tls = protocol(e) == TLS_PROTOCOL;
        if cfg.tls.is_some() && !tls && !files_only {
            return Err(Invalid::new(
                format!("{key}[{i}]"),
                format!(
                    "{e:?}: TLS is on ([link.transport.tls], or --tls), so every endpoint is TLS: write tls/{}",
                    e.split_once('/').map_or(e.as_str(), |(_, a)| a)
                ),
            ));
        }
        if tls && cfg.tls.is_none() && cfg.zenoh_config.is_none() {
            return Err(Invalid::new(
                format!("{key}[{i}]"),
                format!(
                    "{e:?}: a TLS endpoint needs [link.transport.tls] (ca, certificate, private_key; `ptwl-flight certgen DIR` writes them)"
                ),
            ));
        }
    }
    Ok(())
}

impl Default for TransportConfig {
    fn default() -> Self {
        Self {
            robot: "irb120".into(),
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: vec!["tcp/127.0.0.1:7447".into()],
            one_way_delay_s: 2.0,
            multicast_scouting: false,
            zenoh_config: None,
            tls: None,
            consoles: None,
        }
    }
}

impl TransportConfig {
    /// The robot id, checked.
    pub fn robot_id(&self) -> Result<RobotId, InvalidRobotId> {
        RobotId::new(self.robot.clone())
    }

    /// With TLS on, every endpoint a console dials is a TLS one.
    pub fn check_dial_tls(&self) -> Result<(), Invalid> {
        check_tls_endpoints(self, "connect", &self.connect, false)
    }
}

/// `consoles`: console ids, none twice, at least one, and TLS on (the
/// list is enforced on certificates' common names; without TLS a peer
/// has none).
fn check_consoles(consoles: &[String], tls: bool) -> Result<(), Invalid> {
    if !tls {
        return Err(Invalid::new(
            "consoles",
            "consoles are told apart by their TLS certificates: add [link.transport.tls] (or leave consoles out in the lab)",
        ));
    }
    if consoles.is_empty() {
        return Err(Invalid::new(
            "consoles",
            "an empty list would lock every console out: name at least one",
        ));
    }
    for (i, c) in consoles.iter().enumerate() {
        ConsoleId::new(c.clone())
            .map_err(|e| Invalid::new(format!("consoles[{i}]"), e.to_string()))?;
        if consoles[..i].contains(c) {
            return Err(Invalid::new(
                format!("consoles[{i}]"),
                format!("{c:?} is listed twice"),
            ));
        }
    }
    Ok(())
}

/// Checks each endpoint's shape, `PROTOCOL/ADDRESS[?METADATA][#CONFIG]`
/// as zenoh writes them (`tcp/0.0.0.0:7447`, `tls/flight.lab:7447`), so a
/// typo is reported at its line here rather than when the session opens;
/// the driver's zenoh parse is the final word on the address itself.
fn check_endpoints(key: &str, list: &[String]) -> Result<(), Invalid> {
    for (i, e) in list.iter().enumerate() {
        endpoint_shape(e)
            .map_err(|why| Invalid::new(format!("{key}[{i}]"), format!("{e:?}: {why}")))?;
    }
    Ok(())
}

fn endpoint_shape(e: &str) -> Result<(), &'static str> {
    let Some((protocol, rest)) = e.split_once('/') else {
        return Err("an endpoint is PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447");
    };
    if protocol.is_empty()
        || !protocol
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
    {
        return Err("the protocol before '/' must be a name such as tcp, udp, tls or quic");
    }
    let address = rest.split(['?', '#']).next().unwrap_or("");
    if address.is_empty() {
        return Err("the address after the protocol is empty");
    }
    Ok(())
}

impl Validate for TransportConfig {
    fn validate(&self) -> Result<(), Invalid> {
        RobotId::new(self.robot.clone()).map_err(|e| Invalid::new("robot", e.to_string()))?;
        check_endpoints("listen", &self.listen)?;
        check_endpoints("connect", &self.connect)?;
        if let Some(tls) = &self.tls {
            tls.validate().map_err(|e| e.under("tls"))?;
        }
        // Flight listens, ground dials, and both read these settings: the
        // listeners are checked here (a flight.toml is refused at its
        // line), the dialled endpoints when a console opens its session
        // ([`TransportConfig::check_dial_tls`]), since flight's file keeps
        // the lab default for `connect`, which it never dials.
        check_tls_endpoints(self, "listen", &self.listen, false)?;
        check_tls_endpoints(self, "connect", &self.connect, true)?;
        if let Some(consoles) = &self.consoles {
            check_consoles(consoles, self.tls.is_some())?;
        }
        check_range("one_way_delay_s", self.one_way_delay_s, 0.0, 3600.0)
    }
}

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
    /// A link preset of `links.toml` (beside `flight.toml`) whose
    /// `telemetry` table sets the telemetry rate and batch period.
    pub preset: Option<String>,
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
    /// The presets file a `preset` names a table of.
    pub const PRESETS_FILE: &'static str = "links.toml";

    /// `protocol` with the telemetry of the named preset, if any, read from
    /// [`PRESETS_FILE`](Self::PRESETS_FILE) in `config_dir`. The error
    /// names the file and key at fault.
    pub fn resolved_protocol(&self, config_dir: &Path) -> Result<FlightLinkConfig, String> {
        let mut protocol = self.protocol.clone();
        let Some(name) = &self.preset else {
            return Ok(protocol);
        };
        let path = config_dir.join(Self::PRESETS_FILE);
        let presets = LinkPresets::load(&path).map_err(|e| format!("link.preset: {e}"))?;
        let profile = presets.get(name).ok_or_else(|| {
            format!(
                "link.preset: no preset {name:?} in {} (known: {})",
                path.display(),
                presets.names().collect::<Vec<_>>().join(", ")
            )
        })?;
        if let Some(t) = profile.telemetry {
            protocol.telemetry_rate_hz = t.rate_hz;
            protocol.telemetry_batch_s = t.batch_s;
        }
        Ok(protocol)
    }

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
        self.transport
            .validate()
            .map_err(|e| e.under("transport"))?;
        if self.transport.listen.is_empty() && self.transport.zenoh_config.is_none() {
            return Err(Invalid::new(
                "transport.listen",
                "flight listens for consoles: give at least one endpoint (tcp/127.0.0.1:7447), or a zenoh_config whose connect names the router flight dials",
            ));
        }
        self.loss.validate().map_err(|e| e.under("loss"))?;
        if self.preset.as_deref().is_some_and(|p| {
            p.is_empty()
                || !p
                    .bytes()
                    .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        }) {
            return Err(Invalid::new(
                "preset",
                "must be a preset name of links.toml (lower-case kebab-case, e.g. \"lunar\")",
            ));
        }
        self.protocol.validate().map_err(|e| e.under("protocol"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptwl_common::config::parse_toml;

    fn parse(text: &str) -> Result<FlightLinkSection, ptwl_common::config::ConfigError> {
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
    fn a_preset_sets_the_telemetry_and_a_wrong_one_is_named() {
        let dir = std::env::temp_dir().join(format!("ptwl-preset-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join(FlightLinkSection::PRESETS_FILE),
            "[slow]\ndelay_s = 1.0\n[slow.telemetry]\nrate_hz = 5.0\nbatch_s = 2.0\n[fast]\ndelay_s = 0.0\n",
        )
        .unwrap();
        let s = parse("key_file = \"k\"\npreset = \"slow\"\n").unwrap();
        let p = s.resolved_protocol(&dir).unwrap();
        assert_eq!((p.telemetry_rate_hz, p.telemetry_batch_s), (5.0, 2.0));
        let s = parse("key_file = \"k\"\npreset = \"fast\"\n").unwrap();
        let p = s.resolved_protocol(&dir).unwrap();
        assert_eq!(
            (p.telemetry_rate_hz, p.telemetry_batch_s),
            (50.0, 0.2),
            "no telemetry table"
        );
        let s = parse("key_file = \"k\"\npreset = \"mars\"\n").unwrap();
        let e = s.resolved_protocol(&dir).unwrap_err();
        assert!(
            e.contains("no preset \"mars\"") && e.contains("fast, slow"),
            "{e}"
        );
        let e = parse("key_file = \"k\"\npreset = \"Lunar 2\"\n").unwrap_err();
        assert_eq!((e.key.as_deref(), e.line), (Some("preset"), Some(2)), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_shipped_presets_give_lunar_less_telemetry() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let s = parse("key_file = \"k\"\npreset = \"lunar\"\n").unwrap();
        let p = s.resolved_protocol(&dir).unwrap();
        assert!(
            p.telemetry_rate_hz < 50.0 && p.telemetry_batch_s > 0.2,
            "{p:?}"
        );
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
        // Routed: flight dials the router its zenoh file names.
        let s = parse(
            "key_file = \"k\"\n[transport]\nlisten = []\nzenoh_config = \"zenoh/flight-via-router.json5\"\n",
        )
        .unwrap();
        assert!(s.transport.listen.is_empty());
    }

    #[test]
    fn tls_files_make_every_endpoint_tls_and_are_resolved_against_the_config() {
        let text = "key_file = \"k\"\n[transport]\nlisten = [\"tls/127.0.0.1:7447\"]\n[transport.tls]\nca = \"certs/ca.pem\"\ncertificate = \"certs/flight.pem\"\nprivate_key = \"certs/flight.key\"\n";
        let s = parse(text).unwrap();
        let tls = s
            .transport
            .tls
            .as_ref()
            .unwrap()
            .relative_to(Path::new("/etc/ptwl"));
        assert_eq!(
            tls,
            TlsFiles::in_dir(Path::new("/etc/ptwl/certs"), "flight")
        );
        // A plain endpoint beside TLS would let a peer in without a certificate.
        let e = parse(&text.replace("tls/127", "tcp/127")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("transport.listen[0]"), "{e}");
        assert!(e.message.contains("write tls/127.0.0.1:7447"), "{e}");
        // Flight never dials, so its file's lab default `connect` stands;
        // a console dialling plain TCP with TLS on is refused at its open.
        let mut dialler = s.transport.clone();
        assert_eq!(dialler.connect, ["tcp/127.0.0.1:7447"]);
        let e = dialler.check_dial_tls().unwrap_err();
        assert_eq!(e.key, "connect[0]", "{e:?}");
        dialler.connect = vec!["tls/flight.lab:7447".into()];
        dialler.check_dial_tls().unwrap();
        // A TLS endpoint with no files anywhere.
        let e = parse("key_file = \"k\"\n[transport]\nconnect = [\"tls/flight.lab:7447\"]\n")
            .unwrap_err();
        assert_eq!(e.key.as_deref(), Some("transport.connect[0]"), "{e}");
        assert!(e.message.contains("certgen"), "{e}");
        let e = parse(&text.replace("ca = \"certs/ca.pem\"", "ca = \"\"")).unwrap_err();
        assert_eq!(
            (e.key.as_deref(), e.line),
            (Some("transport.tls.ca"), Some(5)),
            "{e}"
        );
        let e = parse(&text.replace("private_key", "key")).unwrap_err();
        assert!(e.message.contains("unknown field"), "{e}");
    }

    #[test]
    fn the_consoles_flight_serves_are_ids_listed_once_and_need_tls() {
        let tls = "[transport.tls]\nca = \"certs/ca.pem\"\ncertificate = \"certs/flight.pem\"\nprivate_key = \"certs/flight.key\"\n";
        let with = |consoles: &str| {
            format!(
                "key_file = \"k\"\n[transport]\nlisten = [\"tls/127.0.0.1:7447\"]\nconsoles = {consoles}\n{tls}"
            )
        };
        let s = parse(&with("[\"ops-1\", \"ops-2\"]")).unwrap();
        assert_eq!(
            s.transport.consoles.as_deref(),
            Some(&["ops-1".to_string(), "ops-2".to_string()][..])
        );
        for (consoles, key, says) in [
            ("[]", "transport.consoles", "at least one"),
            ("[\"ops-1\", \"ops 2\"]", "transport.consoles[1]", "ops 2"),
            ("[\"ops-1\", \"ops-1\"]", "transport.consoles[1]", "twice"),
        ] {
            let e = parse(&with(consoles)).unwrap_err();
            assert_eq!(e.key.as_deref(), Some(key), "{consoles}: {e}");
            assert_eq!(e.line, Some(4), "{consoles}: {e}");
            assert!(e.message.contains(says), "{consoles}: {e}");
        }
        let e = parse("key_file = \"k\"\n[transport]\nconsoles = [\"ops-1\"]\n").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("transport.consoles"), "{e}");
        assert!(e.message.contains("[link.transport.tls]"), "{e}");
    }
}
