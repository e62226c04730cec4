//! The zenoh session each program opens, from our own small config section
//! plus an optional zenoh JSON5 file.
//!
//! Our settings ([`TransportConfig`]) say which robot, where flight listens,
//! where ground dials, and the real link's one-way delay. From them
//! [`session_config`] builds a zenoh [`Config`]:
//!
//! - `mode` = `peer`: no router is needed between the two programs. A
//!   JSON5 file may say `client` instead, for a deployment through zenoh
//!   routers (`config/zenoh/`): a router forwards between its clients,
//!   while the peers of one router are expected to reach each other
//!   directly. A client listens nowhere and dials the file's `connect`
//!   (or ours); `router` is refused;
//! - flight `listen`s on its endpoints and dials nobody (through a router,
//!   both dial the router); ground `connect`s to flight (or its router)
//!   and listens nowhere, so only one side ever dials (mutual
//!   dialling can split a session, eclipse-zenoh/zenoh#2806). Zenoh itself
//!   re-dials a configured `connect` endpoint whenever the session drops,
//!   which is how ground finds a restarted flight;
//! - `scouting/multicast/enabled` = `false` unless asked: a spacecraft link
//!   is not a LAN, and tests on one host must not find each other;
//! - timeouts derived from the one-way delay ([`Timeouts::for_delay`]) so
//!   the handshake (two round trips), interest propagation and queries
//!   complete over a multi-second link instead of failing at zenoh's 10 s
//!   defaults beyond ~2.5 s one way.
//!
//! The JSON5 file (`zenoh_config`) is read first and our keys are written
//! over it, so it can add anything we do not set: routers to connect to,
//! access control, interfaces. Where it sets a timeout *longer* than ours
//! its value stands; a shorter one is raised to ours (a file cannot make
//! the link fail to open). Endpoint lists given in our section replace the
//! file's; left empty, the file's lists stand.
//!
//! TLS is ours to set (`tls`): always mutual, from the files `ptwl-flight
//! certgen` writes (see [`mutual_tls`]). So is flight's access control when
//! `consoles` names the consoles it serves ([`crate::access`]).

use std::path::Path;

use ptwl_common::config::Validate;
use ptwl_link::ids::ConsoleId;
use ptwl_link::settings::TlsFiles;
use zenoh::Config;

use crate::access::access_control;
use crate::error::TransportError;
use crate::keys::Keys;
pub use ptwl_link::settings::TransportConfig;

/// Which program opens the session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Listens; never dials.
    Flight,
    /// Dials flight; never listens.
    Ground,
}

/// Zenoh timeouts for a link of a given one-way delay, milliseconds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Timeouts {
    /// `transport/unicast/open_timeout`: the dialler's handshake.
    pub open_ms: u64,
    /// `transport/unicast/accept_timeout`: the listener's handshake.
    pub accept_ms: u64,
    /// `routing/interests/timeout`: waiting for a peer's declarations.
    pub interests_ms: u64,
    /// `queries_default_timeout`.
    pub queries_ms: u64,
    /// `transport/link/tx/lease`: silence after which zenoh drops a peer.
    pub lease_ms: u64,
}

impl Timeouts {
    /// Zenoh's own defaults (10 s each), the floor for every value.
    pub const DEFAULT_MS: u64 = 10_000;

    /// The handshake is two round trips (four one-way delays); every
    /// exchange timeout is the 10 s default plus 6 × the delay (the four
    /// legs and 50 % margin). The lease is the default plus two one-way
    /// delays: a constant delay does not stretch the silence between
    /// keep-alives, so only jitter and start-up need an allowance — and a
    /// short lease lets zenoh notice a dead peer (our heartbeats report
    /// blackouts independently).
    pub fn for_delay(one_way_s: f64) -> Self {
        let d_ms = (one_way_s.max(0.0) * 1000.0).ceil() as u64;
        let exchange = Self::DEFAULT_MS + 6 * d_ms;
        Self {
            open_ms: exchange,
            accept_ms: exchange,
            interests_ms: exchange,
            queries_ms: exchange,
            lease_ms: Self::DEFAULT_MS + 2 * d_ms,
        }
    }

