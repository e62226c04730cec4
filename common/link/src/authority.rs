//! Command authority: several consoles may watch, one commands.
//!
//! Flight's [`AuthorityArbiter`] is the single source of truth: it decides
//! who holds authority, and the receiver refuses commands from anyone else
//! with a reason naming the holder. Taking authority is two-phase: a `Take`
//! is answered with an *offer* carrying a token, and only a `Confirm` echoing
//! that token within the offer's lifetime grants it. The second phase proves
//! the taker's link works both ways and gives the console a place to ask the
//! operator "take authority from ops-1?" before it happens; a `Take` over
//! another holder must say `force`, and the old holder is told it was
//! revoked. Releasing is one step. Every change is broadcast, and every
//! flight heartbeat repeats the state, so consoles converge even when a
//! reply is lost.
//!
//! Ground's [`AuthorityClient`] keeps one request in flight, retransmits it
//! with backoff until answered, and remembers the latest state it heard.
//! Requests carry a per-session id and an expiry, so a recorded request can
//! neither be acted on twice nor replayed later.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::clock::LinkTime;
use crate::cop::CopConfig;
use crate::ids::{ConsoleId, FlightEpoch, SessionId};
use crate::rtt::RttEstimator;
use ptwl_common::config::{Invalid, Validate, check_range};

/// Who holds authority; `generation` grows with every change, so a console
/// can tell a newer state from a late older one.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct AuthorityState {
    /// The commanding console, if any.
    pub holder: Option<ConsoleId>,
    /// Change counter since flight started.
    pub generation: u64,
}

/// What a console asks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum AuthorityAction {
    /// Ask for an offer; `force` to take it over from another holder.
    Take {
        /// Take over from another holder.
        force: bool,
    },
    /// Accept an offer.
    Confirm {
        /// The offer's token.
        token: u64,
    },
    /// Give authority up.
    Release,
    /// Just report the state.
    Query,
}

/// Why an authority request was refused.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum AuthorityRefusal {
    /// Another console holds it and the request did not say `force`.
    HeldBy(ConsoleId),
    /// Only the holder can release.
    NotHolder,
    /// No open offer matches the token.
    NoOffer,
    /// The offer's lifetime passed before the confirmation arrived.
    OfferExpired,
    /// The request expired or came from an older session (replay).
    Stale,
}

impl fmt::Display for AuthorityRefusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AuthorityRefusal::HeldBy(c) => {
                write!(
                    f,
                    "console {c} holds command authority; take it with force to override"
                )
            }
            AuthorityRefusal::NotHolder => f.write_str("this console does not hold authority"),
            AuthorityRefusal::NoOffer => f.write_str("no open offer matches that confirmation"),
            AuthorityRefusal::OfferExpired => {
                f.write_str("the offer expired before it was confirmed")
            }
            AuthorityRefusal::Stale => f.write_str("request expired or from an older session"),
        }
    }
}

/// What happened, in a reply.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum AuthorityOutcome {
    /// Confirm with this token before `expires_at` to take authority.
    Offer {
        /// Echo this in the confirmation.
        token: u64,
        /// The offer lapses after this.
        expires_at: LinkTime,
    },
    /// A console now holds authority.
    Granted {
        /// The new holder.
        holder: ConsoleId,
    },
    /// The holder gave it up.
    Released {
        /// Who released it.
        by: ConsoleId,
    },
    /// Sent to a holder whose authority another console took over.
    Revoked {
        /// The new holder.
        by: ConsoleId,
    },
    /// Refused.
    Refused(AuthorityRefusal),
    /// The state, on a query.
    State,
}

/// Console → flight: take, confirm or release command authority.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AuthorityRequest {
    /// Sender.
    pub console: ConsoleId,
    /// Sender's run.
    pub session: SessionId,
    /// Per-session counter: a request not newer than the last one seen is
    /// answered again but not acted on.
    pub request_id: u64,
    /// Send time.
    pub sent_at: LinkTime,
    /// A request older than this is refused (replay protection).
    pub expires_at: LinkTime,
    /// What is asked.
    pub action: AuthorityAction,
}

