//! What flight does with its queue when the link to the operator is lost.
//!
//! Flight never waits for ground to stay safe: a running behaviour is
//! bounded by its own exit conditions and watchdog. What the policy decides
//! is whether *further* queued commands may start without anyone watching,
//! and whether contact forces should be relieved first. The decision is a
//! pure function of the link health and a small view of the executor, so it
//! can be tested from a table and applied by the executor each cycle.

use serde::{Deserialize, Serialize};

use crate::status::LinkHealth;
use ptwl_common::config::{Invalid, Validate, check_range};

/// The configured behaviour on link loss.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinkLossPolicy {
    /// Keep running the queue: for well-rehearsed sequences over links with
    /// scheduled blackouts.
    Continue,
    /// Let the running behaviour end by its own exits, then start nothing
    /// more until the link is back. The default: nothing new happens
    /// unwatched, nothing running is cut short.
    #[default]
    FinishCurrentThenHold,
    /// End the running behaviour now, relieve contact forces with an RWE,
    /// then hold: for tasks where a loaded contact must not be left alone.
    RelieveAndHold,
}

/// Link-loss settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkLossConfig {
    /// The policy.
    pub policy: LinkLossPolicy,
    /// Length of the relieving RWE (all axes), seconds; the lab's 3 s.
    pub relieve_duration_s: f64,
}

impl Default for LinkLossConfig {
    fn default() -> Self {
        Self {
            policy: LinkLossPolicy::default(),
            relieve_duration_s: 3.0,
        }
    }
}

impl Validate for LinkLossConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("relieve_duration_s", self.relieve_duration_s, 0.004, 600.0)
    }
}

/// What is running on the executor, as far as the policy cares.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Running {
    /// Nothing.
    Idle,
    /// An operator's (or program's) behaviour.
    Behaviour,
    /// The relieving RWE this policy asked for.
    Relief,
}

/// The executor's state, as the policy sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ExecutorView {
    /// What runs now.
    pub running: Running,
    /// Whether relief already ran during the current outage.
    pub relieved_this_outage: bool,
}

/// What the executor should do this cycle (urgent commands are always
/// taken, whatever this says).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinkLossAction {
    /// Normal operation: start the next queued command when idle.
    RunQueue,
    /// Let the running behaviour finish; start nothing new.
    FinishCurrent,
    /// Idle: start nothing new; keep the robot as it is.
    HoldQueue,
    /// End the running behaviour (exit reason aborted), then relieve.
    AbortAndRelieve,
    /// Idle and not yet relieved: run the relieving RWE.
    Relieve,
}

/// The decision table. A link never heard from counts as lost: nothing
/// queued should start unwatched before an operator has been in contact.
pub fn decide(policy: LinkLossPolicy, link: LinkHealth, exec: ExecutorView) -> LinkLossAction {
    let lost = matches!(link, LinkHealth::Lost | LinkHealth::NeverHeard);
    if !lost {
        return LinkLossAction::RunQueue;
    }
    match (policy, exec.running) {
        (LinkLossPolicy::Continue, _) => LinkLossAction::RunQueue,
        (LinkLossPolicy::FinishCurrentThenHold, Running::Idle) => LinkLossAction::HoldQueue,
        (LinkLossPolicy::FinishCurrentThenHold, _) => LinkLossAction::FinishCurrent,
        (LinkLossPolicy::RelieveAndHold, Running::Behaviour) => LinkLossAction::AbortAndRelieve,
        (LinkLossPolicy::RelieveAndHold, Running::Relief) => LinkLossAction::FinishCurrent,
        (LinkLossPolicy::RelieveAndHold, Running::Idle) if !exec.relieved_this_outage => {
            LinkLossAction::Relieve
        }
        (LinkLossPolicy::RelieveAndHold, Running::Idle) => LinkLossAction::HoldQueue,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use LinkLossAction as A;
    use LinkLossPolicy as P;
    use Running as R;

    #[test]
    fn the_decision_table() {
        let v = |running, relieved| ExecutorView {
            running,
            relieved_this_outage: relieved,
        };
        let table = [
            (
                P::Continue,
                LinkHealth::Up,
                v(R::Behaviour, false),
                A::RunQueue,
            ),
            (
                P::Continue,
                LinkHealth::Lost,
                v(R::Behaviour, false),
                A::RunQueue,
            ),
            (
                P::Continue,
                LinkHealth::Lost,
                v(R::Idle, false),
                A::RunQueue,
            ),
            (
                P::FinishCurrentThenHold,
                LinkHealth::Degraded,
                v(R::Idle, false),
                A::RunQueue,
            ),
            (
                P::FinishCurrentThenHold,
                LinkHealth::Lost,
                v(R::Behaviour, false),
                A::FinishCurrent,
            ),
            (
                P::FinishCurrentThenHold,
                LinkHealth::Lost,
                v(R::Idle, false),
                A::HoldQueue,
            ),
            (
                P::FinishCurrentThenHold,
                LinkHealth::NeverHeard,
                v(R::Idle, false),
                A::HoldQueue,
            ),
            (
                P::RelieveAndHold,
                LinkHealth::Up,
                v(R::Behaviour, false),
                A::RunQueue,
            ),
            (
                P::RelieveAndHold,
                LinkHealth::Lost,
                v(R::Behaviour, false),
                A::AbortAndRelieve,
            ),
            (
                P::RelieveAndHold,
                LinkHealth::Lost,
                v(R::Relief, false),
                A::FinishCurrent,
            ),
            (
                P::RelieveAndHold,
                LinkHealth::Lost,
                v(R::Idle, false),
                A::Relieve,
            ),
            (
                P::RelieveAndHold,
                LinkHealth::Lost,
                v(R::Idle, true),
                A::HoldQueue,
            ),
        ];
        for (policy, link, exec, want) in table {
            assert_eq!(
                decide(policy, link, exec),
                want,
                "{policy:?} {link:?} {exec:?}"
            );
        }
    }

    #[test]
    fn policies_parse_from_kebab_case() {
        #[derive(Deserialize)]
        struct W {
            link_loss: LinkLossConfig,
        }
        let w: W = toml::from_str("[link_loss]\npolicy = \"relieve-and-hold\"\n").unwrap();
        assert_eq!(w.link_loss.policy, P::RelieveAndHold);
        assert_eq!(w.link_loss.relieve_duration_s, 3.0);
        assert!(toml::from_str::<W>("[link_loss]\npolicy = \"panic\"\n").is_err());
        let bad = LinkLossConfig {
            relieve_duration_s: -1.0,
            ..LinkLossConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "relieve_duration_s");
    }
}