    fn entries(&self) -> [(&'static str, u64); 5] {
        [
            ("transport/unicast/open_timeout", self.open_ms),
            ("transport/unicast/accept_timeout", self.accept_ms),
            ("routing/interests/timeout", self.interests_ms),
            ("queries_default_timeout", self.queries_ms),
            ("transport/link/tx/lease", self.lease_ms),
        ]
    }
}

pub(crate) fn zerr(what: &str, e: impl std::fmt::Display) -> TransportError {
    TransportError::Config(format!("{what}: {e}"))
}

pub(crate) fn json_list(list: &[String]) -> String {
    let quoted: Vec<String> = list.iter().map(|e| format!("{e:?}")).collect();
    format!("[{}]", quoted.join(","))
}

pub(crate) fn set(config: &mut Config, key: &str, json: &str) -> Result<(), TransportError> {
    config
        .insert_json5(key, json)
        .map_err(|e| zerr(&format!("setting {key} = {json}"), e))
}

/// The number a config key holds now, if it holds one.
fn current_ms(config: &Config, key: &str) -> Option<u64> {
    config.get_json(key).ok()?.trim().parse().ok()
}

/// The zenoh session configuration for `role` (see the module docs for
/// what is set and how the JSON5 file merges).
pub fn session_config(cfg: &TransportConfig, role: Role) -> Result<Config, TransportError> {
    cfg.validate()
        .map_err(|e| TransportError::Config(e.to_string()))?;
    let mut config = match &cfg.zenoh_config {
        Some(path) => Config::from_file(path).map_err(|e| zerr(&path.display().to_string(), e))?,
        None => Config::default(),
    };
    let default_listen = Config::default().get_json("listen/endpoints").ok();
    let client = match config.get_json("mode").ok().as_deref() {
        Some("\"client\"") => true,
        Some("\"router\"") => {
            return Err(TransportError::Config(
                "mode \"router\": flight and consoles are a router's peers or clients, not routers; run the router on its own (`ptwl-ground router`)".into(),
            ));
        }
        _ => false,
    };
    if client {
        // A client dials its router and listens nowhere.
        if role == Role::Flight && !cfg.listen.is_empty() {
            return Err(TransportError::Config(format!(
                "listen {:?}: flight is a client of its router (mode \"client\" in the zenoh file), which dials and never listens; set listen = []",
                cfg.listen
            )));
        }
        set(&mut config, "listen/endpoints", "[]")?;
    } else {
        set(&mut config, "mode", "\"peer\"")?;
    }
    match role {
        Role::Flight => {
            if !cfg.listen.is_empty() {
                set(&mut config, "listen/endpoints", &json_list(&cfg.listen))?;
            }
            if let Some(consoles) = &cfg.consoles {
                if client {
                    return Err(TransportError::Config(
                        "consoles: through a router, flight's session sees only the router, so the router enforces access (`ptwl-ground router --tls DIR --grant ROBOT=FLIGHT:CONSOLE,…`); leave consoles out here".into(),
                    ));
                }
                let robot = cfg
                    .robot_id()
                    .map_err(|e| TransportError::Config(e.to_string()))?;
                let consoles = consoles
                    .iter()
                    .map(|c| ConsoleId::new(c.clone()))
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|e| TransportError::Config(format!("consoles: {e}")))?;
                let acl = access_control(&Keys::new(&robot), &consoles);
                set(&mut config, "access_control", &acl.to_string())?;
            }
        }
        Role::Ground => {
            cfg.check_dial_tls()
                .map_err(|e| TransportError::Config(e.to_string()))?;
            if !cfg.connect.is_empty() {
                set(&mut config, "connect/endpoints", &json_list(&cfg.connect))?;
            }
            // Ground never listens unless the JSON5 file explicitly says so.
            if config.get_json("listen/endpoints").ok() == default_listen {
                set(&mut config, "listen/endpoints", "[]")?;
            }
        }
    }
    let multicast = if cfg.multicast_scouting {
        "true"
    } else {
        "false"
    };
    set(&mut config, "scouting/multicast/enabled", multicast)?;
    if let Some(tls) = &cfg.tls {
        mutual_tls(&mut config, tls)?;
    }
    raise_timeouts(&mut config, cfg.one_way_delay_s)?;
    Ok(config)
}