/// Flight → one console or all: the outcome of an authority request, or a
/// change everyone must hear about.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AuthorityReply {
    /// Addressee; `None` for all consoles.
    pub to: Option<ConsoleId>,
    /// Sender's run.
    pub flight_epoch: FlightEpoch,
    /// The request answered, when this is an answer.
    pub request_id: Option<u64>,
    /// What happened.
    pub outcome: AuthorityOutcome,
    /// Authority after it.
    pub state: AuthorityState,
    /// Send time.
    pub sent_at: LinkTime,
}

/// Authority settings on flight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AuthorityConfig {
    /// How long an offer waits for its confirmation, seconds. Must cover a
    /// round trip plus the operator's answer.
    pub offer_timeout_s: f64,
    /// The console holding authority when flight starts (single-console
    /// set-ups, the demo); `None` means the first console must take it.
    pub initial_holder: Option<ConsoleId>,
}

impl Default for AuthorityConfig {
    fn default() -> Self {
        Self {
            offer_timeout_s: 60.0,
            initial_holder: None,
        }
    }
}

impl Validate for AuthorityConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("offer_timeout_s", self.offer_timeout_s, 0.1, 3600.0)
    }
}

#[derive(Clone, Debug, PartialEq)]
struct Offer {
    token: u64,
    force: bool,
    expires_at: LinkTime,
}

#[derive(Clone, Debug, PartialEq)]
struct LastRequest {
    session: SessionId,
    request_id: u64,
    outcome: AuthorityOutcome,
}

/// Flight's authority state machine.
#[derive(Clone, Debug, PartialEq)]
pub struct AuthorityArbiter {
    epoch: FlightEpoch,
    cfg: AuthorityConfig,
    state: AuthorityState,
    offers: BTreeMap<ConsoleId, Offer>,
    last: BTreeMap<ConsoleId, LastRequest>,
    next_token: u64,
}

impl AuthorityArbiter {
    /// Starts with the configured initial holder.
    pub fn new(epoch: FlightEpoch, cfg: AuthorityConfig) -> Self {
        let state = AuthorityState {
            generation: u64::from(cfg.initial_holder.is_some()),
            holder: cfg.initial_holder.clone(),
        };
        Self {
            epoch,
            cfg,
            state,
            offers: BTreeMap::new(),
            last: BTreeMap::new(),
            next_token: 1,
        }
    }

    /// Who holds authority.
    pub fn state(&self) -> &AuthorityState {
        &self.state
    }

    /// The holder, if any.
    pub fn holder(&self) -> Option<&ConsoleId> {
        self.state.holder.as_ref()
    }

    fn reply(
        &self,
        now: LinkTime,
        to: Option<ConsoleId>,
        request_id: Option<u64>,
        outcome: AuthorityOutcome,
    ) -> AuthorityReply {
        AuthorityReply {
            to,
            flight_epoch: self.epoch,
            request_id,
            outcome,
            state: self.state.clone(),
            sent_at: now,
        }
    }

    /// Acts on one (authenticated) request; returns the replies to send
    /// (the answer first, then a revocation for a holder it displaced).
    /// The state changed when `state().generation` moved.
    #[must_use = "the replies tell consoles who holds authority; send them"]
    pub fn handle(&mut self, now: LinkTime, req: &AuthorityRequest) -> Vec<AuthorityReply> {
        let me = &req.console;
        let rid = Some(req.request_id);
        if let Some(again) = self.answer_without_acting(now, req) {
            return vec![self.reply(now, Some(me.clone()), rid, again)];
        }
        let (outcome, revoked) = match req.action {
            AuthorityAction::Query => (AuthorityOutcome::State, None),
            AuthorityAction::Take { force } => (self.take(now, me, force), None),
            AuthorityAction::Confirm { token } => self.confirm(now, me, token),
            AuthorityAction::Release => (self.release(me), None),
        };
        self.last.insert(
            me.clone(),
            LastRequest {
                session: req.session,
                request_id: req.request_id,
                outcome: outcome.clone(),
            },
        );
        // Changes go to everyone; everything else only to the requester.
        let to = match outcome {
            AuthorityOutcome::Granted { .. } | AuthorityOutcome::Released { .. } => None,
            _ => Some(me.clone()),
        };
        let mut out = vec![self.reply(now, to, rid, outcome)];
        out.extend(revoked.map(|previous| {
            let revoked = AuthorityOutcome::Revoked { by: me.clone() };
            self.reply(now, Some(previous), None, revoked)
        }));
        out
    }

