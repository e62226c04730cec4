//! Zenoh access control on flight's own session: which certified console
//! may hear which of the robot's frames.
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
//! Through routers (`config/zenoh/`) flight's session sees only its router,
//! so the same rules belong in the router's file; this module serves the
//! direct peer, where flight is the only one that can enforce them.

use ptwl_link::ids::ConsoleId;
use serde_json::{Value, json};

use crate::keys::Keys;

/// Zenoh's `access_control` section for `keys`' robot serving `consoles`.
pub fn access_control(keys: &Keys, consoles: &[ConsoleId]) -> Value {
    let p = keys.prefix();
    let up = format!("{p}/up/**");
    let mut rules = vec![
        rule("uplink-in", "ingress", "put", std::slice::from_ref(&up)),
        rule(
            "uplink-subscription-out",
            "egress",
            "declare_subscriber",
            &[up],
        ),
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for c in consoles {
        let heard = keys.downlink_subscriptions(c);
        let subscribe = format!("downlink-subscription-in-{c}");
        let deliver = format!("downlink-out-{c}");
        rules.push(rule(&subscribe, "ingress", "declare_subscriber", &heard));
        rules.push(rule(&deliver, "egress", "put", &heard));
        let subject = format!("console-{c}");
        subjects.push(json!({ "id": subject, "cert_common_names": [c.as_str()] }));
        policies.push(json!({
            "id": format!("console-{c}"),
            "rules": ["uplink-in", "uplink-subscription-out", subscribe, deliver],
            "subjects": [subject],
        }));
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
    use crate::keys::RobotId;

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
            rule_keys("downlink-subscription-in-ops-1"),
            json!(["ptwl/irb120/down/all/*", "ptwl/irb120/down/to/ops-1/*"])
        );
        assert_eq!(
            rule_keys("downlink-out-ops-2"),
            json!(["ptwl/irb120/down/all/*", "ptwl/irb120/down/to/ops-2/*"])
        );
        let policy = &acl["policies"][1];
        assert_eq!(policy["subjects"], json!(["console-ops-2"]));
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
