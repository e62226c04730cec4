//! A zenoh router for routed deployments: consoles and flights that do not
//! reach each other directly meet at one router, or at two routers bridged
//! over the long link (a "ground segment" and a "flight segment").
//!
//! The router is zenoh's own routing in `router` mode, opened from the
//! same crate and version the programs use, so `ptwl-ground router` needs
//! no separate `zenohd` install (a `zenohd` of the same zenoh version
//! takes the same JSON5 files). It carries frames only: it holds no key,
//! so it can neither read a command's authority nor forge one; everything
//! it forwards is still checked end to end by the link's HMAC tags and
//! COP window.
//!
//! It also listens to the key space it forwards (`ptwl/**`) and counts
//! frames by who sent them — each robot's flight (`ptwl/<robot>/down/…`)
//! and each console of each robot (`ptwl/<robot>/up/<console>/…`) — so an
//! operator sees which robots and consoles are talking through it (their
//! contents stay sealed; the router has no key). Flights and consoles are
//! the router's clients, and zenoh's stable API lists only a router's
//! peers and routers, not its clients.
//!
//! Its timeouts follow the same rule as the programs' sessions
//! ([`Timeouts::for_delay`]): a router bridged across a multi-second link
//! must wait out the handshake's two round trips.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};

use zenoh::pubsub::Subscriber;
use zenoh::{Config, Session};

use ptwl_link::settings::TlsFiles;

use crate::access::{RobotGrant, access_control_for};
use crate::config::{json_list, mutual_tls, raise_timeouts, set, zerr};
use crate::error::TransportError;

/// How a router is opened.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RouterSettings {
    /// A zenoh JSON5 file read first (`config/zenoh/router.json5` …).
    pub config_file: Option<PathBuf>,
    /// Endpoints to listen on; empty keeps the file's (or zenoh's
    /// `tcp/[::]:7447` router default).
    pub listen: Vec<String>,
    /// Routers to dial (the other segment's router); empty keeps the
    /// file's.
    pub connect: Vec<String>,
    /// The one-way delay of the slowest link this router is on, seconds.
    pub one_way_delay_s: f64,
    /// TLS with mutual authentication: the router shows this certificate
    /// (`certgen --router NAME`) and admits only peers the authority
    /// signed; every listen endpoint must then be `tls/…`.
    pub tls: Option<TlsFiles>,
    /// Access control by certificate name ([`crate::access`]): each robot's
    /// flight and consoles. Empty, every certified peer hears everything.
    /// Needs `tls`.
    pub grants: Vec<RobotGrant>,
    /// With `grants`: the certificate names of the routers this one is
    /// bridged to, trusted with every robot's keys (each enforces its own
    /// clients' grants).
    pub bridges: Vec<String>,
}

/// The zenoh configuration of a router: the file, then our endpoints,
/// `mode` = `router`, multicast scouting off, delay-derived timeouts.
pub fn router_config(s: &RouterSettings) -> Result<Config, TransportError> {
    if !s.one_way_delay_s.is_finite() || !(0.0..=3600.0).contains(&s.one_way_delay_s) {
        return Err(TransportError::Config(format!(
            "router one_way_delay_s: {} is not between 0 and 3600 s",
            s.one_way_delay_s
        )));
    }
    let mut config = match &s.config_file {
        Some(path) => Config::from_file(path).map_err(|e| zerr(&path.display().to_string(), e))?,
        None => Config::default(),
    };
    set(&mut config, "mode", "\"router\"")?;
    if !s.listen.is_empty() {
        set(&mut config, "listen/endpoints", &json_list(&s.listen))?;
    }
    if !s.connect.is_empty() {
        set(&mut config, "connect/endpoints", &json_list(&s.connect))?;
    }
    set(&mut config, "scouting/multicast/enabled", "false")?;
    if let Some(tls) = &s.tls {
        let listen = config.get_json("listen/endpoints").unwrap_or_default();
        let endpoints: Vec<String> = serde_json::from_str(&listen).unwrap_or_default();
        if let Some(plain) = endpoints.iter().find(|e| !e.starts_with("tls/")) {
            return Err(TransportError::Config(format!(
                "router listen {plain:?}: with TLS every endpoint is tls/… (a plain one beside it would let a peer in without a certificate)"
            )));
        }
        mutual_tls(&mut config, tls)?;
    }
    if !s.grants.is_empty() {
        if s.tls.is_none() {
            return Err(TransportError::Config(
                "router access control: peers are told apart by their TLS certificates; give the router's TLS files too".into(),
            ));
        }
        set(
            &mut config,
            "access_control",
            &access_control_for(&s.grants, &s.bridges).to_string(),
        )?;
    }
    raise_timeouts(&mut config, s.one_way_delay_s)?;
    Ok(config)
}