/// Mutual TLS from one end's three files: this end shows its certificate
/// whether it listens or dials, trusts only `ca`, and a dialler checks
/// that the listener's certificate names the host it dialled.
///
/// Each file is opened here, so a missing or unreadable one is reported
/// with its key before zenoh tries (zenoh would only say that a listener
/// or dialler could not be made).
pub(crate) fn mutual_tls(config: &mut Config, tls: &TlsFiles) -> Result<(), TransportError> {
    let path_of = |key: &str, path: &Path| -> Result<String, TransportError> {
        std::fs::File::open(path)
            .map_err(|e| TransportError::Config(format!("tls.{key} {}: {e}", path.display())))?;
        path.to_str().map(|p| format!("{p:?}")).ok_or_else(|| {
            TransportError::Config(format!("tls.{key} {}: not UTF-8", path.display()))
        })
    };
    let ca = path_of("ca", &tls.ca)?;
    let certificate = path_of("certificate", &tls.certificate)?;
    let key = path_of("private_key", &tls.private_key)?;
    for (name, value) in [
        ("root_ca_certificate", ca.as_str()),
        ("listen_certificate", certificate.as_str()),
        ("listen_private_key", key.as_str()),
        ("connect_certificate", certificate.as_str()),
        ("connect_private_key", key.as_str()),
        ("enable_mtls", "true"),
        ("verify_name_on_connect", "true"),
    ] {
        set(config, &format!("transport/link/tls/{name}"), value)?;
    }
    Ok(())
}