    /// The answer to a request that must not be acted on: expired, from an
    /// older session of its console, or not newer than the last one seen
    /// (a retransmission is answered again, not acted on again).
    fn answer_without_acting(
        &self,
        now: LinkTime,
        req: &AuthorityRequest,
    ) -> Option<AuthorityOutcome> {
        let stale = AuthorityOutcome::Refused(AuthorityRefusal::Stale);
        if now >= req.expires_at {
            return Some(stale);
        }
        let last = self.last.get(&req.console)?;
        if req.session < last.session {
            return Some(stale);
        }
        if req.session == last.session && req.request_id <= last.request_id {
            let again = if req.request_id == last.request_id {
                last.outcome.clone()
            } else {
                stale
            };
            return Some(again);
        }
        None
    }

    /// `Take`: granted at once to the holder itself, refused over another
    /// holder without `force`, else an offer to confirm.
    fn take(&mut self, now: LinkTime, me: &ConsoleId, force: bool) -> AuthorityOutcome {
        match &self.state.holder {
            Some(h) if h == me => AuthorityOutcome::Granted { holder: me.clone() },
            Some(h) if !force => AuthorityOutcome::Refused(AuthorityRefusal::HeldBy(h.clone())),
            _ => {
                let token = self.next_token;
                self.next_token += 1;
                let expires_at = now.plus(self.cfg.offer_timeout_s);
                let offer = Offer {
                    token,
                    force,
                    expires_at,
                };
                self.offers.insert(me.clone(), offer);
                AuthorityOutcome::Offer { token, expires_at }
            }
        }
    }

    /// `Confirm`: grants authority for a matching, live offer (unless
    /// another console took it meanwhile and the offer was not forced);
    /// returns the outcome and the holder it displaced, to tell it so. A
    /// matching offer is used up whatever the outcome.
    fn confirm(
        &mut self,
        now: LinkTime,
        me: &ConsoleId,
        token: u64,
    ) -> (AuthorityOutcome, Option<ConsoleId>) {
        let refused = |why| (AuthorityOutcome::Refused(why), None);
        let Some(offer) = self.offers.get(me).filter(|o| o.token == token).cloned() else {
            return refused(AuthorityRefusal::NoOffer);
        };
        self.offers.remove(me);
        if now >= offer.expires_at {
            return refused(AuthorityRefusal::OfferExpired);
        }
        match self.state.holder.clone() {
            // Someone else took it between offer and confirmation.
            Some(h) if h != *me && !offer.force => refused(AuthorityRefusal::HeldBy(h)),
            previous => {
                self.set_holder(Some(me.clone()));
                let granted = AuthorityOutcome::Granted { holder: me.clone() };
                (granted, previous.filter(|p| p != me))
            }
        }
    }

    /// `Release`: only the holder can give authority up.
    fn release(&mut self, me: &ConsoleId) -> AuthorityOutcome {
        if self.state.holder.as_ref() == Some(me) {
            self.set_holder(None);
            AuthorityOutcome::Released { by: me.clone() }
        } else {
            AuthorityOutcome::Refused(AuthorityRefusal::NotHolder)
        }
    }

    /// Changes the holder, counting the change.
    fn set_holder(&mut self, holder: Option<ConsoleId>) {
        self.state.holder = holder;
        self.state.generation += 1;
    }
}

/// What the console's operator should be told.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum AuthorityNotice {
    /// Flight offers authority: ask the operator, then call
    /// [`AuthorityClient::confirm`].
    Offered {
        /// The holder at the time of the offer, if another console.
        current_holder: Option<ConsoleId>,
    },
    /// This console now holds authority.
    Granted,
    /// This console released it.
    Released,
    /// Another console took it over.
    Revoked {
        /// The new holder.
        by: ConsoleId,
    },
    /// A request was refused.
    Refused(AuthorityRefusal),
}

#[derive(Clone, Debug, PartialEq)]
struct PendingRequest {
    request_id: u64,
    action: AuthorityAction,
    next_tx_at: LinkTime,
    interval_s: f64,
}

#[derive(Clone, Debug, PartialEq)]
struct OpenOffer {
    token: u64,
    expires_at: LinkTime,
}