/// Who a router is connected to now.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Neighbours {
    /// Other routers (the bridged segment).
    pub routers: Vec<String>,
    /// Peers: flights and consoles.
    pub peers: Vec<String>,
}

/// Who sent a frame the router forwarded, from its key expression.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Talker {
    /// A robot's flight program (`ptwl/<robot>/down/…`).
    Flight {
        /// The robot id.
        robot: String,
    },
    /// A console of a robot (`ptwl/<robot>/up/<console>/…`).
    Console {
        /// The robot id.
        robot: String,
        /// The console's name.
        console: String,
    },
    /// Anything else under `ptwl/` (a malformed key).
    Other,
}

impl Talker {
    /// Who publishes on `key`.
    pub fn of_key(key: &str) -> Talker {
        let parts: Vec<&str> = key.split('/').collect();
        match parts.as_slice() {
            ["ptwl", robot, "down", _, ..] if !robot.is_empty() => Talker::Flight {
                robot: (*robot).to_owned(),
            },
            ["ptwl", robot, "up", console, _, ..] if !robot.is_empty() && !console.is_empty() => {
                Talker::Console {
                    robot: (*robot).to_owned(),
                    console: (*console).to_owned(),
                }
            }
            _ => Talker::Other,
        }
    }
}

impl std::fmt::Display for Talker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Talker::Flight { robot } => write!(f, "flight of {robot}"),
            Talker::Console { robot, console } => write!(f, "console {console} of {robot}"),
            Talker::Other => f.write_str("malformed ptwl/ keys"),
        }
    }
}

/// Frames forwarded, by sender.
pub type Traffic = BTreeMap<Talker, u64>;

/// A running router; it stops when closed or dropped.
pub struct Router {
    session: Session,
    listen: String,
    traffic: Arc<Mutex<Traffic>>,
    _watch: Subscriber<()>,
}

impl Router {
    /// Opens the router.
    pub async fn start(settings: &RouterSettings) -> Result<Router, TransportError> {
        let config = router_config(settings)?;
        let listen = config
            .get_json("listen/endpoints")
            .unwrap_or_else(|_| "[]".into());
        let session = zenoh::open(config)
            .await
            .map_err(|e| TransportError::Zenoh(format!("opening the router: {e}")))?;
        let traffic: Arc<Mutex<Traffic>> = Arc::default();
        let sink = traffic.clone();
        let watch = session
            .declare_subscriber("ptwl/**")
            .callback(move |sample| {
                let who = Talker::of_key(sample.key_expr().as_str());
                *sink
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .entry(who)
                    .or_default() += 1;
            })
            .await
            .map_err(|e| TransportError::Zenoh(format!("watching ptwl/**: {e}")))?;
        Ok(Router {
            session,
            listen,
            traffic,
            _watch: watch,
        })
    }

