//! The link side of the console: a [`GroundHandle`] and the [`App`] it
//! feeds, with every [`Effect`] carried out here and its outcome fed back.
//!
//! The terminal loop and the key-driven tests both drive a [`Session`], so
//! what the tests exercise is what the operator runs. The App learns the
//! driver's state from [`Snapshot`]s, taken every quarter second and after
//! every effect or stage change, so queue and authority on screen are never
//! older than that.

use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::time::{Duration, Instant};

use ptwl_link::auth::{Authenticator, ConsoleKey};
use ptwl_link::profile::{Blackout, LinkPresets, LinkProfile};
use ptwl_link::sender::Ticket;
use ptwl_link::{LinkTime, Stage};
use ptwl_link_zenoh::{GroundHandle, GroundSettings, GroundUpdate, TransportError};
use tokio::sync::broadcast::error::RecvError;

use super::app::{
    App, AppConfig, ConfirmLimits, DemoInfo, Done, Effect, EmulationView, Event, LinkEvent,
    Snapshot,
};
use super::queue::QueueItem;
use crate::cli::{ConsoleArgs, DEFAULT_DEMO_LINK};
use crate::demo::Demo;
use crate::recording::ConsoleRecorder;
use crate::run::{Dial, dial_settings};

/// The most queue entries a snapshot carries (the newest).
const SNAPSHOT_ENTRIES: usize = 300;
/// The order `L` steps through the presets; others follow by name.
const PRESET_ORDER: [&str; 6] = ["lan", "lab-2s", "leo", "geo", "lunar", "stress"];
/// Length of a blackout started from the keyboard: until ended by a key.
const MANUAL_BLACKOUT_S: f64 = 1.0e9;

/// Everything needed to start a session.
#[derive(Clone, Debug)]
pub struct Setup {
    /// The console's configuration.
    pub cfg: AppConfig,
    /// The link driver's settings.
    pub settings: GroundSettings,
    /// Frame authentication.
    pub auth: Authenticator,
    /// The presets that can be switched to, when emulating.
    pub presets: Option<LinkPresets>,
    /// The emulated preset at start.
    pub emulated: Option<String>,
}

impl Setup {
    /// The setup for `args`, on `demo` when it runs (its endpoint, robot
    /// and key replace the arguments'). The error says which argument or
    /// file is wrong.
    pub fn new(args: &ConsoleArgs, demo: Option<&Demo>) -> Result<Setup, String> {
        let link = match (&args.link, demo) {
            (Some(l), _) => Some(l.clone()),
            (None, Some(_)) => Some(DEFAULT_DEMO_LINK.to_owned()),
            (None, None) => None,
        };
        let presets = match &link {
            Some(_) => {
                Some(LinkPresets::load(&args.links).map_err(|e| format!("link presets: {e}"))?)
            }
            None => None,
        };
        let profile: Option<LinkProfile> = match (&link, &presets) {
            (Some(name), Some(p)) => Some(p.get(name).cloned().ok_or_else(|| {
                format!(
                    "--link {name:?}: no such preset in {} (known: {})",
                    args.links.display(),
                    p.names().collect::<Vec<_>>().join(", ")
                )
            })?),
            _ => None,
        };
        let (connect, robot, key) = match demo {
            Some(d) => (d.endpoint.clone(), d.robot.clone(), Some(d.key.clone())),
            None => {
                let Some(connect) = args.connect.clone() else {
                    return Err(
                        "give --demo [SCENE] to run the simulated cell here, or --connect ENDPOINT \
                         --key FILE to open the console on a flight"
                            .into(),
                    );
                };
                (connect, args.robot.clone(), args.key.clone())
            }
        };
        let (settings, auth) = dial_settings(&Dial {
            connect: &connect,
            robot: &robot,
            console: &args.console,
            key: key.as_deref(),
            insecure_dev: args.insecure_dev && demo.is_none(),
            profile,
            delay: args.delay,
            seed: args.seed,
            zenoh_config: args.zenoh_config.as_deref(),
            tls: args.tls.as_deref(),
        })?;
        let mut cfg = AppConfig::load(&args.flight_config, &args.console, &robot, &connect)
            .map_err(|e| format!("flight configuration: {e}"))?;
        cfg.demo = demo.map(|d| DemoInfo {
            scene: d.scene().to_owned(),
            key: d.key.clone(),
        });
        cfg.initial_rtt_s = settings.link.cop.initial_rtt_s;
        cfg.confirm = ConfirmLimits {
            move_m: args.confirm_move_mm / 1000.0,
            rotate_rad: args.confirm_rotate_deg.to_radians(),
            stiffness_n_m: args.confirm_stiffness,
        };
        if let Some(p) = &presets {
            let mut names: Vec<String> = PRESET_ORDER
                .iter()
                .filter(|n| p.get(n).is_some())
                .map(|n| n.to_string())
                .collect();
            names.extend(
                p.names()
                    .filter(|n| !PRESET_ORDER.contains(n))
                    .map(String::from),
            );
            cfg.link_presets = names;
        }
        Ok(Setup {
            cfg,
            settings,
            auth,
            presets,
            emulated: link,
        })
    }