/// Ground's side of authority for one console.
#[derive(Clone, Debug, PartialEq)]
pub struct AuthorityClient {
    console: ConsoleId,
    session: SessionId,
    control_expiry_s: f64,
    epoch: Option<FlightEpoch>,
    state: Option<AuthorityState>,
    pending: Option<PendingRequest>,
    offer: Option<OpenOffer>,
    next_request_id: u64,
    rtt: RttEstimator,
    notices: Vec<AuthorityNotice>,
}

impl AuthorityClient {
    /// A client that knows nothing yet.
    pub fn new(console: ConsoleId, session: SessionId, cfg: &CopConfig) -> Self {
        Self {
            console,
            session,
            control_expiry_s: cfg.control_expiry_s,
            epoch: None,
            state: None,
            pending: None,
            offer: None,
            next_request_id: 1,
            rtt: RttEstimator::new(cfg),
            notices: Vec::new(),
        }
    }

    /// True when the latest state heard names this console.
    pub fn holds_authority(&self) -> bool {
        self.holder() == Some(&self.console)
    }

    /// The holder as last heard.
    pub fn holder(&self) -> Option<&ConsoleId> {
        self.state.as_ref().and_then(|s| s.holder.as_ref())
    }

    /// The latest state heard, if any.
    pub fn state(&self) -> Option<&AuthorityState> {
        self.state.as_ref()
    }

    /// True while an offer waits for [`confirm`](Self::confirm).
    pub fn has_offer(&self, now: LinkTime) -> bool {
        self.offer.as_ref().is_some_and(|o| now < o.expires_at)
    }

    /// True while a request waits for its answer.
    pub fn is_waiting(&self) -> bool {
        self.pending.is_some()
    }

    /// Adds a round-trip sample for the retransmission timer.
    pub fn observe_rtt(&mut self, rtt_s: f64) {
        self.rtt.observe(rtt_s);
    }

    fn start(&mut self, now: LinkTime, action: AuthorityAction) {
        let request_id = self.next_request_id;
        self.next_request_id += 1;
        self.pending = Some(PendingRequest {
            request_id,
            action,
            next_tx_at: now,
            interval_s: self.rtt.rto(),
        });
    }

    /// Asks for authority (`force` to take it over from another console).
    pub fn take(&mut self, now: LinkTime, force: bool) {
        self.offer = None;
        self.start(now, AuthorityAction::Take { force });
    }

    /// Accepts the open offer; false when there is none (or it lapsed).
    pub fn confirm(&mut self, now: LinkTime) -> bool {
        match self.offer.take() {
            Some(o) if now < o.expires_at => {
                self.start(now, AuthorityAction::Confirm { token: o.token });
                true
            }
            _ => false,
        }
    }

    /// Gives authority up.
    pub fn release(&mut self, now: LinkTime) {
        self.offer = None;
        self.start(now, AuthorityAction::Release);
    }

    /// Takes in a state heard in a heartbeat or reply, keeping the newest.
    pub fn observe_state(&mut self, epoch: FlightEpoch, state: &AuthorityState) {
        match self.epoch {
            Some(e) if epoch < e => return,
            Some(e) if epoch > e => {
                // A restarted flight: its authority starts afresh.
                self.state = None;
                self.offer = None;
            }
            _ => {}
        }
        self.epoch = Some(epoch);
        let newer = self
            .state
            .as_ref()
            .is_none_or(|s| state.generation >= s.generation);
        if newer {
            self.state = Some(state.clone());
        }
    }

