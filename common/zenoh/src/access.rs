//! Zenoh access control by certificate name: which certified console (and,
//! on a router, which robot's flight) may hear which frames.
//!
//! The link's MACs already decide who may *speak* (a frame on another
//! console's keys is refused and reported by our code, which sees it). What
//! a console may *hear* is decided where the frames leave: in zenoh's
//! routing, by the common name of the certificate each TLS session showed.
//! For every console listed in `[link.transport] consoles` (its
//! certificate's common name, as `ptwl-flight certgen --console` writes it)
//! flight's session allows:
//!
//! | flow | message | key expressions |
//! |---|---|---|
//! | in | put | `ptwl/<robot>/up/**` (our check refuses and reports another console's keys) |
//! | in | declare_subscriber | `ptwl/<robot>/down/all/*`, `ptwl/<robot>/down/to/<console>/*` |
//! | out | put | the same two |
//! | out | declare_subscriber | `ptwl/<robot>/up/**` (flight's own subscription, so the console sends) |
//!
//! and denies everything else to everyone: a subscription reaching wider
//! (`ptwl/<robot>/down/**`, another console's `down/to/…`) is dropped as a
//! whole, since zenoh grants a declaration only when an allowed expression
//! includes all of it; a certified peer that is not listed, and any peer
//! without a certificate, is matched by no subject and gets nothing. Zenoh
//! applies the rules before our code sees a message, so a refused
//! subscription is not an event flight can report (zenoh logs it at trace
//! level under `zenoh::net::routing::interceptor::access_control`).
//!
//! Through a router (`config/zenoh/`) flight's session sees only the
//! router, so the router enforces the rules instead
//! ([`access_control_for`], `ptwl-ground router --grant`): there each
//! robot's flight is a subject too, by its own certificate's name
//! (`certgen --flight NAME`), allowed to publish only its robot's
//! `down/**` and to hear only its `up/**`.

use ptwl_link::ids::ConsoleId;
use serde_json::{Value, json};

use crate::keys::{Keys, RobotId};

/// One robot's share of the rules: its keys, the common name of its
/// flight's certificate when the rules are a router's (flight's own
/// session needs no rule for itself), and the consoles that serve it.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotGrant {
    /// The robot's key expressions.
    pub keys: Keys,
    /// Its flight's certificate name, for a router's rules.
    pub flight: Option<String>,
    /// The consoles that may hear it, by certificate name.
    pub consoles: Vec<ConsoleId>,
}

impl RobotGrant {
    /// Parses `ROBOT=FLIGHT:CONSOLE[,CONSOLE…]` (`ptwl-ground router
    /// --grant`): the robot id, its flight's certificate name and the
    /// consoles that serve it.
    pub fn parse(spec: &str) -> Result<RobotGrant, String> {
        let shape = || {
            format!(
                "{spec:?}: write ROBOT=FLIGHT:CONSOLE[,CONSOLE…], e.g. irb120=flight-irb120:ops-1,ops-2"
            )
        };
        let (robot, rest) = spec.split_once('=').ok_or_else(shape)?;
        let (flight, consoles) = rest.split_once(':').ok_or_else(shape)?;
        let robot = RobotId::new(robot).map_err(|e| format!("{spec:?}: {e}"))?;
        ConsoleId::new(flight).map_err(|_| {
            format!("{spec:?}: {flight:?} is no certificate name (letters, digits, '-', '_')")
        })?;
        let mut list = Vec::new();
        for c in consoles.split(',') {
            let id = ConsoleId::new(c).map_err(|e| format!("{spec:?}: {e}"))?;
            if list.contains(&id) {
                return Err(format!("{spec:?}: console {c} is listed twice"));
            }
            list.push(id);
        }
        Ok(RobotGrant {
            keys: Keys::new(&robot),
            flight: Some(flight.to_owned()),
            consoles: list,
        })
    }
}

/// Zenoh's `access_control` section for flight's own session: `keys`'
/// robot serving `consoles`.
pub fn access_control(keys: &Keys, consoles: &[ConsoleId]) -> Value {
    access_control_for(
        &[RobotGrant {
            keys: keys.clone(),
            flight: None,
            consoles: consoles.to_vec(),
        }],
        &[],
    )
}