    /// The setup for the demo of `flight_config`, found from the repository
    /// root `root`, emulating `link`: what the tests use.
    pub fn for_demo(root: &Path, demo: &Demo, console: &str, link: &str) -> Result<Setup, String> {
        let args = ConsoleArgs {
            demo: Some(demo.scene().to_owned()),
            connect: None,
            key: None,
            robot: demo.robot.clone(),
            ..ConsoleArgs::dialling(&root.join("config"), "", Path::new(""), console, link)
        };
        Setup::new(&args, Some(demo))
    }
}

/// The emulated link as this session runs it.
#[derive(Clone, Debug)]
struct Emulation {
    name: String,
    base: LinkProfile,
    blackout: bool,
}

/// A running console session: the App and its link.
#[derive(Debug)]
pub struct Session {
    /// The console state.
    pub app: App,
    handle: GroundHandle,
    updates: tokio::sync::broadcast::Receiver<GroundUpdate>,
    presets: Option<LinkPresets>,
    emulation: Option<Emulation>,
    started: LinkTime,
    /// Tickets withdrawn to be queued again in another order: not shown.
    hidden: HashSet<Ticket>,
    /// Where every input from the link is recorded, when recording.
    recording: Option<ConsoleRecorder>,
    /// What the link was started with, for starting it on another robot.
    settings: GroundSettings,
    auth: Authenticator,
    /// The key each robot was last reached with (`robot NAME key=FILE`),
    /// the start's for the first robot.
    keys: HashMap<String, Authenticator>,
}

impl Session {
    /// Opens the link, asks flight for command authority (taken when
    /// uncontested, as `run` does) and takes the first snapshot.
    pub async fn start(setup: Setup) -> Result<Session, TransportError> {
        let base = setup.settings.emulation.as_ref().map(|e| e.profile.clone());
        let handle = GroundHandle::start(setup.settings.clone(), setup.auth.clone()).await?;
        let started = handle.clock().now();
        let updates = handle.subscribe();
        let emulation = match (setup.emulated, base) {
            (Some(name), Some(base)) => Some(Emulation {
                name,
                base,
                blackout: false,
            }),
            _ => None,
        };
        let mut s = Session {
            app: App::new(setup.cfg, started),
            handle,
            updates,
            presets: setup.presets,
            emulation,
            started,
            hidden: HashSet::new(),
            recording: None,
            keys: HashMap::from([(setup.settings.transport.robot.clone(), setup.auth.clone())]),
            settings: setup.settings,
            auth: setup.auth,
        };
        s.handle.take_authority(false).await?;
        s.snapshot().await?;
        Ok(s)
    }

    /// Records every input the console takes from the link from now on
    /// (see [`crate::recording`]).
    pub fn record_into(&mut self, recorder: ConsoleRecorder) {
        self.recording = Some(recorder);
    }

    /// Records `event` when recording and it came from the link.
    fn record(&self, now: LinkTime, event: &Event) {
        let Some(rec) = &self.recording else {
            return;
        };
        match event {
            Event::Telemetry(t) => rec.telemetry(t),
            Event::Link(l) => rec.link(now, l),
            Event::Key(_) | Event::Tick => {}
        }
    }

    /// The link clock now.
    pub fn now(&self) -> LinkTime {
        self.handle.clock().now()
    }

    /// The link handle (for tests that look behind the console).
    pub fn handle(&self) -> &GroundHandle {
        &self.handle
    }

    /// Applies an event and carries out what it asks.
    pub async fn event(&mut self, event: Event) -> Result<(), TransportError> {
        let now = self.now();
        self.record(now, &event);
        let effects = self.app.update(now, event);
        if effects.is_empty() {
            return Ok(());
        }
        self.perform(effects).await?;
        self.snapshot().await
    }

    /// The next update from the link driver (`None` once it stopped).
    pub async fn recv(&mut self) -> Option<GroundUpdate> {
        loop {
            match self.updates.recv().await {
                Ok(u) => return Some(u),
                Err(RecvError::Lagged(_)) => continue,
                Err(RecvError::Closed) => return None,
            }
        }
    }