    /// Frames forwarded so far, by sender.
    pub fn traffic(&self) -> Traffic {
        self.traffic
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// The router's zenoh id.
    pub fn zid(&self) -> String {
        self.session.zid().to_string()
    }

    /// The endpoints it was told to listen on (JSON, as configured).
    pub fn listen(&self) -> &str {
        &self.listen
    }

    /// Its current neighbours, sorted.
    pub async fn neighbours(&self) -> Neighbours {
        let info = self.session.info();
        let mut routers: Vec<String> = info.routers_zid().await.map(|z| z.to_string()).collect();
        let mut peers: Vec<String> = info.peers_zid().await.map(|z| z.to_string()).collect();
        routers.sort();
        peers.sort();
        Neighbours { routers, peers }
    }

    /// Closes every session through it.
    pub async fn close(self) -> Result<(), TransportError> {
        self.session
            .close()
            .await
            .map_err(|e| TransportError::Zenoh(format!("closing the router: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_router_is_a_router_that_does_not_scout_and_waits_out_the_delay() {
        let c = router_config(&RouterSettings {
            listen: vec!["tcp/127.0.0.1:17448".into()],
            connect: vec!["tcp/127.0.0.1:17449".into()],
            one_way_delay_s: 2.0,
            ..RouterSettings::default()
        })
        .unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"router\"");
        assert!(c.get_json("listen/endpoints").unwrap().contains("17448"));
        assert!(c.get_json("connect/endpoints").unwrap().contains("17449"));
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(
            c.get_json("transport/unicast/open_timeout").unwrap(),
            "22000"
        );
    }

    /// Every shipped `config/zenoh/` file opens as what it says it is: a
    /// router file as a router, the others as either program's session.
    #[test]
    fn every_shipped_zenoh_file_builds_its_session() {
        use crate::config::{Role, TransportConfig, session_config};
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/zenoh");
        let mut names = Vec::new();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            assert!(
                name.ends_with(".json5"),
                "{name}: only zenoh JSON5 files here"
            );
            let file = Config::from_file(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            if file.get_json("mode").unwrap() == "\"router\"" {
                let c = router_config(&RouterSettings {
                    config_file: Some(path.clone()),
                    ..RouterSettings::default()
                })
                .unwrap_or_else(|e| panic!("{name}: {e}"));
                assert!(
                    c.get_json("listen/endpoints")
                        .unwrap()
                        .contains("127.0.0.1")
                );
            } else {
                let t = TransportConfig {
                    listen: vec![],
                    connect: vec![],
                    zenoh_config: Some(path.clone()),
                    ..TransportConfig::default()
                };
                for role in [Role::Flight, Role::Ground] {
                    let c = session_config(&t, role).unwrap_or_else(|e| panic!("{name}: {e}"));
                    assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
                    if name.contains("via-router") {
                        assert_eq!(c.get_json("mode").unwrap(), "\"client\"", "{name}");
                        assert_eq!(c.get_json("listen/endpoints").unwrap(), "[]", "{name}");
                    } else {
                        assert_eq!(c.get_json("mode").unwrap(), "\"peer\"", "{name}");
                    }
                }
            }
            names.push(name);
        }
        names.sort();
        assert_eq!(
            names,
            [
                "console-via-router.json5",
                "flight-segment-router.json5",
                "flight-via-router.json5",
                "ground-segment-router.json5",
                "peer.json5",
                "router.json5",
            ]
        );
    }

    #[test]
    fn a_key_names_its_sender() {
        assert_eq!(
            Talker::of_key("ptwl/irb120/down/all/tm"),
            Talker::Flight {
                robot: "irb120".into()
            }
        );
        assert_eq!(
            Talker::of_key("ptwl/irb120/down/to/ops/evt"),
            Talker::Flight {
                robot: "irb120".into()
            }
        );
        assert_eq!(
            Talker::of_key("ptwl/arm-b/up/ops-2/cmd"),
            Talker::Console {
                robot: "arm-b".into(),
                console: "ops-2".into()
            }
        );
        for bad in [
            "ptwl",
            "ptwl//down/all",
            "ptwl/x/up/ops",
            "ptwl/x/sideways/y/z",
        ] {
            assert_eq!(Talker::of_key(bad), Talker::Other, "{bad}");
        }
    }

    #[test]
    fn a_bad_endpoint_or_delay_is_refused_with_its_name() {
        let e = router_config(&RouterSettings {
            listen: vec!["nonsense".into()],
            ..RouterSettings::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("listen/endpoints"), "{e}");
        let e = router_config(&RouterSettings {
            one_way_delay_s: f64::NAN,
            ..RouterSettings::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("one_way_delay_s"), "{e}");
    }

    #[test]
    fn a_tls_router_listens_only_in_tls_and_access_control_needs_it() {
        let tls = TlsFiles::in_dir(std::path::Path::new("/nonexistent"), "hub");
        let e = router_config(&RouterSettings {
            listen: vec!["tcp/127.0.0.1:17448".into()],
            tls: Some(tls),
            ..RouterSettings::default()
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("tcp/127.0.0.1:17448") && e.contains("tls/"),
            "{e}"
        );
        let e = router_config(&RouterSettings {
            grants: vec![RobotGrant::parse("arm-a=flight-a:ops-1").unwrap()],
            ..RouterSettings::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("TLS"), "{e}");
    }
}