/// Zenoh's `access_control` section for the robots of `grants` (several,
/// on a router): each flight speaks and hears only its own robot's keys,
/// each console as on flight's session (module documentation). `bridges`
/// are the certificate names of the routers this one is bridged to (the
/// other segment's): trusted with the whole `ptwl/**` both ways, since
/// each router enforces the grants of its own clients.
pub fn access_control_for(grants: &[RobotGrant], bridges: &[String]) -> Value {
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    if !bridges.is_empty() {
        let all = vec!["ptwl/**".to_string()];
        let ids: Vec<String> = ["put", "declare_subscriber"]
            .iter()
            .flat_map(|m| ["ingress", "egress"].map(|f| (f, *m)))
            .map(|(f, m)| {
                let id = format!("bridge: {m} {f}");
                rules.push(rule(&id, f, m, &all));
                id
            })
            .collect();
        subjects.push(json!({ "id": "bridged routers", "cert_common_names": bridges }));
        policies.push(json!({
            "id": "bridged routers",
            "rules": ids,
            "subjects": ["bridged routers"],
        }));
    }
    for g in grants {
        let p = g.keys.prefix();
        let up = vec![format!("{p}/up/**")];
        let down = vec![format!("{p}/down/**")];
        let uplink_in = format!("{p}: uplink in");
        let uplink_subscription_out = format!("{p}: uplink subscriptions out");
        rules.push(rule(&uplink_in, "ingress", "put", &up));
        rules.push(rule(
            &uplink_subscription_out,
            "egress",
            "declare_subscriber",
            &up,
        ));
        if let Some(flight) = &g.flight {
            let id = |what: &str| format!("{p}: flight {what}");
            let own = [
                rule(&id("downlink in"), "ingress", "put", &down),
                rule(&id("subscribes"), "ingress", "declare_subscriber", &up),
                rule(&id("uplink out"), "egress", "put", &up),
                rule(
                    &id("downlink subscriptions out"),
                    "egress",
                    "declare_subscriber",
                    &down,
                ),
            ];
            policies.push(json!({
                "id": format!("{p}: flight"),
                "rules": own.iter().map(|r| r["id"].clone()).collect::<Vec<_>>(),
                "subjects": [id("certificate")],
            }));
            subjects.push(json!({ "id": id("certificate"), "cert_common_names": [flight] }));
            rules.extend(own);
        }
        for c in &g.consoles {
            let heard = g.keys.downlink_subscriptions(c).to_vec();
            let id = |what: &str| format!("{p}: console {c} {what}");
            let subscribe = id("subscribes");
            let deliver = id("downlink out");
            rules.push(rule(&subscribe, "ingress", "declare_subscriber", &heard));
            rules.push(rule(&deliver, "egress", "put", &heard));
            subjects.push(json!({ "id": id("certificate"), "cert_common_names": [c.as_str()] }));
            policies.push(json!({
                "id": format!("{p}: console {c}"),
                "rules": [uplink_in, uplink_subscription_out, subscribe, deliver],
                "subjects": [id("certificate")],
            }));
        }
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

fn rule(id: &str, flow: &str, message: &str, key_exprs: &[String]) -> Value {
    json!({
        "id": id,
        "messages": [message],
        "flows": [flow],
        "permission": "allow",
        "key_exprs": key_exprs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grant_names_robot_flight_and_consoles_and_a_bad_one_says_why() {
        let g = RobotGrant::parse("arm-a=flight-a:ops-1,ops-2").unwrap();
        assert_eq!(g.keys.prefix(), "ptwl/arm-a");
        assert_eq!(g.flight.as_deref(), Some("flight-a"));
        assert_eq!(g.consoles.len(), 2);
        for (bad, says) in [
            ("arm-a", "ROBOT=FLIGHT:CONSOLE"),
            ("arm-a=flight-a", "ROBOT=FLIGHT:CONSOLE"),
            ("a/b=flight-a:ops-1", "a/b"),
            ("arm-a=flight a:ops-1", "no certificate name"),
            ("arm-a=flight-a:ops-1,", "\"\""),
            ("arm-a=flight-a:ops-1,ops-1", "twice"),
        ] {
            let e = RobotGrant::parse(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
        // A router's rules let each flight publish only its own downlink.
        let acl = access_control_for(&[g], &["hub-2".into()]);
        let flight_in = acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == "ptwl/arm-a: flight downlink in")
            .unwrap();
        assert_eq!(flight_in["key_exprs"], json!(["ptwl/arm-a/down/**"]));
        // The bridged router is trusted with the whole key space.
        assert_eq!(
            acl["subjects"][0],
            json!({ "id": "bridged routers", "cert_common_names": ["hub-2"] })
        );
        assert_eq!(acl["policies"][0]["rules"].as_array().unwrap().len(), 4);
    }

    #[test]
    fn each_console_hears_only_its_own_keys_and_zenoh_takes_the_section() {
        let keys = Keys::new(&RobotId::new("irb120").unwrap());
        let consoles = [
            ConsoleId::new("ops-1").unwrap(),
            ConsoleId::new("ops-2").unwrap(),
        ];
        let acl = access_control(&keys, &consoles);
        assert_eq!(acl["default_permission"], "deny");
        let rule_keys = |id: &str| {
            acl["rules"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| r["id"] == id)
                .unwrap_or_else(|| panic!("no rule {id}"))["key_exprs"]
                .clone()
        };
        assert_eq!(
            rule_keys("ptwl/irb120: console ops-1 subscribes"),
            json!(["ptwl/irb120/down/all/*", "ptwl/irb120/down/to/ops-1/*"])
        );
        assert_eq!(
            rule_keys("ptwl/irb120: console ops-2 downlink out"),
            json!(["ptwl/irb120/down/all/*", "ptwl/irb120/down/to/ops-2/*"])
        );
        let policy = &acl["policies"][1];
        assert_eq!(
            policy["subjects"],
            json!(["ptwl/irb120: console ops-2 certificate"])
        );
        assert!(!policy["rules"].to_string().contains("ops-1"), "{policy}");
        assert_eq!(acl["subjects"][0]["cert_common_names"], json!(["ops-1"]));
        // Zenoh's own schema accepts it as it is.
        let mut config = zenoh::Config::default();
        config
            .insert_json5("access_control", &acl.to_string())
            .unwrap();
        assert_eq!(config.get_json("access_control/enabled").unwrap(), "true");
    }
}