    /// Takes in one update; a stage change or notice refreshes the snapshot.
    pub async fn on_update(&mut self, u: GroundUpdate) -> Result<(), TransportError> {
        let refresh = matches!(u, GroundUpdate::Stage(_) | GroundUpdate::Notice(_));
        let event = match u {
            GroundUpdate::Telemetry(t) => Event::Telemetry(Box::new(t)),
            GroundUpdate::Stage(s) => Event::Link(LinkEvent::Stage(s)),
            GroundUpdate::Event(e) => Event::Link(LinkEvent::Flight(e)),
            GroundUpdate::Notice(n) => Event::Link(LinkEvent::Notice(n)),
            GroundUpdate::Link(s) => Event::Link(LinkEvent::Status(s)),
        };
        self.event(event).await?;
        if refresh {
            self.snapshot().await?;
        }
        Ok(())
    }

    /// Takes the driver's state into the App.
    pub async fn snapshot(&mut self) -> Result<(), TransportError> {
        let hidden = self.hidden.clone();
        let mut snap = self
            .handle
            .with(move |l, now| {
                let mut queue: Vec<QueueItem> = l
                    .sender()
                    .entries()
                    .filter(|e| !hidden.contains(&e.ticket))
                    .map(QueueItem::from)
                    .collect();
                if queue.len() > SNAPSHOT_ENTRIES {
                    queue.drain(..queue.len() - SNAPSHOT_ENTRIES);
                }
                Snapshot {
                    queue,
                    held: l.sender().held().map(String::from),
                    synced: l.sender().is_synced(),
                    holder: l.authority().holder().cloned(),
                    holds_authority: l.authority().holds_authority(),
                    authority_waiting: l.authority().is_waiting(),
                    flight_authenticated: l.flight_authenticated(),
                    telemetry_age: l.telemetry_age(now),
                    status: l.link_status(now),
                    emulation: None,
                }
            })
            .await?;
        if let Some(e) = &self.emulation {
            snap.emulation = Some(EmulationView {
                preset: e.name.clone(),
                blackout: e.blackout,
                in_blackout: self.handle.in_emulated_blackout().await?,
            });
        }
        let now = self.now();
        let event = Event::Link(LinkEvent::Snapshot(Box::new(snap)));
        self.record(now, &event);
        self.app.update(now, event);
        Ok(())
    }

    fn done(&mut self, d: Done) {
        let now = self.now();
        let event = Event::Link(LinkEvent::Done(d));
        self.record(now, &event);
        self.app.update(now, event);
    }

    async fn perform(&mut self, effects: Vec<Effect>) -> Result<(), TransportError> {
        for effect in effects {
            match effect {
                Effect::Send { command, text } => match self.handle.enqueue(command).await {
                    Ok(ticket) => self.done(Done::Sent { ticket, text }),
                    Err(TransportError::Stopped) => return Err(TransportError::Stopped),
                    Err(e) => self.done(Done::Failed {
                        what: format!("queueing `{text}`"),
                        error: e.to_string(),
                    }),
                },
                Effect::Cancel(t) => {
                    if !self.handle.cancel(t).await? {
                        self.done(Done::Failed {
                            what: format!("deleting {t}"),
                            error: "it left ground meanwhile".into(),
                        });
                    }
                }
                Effect::Reorder(tickets) => {
                    let list = tickets.clone();
                    let moved = self
                        .handle
                        .with(move |l, now| {
                            let all_unsent = list.iter().all(|t| {
                                l.sender().entry(*t).is_some_and(|e| {
                                    e.stage == Stage::Queued && e.command.is_some()
                                })
                            });
                            if !all_unsent {
                                return Err("a command left ground meanwhile".to_string());
                            }
                            let commands: Vec<_> = list
                                .iter()
                                .filter_map(|t| {
                                    l.sender().entry(*t).and_then(|e| e.command.clone())
                                })
                                .collect();
                            for t in &list {
                                l.sender_mut().cancel(now, *t);
                            }
                            for c in commands {
                                l.enqueue(now, c).map_err(|e| e.to_string())?;
                            }
                            Ok(())
                        })
                        .await?;
                    match moved {
                        Ok(()) => self.hidden.extend(tickets),
                        Err(error) => self.done(Done::Failed {
                            what: "moving a command".into(),
                            error,
                        }),
                    }
                }
                Effect::HoldQueue => self.handle.hold_queue("operator hold").await?,
                Effect::ReleaseQueue => self.handle.release_queue().await?,
                Effect::TakeAuthority { force } => self.handle.take_authority(force).await?,
                Effect::ConfirmAuthority => {
                    if !self.handle.confirm_authority().await? {
                        self.done(Done::Failed {
                            what: "taking command authority".into(),
                            error: "the offer lapsed before it was confirmed (T to ask again)"
                                .into(),
                        });
                    }
                }
                Effect::ReleaseAuthority => self.handle.release_authority().await?,
                Effect::SetLinkPreset(name) => {
                    let Some(base) = self.presets.as_ref().and_then(|p| p.get(&name)).cloned()
                    else {
                        self.done(Done::Failed {
                            what: format!("switching the link to {name}"),
                            error: "no such preset".into(),
                        });
                        continue;
                    };
                    let blackout = self.emulation.as_ref().is_some_and(|e| e.blackout);
                    self.emulation = Some(Emulation {
                        name: name.clone(),
                        base,
                        blackout,
                    });
                    self.apply_emulation().await?;
                    self.done(Done::LinkPreset(name));
                }
                Effect::SetBlackout(on) => {
                    if let Some(e) = &mut self.emulation {
                        e.blackout = on;
                        self.apply_emulation().await?;
                        self.done(Done::Blackout(on));
                    }
                }
                Effect::SwitchRobot { robot, key } => {
                    self.switch_robot(&robot, key.as_deref()).await?
                }
                Effect::Quit => {}
            }
        }
        Ok(())
    }