    /// Takes in a reply from flight.
    pub fn handle(&mut self, reply: &AuthorityReply) {
        if reply.to.as_ref().is_some_and(|t| *t != self.console) {
            return;
        }
        self.observe_state(reply.flight_epoch, &reply.state);
        if self.epoch.is_some_and(|e| reply.flight_epoch < e) {
            return;
        }
        let answers_pending = reply.request_id.is_some()
            && self.pending.as_ref().map(|p| p.request_id) == reply.request_id;
        if reply.request_id.is_some() && !answers_pending {
            // An answer to an older request (or another console's), except
            // broadcasts that concern us are still news.
            if !matches!(
                reply.outcome,
                AuthorityOutcome::Granted { .. } | AuthorityOutcome::Released { .. }
            ) {
                return;
            }
        }
        if answers_pending {
            self.pending = None;
        }
        let mine = |c: &ConsoleId| *c == self.console;
        let notice = match &reply.outcome {
            AuthorityOutcome::Offer { token, expires_at } if answers_pending => {
                self.offer = Some(OpenOffer {
                    token: *token,
                    expires_at: *expires_at,
                });
                Some(AuthorityNotice::Offered {
                    current_holder: reply.state.holder.clone().filter(|h| !mine(h)),
                })
            }
            AuthorityOutcome::Granted { holder } if mine(holder) => Some(AuthorityNotice::Granted),
            AuthorityOutcome::Released { by } if mine(by) => Some(AuthorityNotice::Released),
            AuthorityOutcome::Revoked { by } => Some(AuthorityNotice::Revoked { by: by.clone() }),
            AuthorityOutcome::Refused(r) if answers_pending => {
                Some(AuthorityNotice::Refused(r.clone()))
            }
            _ => None,
        };
        self.notices.extend(notice);
    }

    /// The request to (re)transmit now, if any. Call after
    /// [`take`](Self::take), [`confirm`](Self::confirm),
    /// [`release`](Self::release) and [`handle`](Self::handle), and when
    /// [`next_deadline`](Self::next_deadline) comes.
    #[must_use = "the retransmission timer has moved on; send the request"]
    pub fn poll(&mut self, now: LinkTime) -> Option<AuthorityRequest> {
        let max = self.rtt.max_rto();
        let p = self.pending.as_mut()?;
        if now < p.next_tx_at {
            return None;
        }
        p.next_tx_at = now.plus(p.interval_s);
        p.interval_s = (p.interval_s * 2.0).min(max);
        Some(AuthorityRequest {
            console: self.console.clone(),
            session: self.session,
            request_id: p.request_id,
            sent_at: now,
            expires_at: now.plus(self.control_expiry_s),
            action: p.action,
        })
    }

    /// When [`poll`](Self::poll) next has something to send.
    pub fn next_deadline(&self) -> Option<LinkTime> {
        self.pending.as_ref().map(|p| p.next_tx_at)
    }