/// Sets every exchange timeout and the lease to at least what a link of
/// `one_way_delay_s` needs ([`Timeouts::for_delay`]); a longer value
/// already in `config` stands.
pub(crate) fn raise_timeouts(
    config: &mut Config,
    one_way_delay_s: f64,
) -> Result<(), TransportError> {
    for (key, ms) in Timeouts::for_delay(one_way_delay_s).entries() {
        let value = current_ms(config, key).map_or(ms, |have| have.max(ms));
        set(config, key, &value.to_string())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn get(c: &Config, key: &str) -> String {
        c.get_json(key).unwrap()
    }

    #[test]
    fn a_file_may_make_a_program_a_client_of_its_router_but_never_a_router() {
        let dir = std::env::temp_dir().join(format!("ptwl-zenoh-mode-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let client = dir.join("client.json5");
        std::fs::write(
            &client,
            r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:17450"] } }"#,
        )
        .unwrap();
        let routed = TransportConfig {
            listen: vec![],
            connect: vec![],
            zenoh_config: Some(client.clone()),
            ..TransportConfig::default()
        };
        for role in [Role::Flight, Role::Ground] {
            let c = session_config(&routed, role).unwrap();
            assert_eq!(get(&c, "mode"), "\"client\"");
            assert_eq!(get(&c, "listen/endpoints"), "[]");
            assert!(get(&c, "connect/endpoints").contains("17450"));
        }
        let listening = TransportConfig {
            listen: vec!["tcp/127.0.0.1:17451".into()],
            ..routed.clone()
        };
        let e = session_config(&listening, Role::Flight)
            .unwrap_err()
            .to_string();
        assert!(e.contains("listen = []"), "{e}");
        // Behind a router flight's session sees only the router, so a
        // console list there would grant nothing: refused, pointing at the
        // router's file.
        let listed = TransportConfig {
            consoles: Some(vec!["ops-1".into()]),
            tls: Some(TlsFiles::in_dir(&dir, "flight")),
            ..routed.clone()
        };
        let e = session_config(&listed, Role::Flight)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--grant"), "{e}");
        let router = dir.join("router.json5");
        std::fs::write(&router, r#"{ mode: "router" }"#).unwrap();
        let e = session_config(
            &TransportConfig {
                zenoh_config: Some(router),
                ..routed
            },
            Role::Ground,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("ptwl-ground router"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn timeouts_exceed_four_one_way_delays() {
        for d in [0.0, 0.3, 1.4, 2.0, 2.5, 10.0, 600.0] {
            let t = Timeouts::for_delay(d);
            let four = (4.0 * d * 1000.0) as u64;
            for (key, ms) in t.entries() {
                assert!(ms >= Timeouts::DEFAULT_MS, "{key} {ms} at {d}");
                if key != "transport/link/tx/lease" {
                    assert!(ms > four + 5_000, "{key} {ms} at {d}");
                }
            }
        }
        assert_eq!(Timeouts::for_delay(2.0).open_ms, 22_000);
        assert_eq!(Timeouts::for_delay(2.0).lease_ms, 14_000);
    }

    #[test]
    fn flight_listens_ground_dials_and_nobody_scouts() {
        let cfg = TransportConfig {
            listen: vec!["tcp/127.0.0.1:17447".into()],
            connect: vec!["tcp/127.0.0.1:17447".into()],
            one_way_delay_s: 3.0,
            ..TransportConfig::default()
        };
        let f = session_config(&cfg, Role::Flight).unwrap();
        assert_eq!(get(&f, "mode"), "\"peer\"");
        assert!(get(&f, "listen/endpoints").contains("tcp/127.0.0.1:17447"));
        assert!(!get(&f, "connect/endpoints").contains("17447"));
        assert_eq!(get(&f, "scouting/multicast/enabled"), "false");
        assert_eq!(get(&f, "transport/unicast/open_timeout"), "28000");
        assert_eq!(get(&f, "transport/unicast/accept_timeout"), "28000");
        assert_eq!(get(&f, "routing/interests/timeout"), "28000");
        assert_eq!(get(&f, "queries_default_timeout"), "28000");
        assert_eq!(get(&f, "transport/link/tx/lease"), "16000");

        let g = session_config(&cfg, Role::Ground).unwrap();
        assert!(get(&g, "connect/endpoints").contains("tcp/127.0.0.1:17447"));
        assert!(
            !get(&g, "listen/endpoints").contains("tcp"),
            "{}",
            get(&g, "listen/endpoints")
        );
    }

    #[test]
    fn a_json5_file_adds_what_we_do_not_set_and_cannot_shorten_timeouts() {
        let dir = std::env::temp_dir().join(format!("ptwl-zcfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("zenoh.json5");
        std::fs::write(
            &path,
            r#"{
                // a router for the ground side, a longer lease, a too-short handshake
                connect: { endpoints: ["tcp/10.0.0.9:7447"] },
                listen: { endpoints: ["tcp/127.0.0.1:0"] },
                transport: {
                    unicast: { open_timeout: 1000 },
                    link: { tx: { lease: 60000 } },
                },
                scouting: { multicast: { enabled: true } },
            }"#,
        )
        .unwrap();
        let cfg = TransportConfig {
            connect: vec![],
            zenoh_config: Some(path.clone()),
            one_way_delay_s: 2.0,
            ..TransportConfig::default()
        };
        let g = session_config(&cfg, Role::Ground).unwrap();
        assert!(
            get(&g, "connect/endpoints").contains("10.0.0.9"),
            "file's router kept"
        );
        assert!(
            get(&g, "listen/endpoints").contains("127.0.0.1:0"),
            "explicit listen kept"
        );
        assert_eq!(get(&g, "transport/unicast/open_timeout"), "22000", "raised");
        assert_eq!(get(&g, "transport/link/tx/lease"), "60000", "longer kept");
        assert_eq!(get(&g, "scouting/multicast/enabled"), "false", "ours wins");
        let _ = std::fs::remove_dir_all(&dir);

        let missing = TransportConfig {
            zenoh_config: Some(dir.join("nope.json5")),
            ..TransportConfig::default()
        };
        let e = session_config(&missing, Role::Flight).unwrap_err();
        assert!(e.to_string().contains("nope.json5"), "{e}");
    }

    #[test]
    fn bad_settings_name_their_key() {
        let bad = TransportConfig {
            robot: "a/b".into(),
            ..TransportConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "robot");
        let bad = TransportConfig {
            listen: vec!["not an endpoint".into()],
            ..TransportConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "listen[0]");
        let bad = TransportConfig {
            one_way_delay_s: -1.0,
            ..TransportConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "one_way_delay_s");
        let text = "robot = \"lab\"\nlisten = [\"tcp/0.0.0.0:7500\"]\none_way_delay_s = 1.4\n";
        let parsed: TransportConfig = toml::from_str(text).unwrap();
        assert_eq!(parsed.robot, "lab");
        assert_eq!(parsed.connect, TransportConfig::default().connect);
        assert!(toml::from_str::<TransportConfig>("robots = \"x\"\n").is_err());
    }
}