    /// Opens the link to `robot` (same endpoint and console; the key of
    /// `key`, or the one last used there, or the start's), then closes
    /// this one: the view starts afresh, the log goes on, authority is
    /// asked for as at the start, and the emulated link stays as it is.
    /// Commands left open on the old robot run on there; coming back
    /// resynchronises and shows them again. A key file that does not load
    /// leaves the console where it is.
    async fn switch_robot(
        &mut self,
        robot: &str,
        key: Option<&Path>,
    ) -> Result<(), TransportError> {
        let auth = match key {
            Some(path) => match ConsoleKey::load_for(path, &self.settings.console) {
                Ok(k) => Authenticator::console(k),
                Err(e) => {
                    self.done(Done::Failed {
                        what: format!("switching to robot {robot}"),
                        error: format!("key={}: {e}", path.display()),
                    });
                    return Ok(());
                }
            },
            None => self.keys.get(robot).unwrap_or(&self.auth).clone(),
        };
        let mut settings = self.settings.clone();
        settings.transport.robot = robot.to_owned();
        settings.session = None;
        let handle = match GroundHandle::start(settings.clone(), auth.clone()).await {
            Ok(h) => h,
            Err(e) => {
                self.done(Done::Failed {
                    what: format!("switching to robot {robot}"),
                    error: e.to_string(),
                });
                return Ok(());
            }
        };
        let old = std::mem::replace(&mut self.handle, handle);
        self.updates = self.handle.subscribe();
        let closed = old.shutdown().await;
        let left = std::mem::replace(&mut self.settings, settings);
        self.keys.insert(robot.to_owned(), auth);
        self.hidden.clear();
        self.app = self.app.on_robot(robot, self.now());
        if let Some(rec) = &self.recording {
            rec.robot(self.now(), robot);
        }
        if let Err(e) = closed {
            self.done(Done::Failed {
                what: format!("closing the link to robot {}", left.transport.robot),
                error: e.to_string(),
            });
        }
        self.apply_emulation().await?;
        self.handle.take_authority(false).await
    }

    async fn apply_emulation(&mut self) -> Result<(), TransportError> {
        let Some(e) = &self.emulation else {
            return Ok(());
        };
        let mut profile = e.base.clone();
        if e.blackout {
            // Blackout schedules count from the driver's start.
            let elapsed = self.now().since(self.started);
            profile.blackouts.push(Blackout {
                start_s: (elapsed - 0.001).max(0.0),
                length_s: MANUAL_BLACKOUT_S,
                period_s: None,
            });
        }
        self.handle.set_link_profile(profile).await
    }

    /// Processes link updates and ticks for `d` (tests and the benchmark:
    /// the console with nothing typed).
    pub async fn run_for(&mut self, d: Duration) -> Result<(), TransportError> {
        let until = Instant::now() + d;
        self.run_until(until, |_| false).await;
        Ok(())
    }

    /// Processes link updates, ticks and snapshots until `done` holds or
    /// `deadline` passes; true when it held.
    pub async fn run_until(&mut self, deadline: Instant, done: impl Fn(&App) -> bool) -> bool {
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        let mut snap = tokio::time::interval(Duration::from_millis(250));
        loop {
            if done(&self.app) {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            let stop = tokio::time::sleep_until(deadline.into());
            let r = tokio::select! {
                u = self.recv() => match u {
                    Some(u) => self.on_update(u).await,
                    None => return done(&self.app),
                },
                _ = tick.tick() => self.event(Event::Tick).await,
                _ = snap.tick() => self.snapshot().await,
                () = stop => Ok(()),
            };
            if r.is_err() {
                return done(&self.app);
            }
        }
    }

    /// Gives command authority back if held and closes the link.
    pub async fn shutdown(self) -> Result<(), TransportError> {
        if self.app.holds_authority() {
            let _ = self.handle.release_authority().await;
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        self.handle.shutdown().await
    }
}