    /// Notices since the last call, oldest first.
    #[must_use = "drained notices are gone; show them to the operator"]
    pub fn drain_notices(&mut self) -> Vec<AuthorityNotice> {
        std::mem::take(&mut self.notices)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::console;

    fn req(c: &str, session: u64, id: u64, now: f64, action: AuthorityAction) -> AuthorityRequest {
        AuthorityRequest {
            console: console(c),
            session: SessionId(session),
            request_id: id,
            sent_at: LinkTime::from_secs(now),
            expires_at: LinkTime::from_secs(now + 60.0),
            action,
        }
    }

    fn outcome(r: &[AuthorityReply]) -> &AuthorityOutcome {
        &r[0].outcome
    }

    #[test]
    fn take_needs_a_confirmation_and_hand_over_needs_force() {
        let mut a = AuthorityArbiter::new(FlightEpoch(1), AuthorityConfig::default());
        let t0 = LinkTime::from_secs(0.0);
        let r = a.handle(
            t0,
            &req("ops-1", 1, 1, 0.0, AuthorityAction::Take { force: false }),
        );
        let AuthorityOutcome::Offer { token, .. } = outcome(&r).clone() else {
            panic!("{r:?}");
        };
        assert_eq!(a.holder(), None, "an offer alone grants nothing");
        let r = a.handle(
            t0,
            &req(
                "ops-1",
                1,
                2,
                0.0,
                AuthorityAction::Confirm { token: token + 1 },
            ),
        );
        assert_eq!(
            outcome(&r),
            &AuthorityOutcome::Refused(AuthorityRefusal::NoOffer)
        );
        let r = a.handle(
            t0,
            &req("ops-1", 1, 3, 0.0, AuthorityAction::Confirm { token }),
        );
        assert_eq!(
            outcome(&r),
            &AuthorityOutcome::Granted {
                holder: console("ops-1")
            }
        );
        assert_eq!(r[0].to, None, "grants are broadcast");
        assert_eq!(a.state().generation, 1);

        let r = a.handle(
            t0,
            &req("ops-2", 9, 1, 0.0, AuthorityAction::Take { force: false }),
        );
        assert_eq!(
            outcome(&r),
            &AuthorityOutcome::Refused(AuthorityRefusal::HeldBy(console("ops-1")))
        );
        let r = a.handle(
            t0,
            &req("ops-2", 9, 2, 0.0, AuthorityAction::Take { force: true }),
        );
        let AuthorityOutcome::Offer { token, .. } = outcome(&r).clone() else {
            panic!("{r:?}");
        };
        let r = a.handle(
            t0,
            &req("ops-2", 9, 3, 0.0, AuthorityAction::Confirm { token }),
        );
        assert_eq!(
            outcome(&r),
            &AuthorityOutcome::Granted {
                holder: console("ops-2")
            }
        );
        assert_eq!(r[1].to, Some(console("ops-1")));
        assert_eq!(
            r[1].outcome,
            AuthorityOutcome::Revoked {
                by: console("ops-2")
            }
        );

        let r = a.handle(t0, &req("ops-1", 1, 4, 0.0, AuthorityAction::Release));
        assert_eq!(
            outcome(&r),
            &AuthorityOutcome::Refused(AuthorityRefusal::NotHolder)
        );
        let r = a.handle(t0, &req("ops-2", 9, 4, 0.0, AuthorityAction::Release));
        assert_eq!(
            outcome(&r),
            &AuthorityOutcome::Released {
                by: console("ops-2")
            }
        );
        assert_eq!(a.holder(), None);
    }

    #[test]
    fn retransmissions_are_answered_not_acted_on_and_stale_requests_refused() {
        let mut a = AuthorityArbiter::new(FlightEpoch(1), AuthorityConfig::default());
        let take = req("ops-1", 1, 1, 0.0, AuthorityAction::Take { force: false });
        let first = a.handle(LinkTime::from_secs(0.0), &take);
        let again = a.handle(LinkTime::from_secs(1.0), &take);
        assert_eq!(outcome(&first), outcome(&again), "same offer, same token");
        let late = a.handle(LinkTime::from_secs(61.0), &take);
        assert_eq!(
            outcome(&late),
            &AuthorityOutcome::Refused(AuthorityRefusal::Stale)
        );
        let old_session = req("ops-1", 0, 5, 0.0, AuthorityAction::Release);
        assert_eq!(
            outcome(&a.handle(LinkTime::from_secs(0.0), &old_session)),
            &AuthorityOutcome::Refused(AuthorityRefusal::Stale)
        );
        let AuthorityOutcome::Offer { token, .. } = outcome(&first).clone() else {
            panic!()
        };
        let confirm = req("ops-1", 1, 2, 61.0, AuthorityAction::Confirm { token });
        assert_eq!(
            outcome(&a.handle(LinkTime::from_secs(61.0), &confirm)),
            &AuthorityOutcome::Refused(AuthorityRefusal::OfferExpired)
        );
    }

    #[test]
    fn the_client_retransmits_until_answered_and_confirms_offers() {
        let cfg = CopConfig::default();
        let mut arb = AuthorityArbiter::new(FlightEpoch(4), AuthorityConfig::default());
        let mut c = AuthorityClient::new(console("ops-1"), SessionId(2), &cfg);
        c.take(LinkTime::from_secs(0.0), false);
        let r1 = c.poll(LinkTime::from_secs(0.0)).unwrap();
        assert!(
            c.poll(LinkTime::from_secs(0.1)).is_none(),
            "waits one timeout"
        );
        let r2 = c.poll(LinkTime::from_secs(2.0)).unwrap();
        assert_eq!(
            r1.request_id, r2.request_id,
            "a retransmission is the same request"
        );
        for reply in arb.handle(LinkTime::from_secs(2.0), &r2) {
            c.handle(&reply);
        }
        assert!(!c.is_waiting());
        assert_eq!(
            c.drain_notices(),
            vec![AuthorityNotice::Offered {
                current_holder: None
            }]
        );
        assert!(c.confirm(LinkTime::from_secs(3.0)));
        let r = c.poll(LinkTime::from_secs(3.0)).unwrap();
        for reply in arb.handle(LinkTime::from_secs(3.0), &r) {
            c.handle(&reply);
        }
        assert!(c.holds_authority());
        assert_eq!(c.drain_notices(), vec![AuthorityNotice::Granted]);
        assert!(!c.confirm(LinkTime::from_secs(4.0)), "the offer was used");
    }
}
