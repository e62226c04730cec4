//! The zenoh session as a byte pipe: subscriptions feed one bounded inbound
//! channel, and a publisher task drains one bounded outbound channel.
//!
//! Neither direction ever waits inside the protocol loop: a zenoh callback
//! that finds the inbound channel full drops the sample (the link protocol
//! repairs it, and the counter says so), and the driver hands frames to the
//! publisher task with `try_send`, so a blocking put (congestion control
//! `block` on a stalled transport) holds up only the publisher task, never
//! the driver's timers, its API or the executor hand-off.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use zenoh::Session;
use zenoh::pubsub::{Publisher, Subscriber};

use crate::error::TransportError;
use crate::keys::Channel;

/// Frames waiting for the publisher task.
const OUTBOUND_CAPACITY: usize = 4096;
/// Samples waiting for the driver.
const INBOUND_CAPACITY: usize = 8192;

const CHANNELS: [Channel; 8] = [
    Channel::Command,
    Channel::Urgent,
    Channel::Control,
    Channel::GroundHeartbeat,
    Channel::Status,
    Channel::Events,
    Channel::Telemetry,
    Channel::FlightHeartbeat,
];

fn index(c: Channel) -> usize {
    CHANNELS.iter().position(|x| *x == c).unwrap_or(0)
}

#[derive(Debug, Default)]
struct Counters {
    frames: [AtomicU64; 8],
    bytes: [AtomicU64; 8],
    send_dropped: AtomicU64,
    put_errors: AtomicU64,
    received: AtomicU64,
    receive_dropped: AtomicU64,
}

/// Frames and bytes put on one channel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ChannelStats {
    /// Frames published.
    pub frames: u64,
    /// Payload bytes published (sealed frames, without zenoh's headers).
    pub bytes: u64,
}

/// Counters of a session's byte pipe, for link panels and benches.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WireStats {
    /// Per channel, what was published.
    pub sent: Vec<(Channel, ChannelStats)>,
    /// Frames dropped because the publisher task was behind.
    pub send_dropped: u64,
    /// Puts zenoh refused.
    pub put_errors: u64,
    /// Samples received.
    pub received: u64,
    /// Samples dropped because the driver was behind.
    pub receive_dropped: u64,
}

impl WireStats {
    /// What was published on `channel`.
    pub fn channel(&self, channel: Channel) -> ChannelStats {
        self.sent
            .iter()
            .find(|(c, _)| *c == channel)
            .map_or_else(ChannelStats::default, |(_, s)| *s)
    }
}

impl Counters {
    fn snapshot(&self) -> WireStats {
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        WireStats {
            sent: CHANNELS
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    (
                        *c,
                        ChannelStats {
                            frames: load(&self.frames[i]),
                            bytes: load(&self.bytes[i]),
                        },
                    )
                })
                .collect(),
            send_dropped: load(&self.send_dropped),
            put_errors: load(&self.put_errors),
            received: load(&self.received),
            receive_dropped: load(&self.receive_dropped),
        }
    }
}

struct Frame {
    key: String,
    channel: Channel,
    bytes: Vec<u8>,
}

/// A sample as it arrived: the key expression it was published on, and
/// its bytes.
#[derive(Clone, Debug)]
pub(crate) struct Received {
    pub(crate) key: String,
    pub(crate) bytes: Vec<u8>,
}

/// An open session with its subscriptions and publisher task.
pub(crate) struct Wire {
    session: Session,
    outbound: mpsc::Sender<Frame>,
    publisher: JoinHandle<()>,
    subscribers: Vec<Subscriber<()>>,
    counters: Arc<Counters>,
}

impl Wire {
    /// Opens a session, subscribes to `subscriptions`, and returns the pipe
    /// and the receiving end of its inbound channel.
    pub(crate) async fn open(
        config: zenoh::Config,
        subscriptions: &[String],
    ) -> Result<(Wire, mpsc::Receiver<Received>), TransportError> {
        let session = zenoh::open(config)
            .await
            .map_err(|e| TransportError::Zenoh(format!("opening the session: {e}")))?;
        let counters = Arc::new(Counters::default());
        let (in_tx, in_rx) = mpsc::channel(INBOUND_CAPACITY);
        let mut subscribers = Vec::new();
        for key in subscriptions {
            let tx = in_tx.clone();
            let c = counters.clone();
            let sub = session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    c.received.fetch_add(1, Ordering::Relaxed);
                    let received = Received {
                        key: sample.key_expr().as_str().to_owned(),
                        bytes: sample.payload().to_bytes().into_owned(),
                    };
                    if tx.try_send(received).is_err() {
                        c.receive_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                })
                .await
                .map_err(|e| TransportError::Zenoh(format!("subscribing to {key}: {e}")))?;
            subscribers.push(sub);
        }
        let (out_tx, out_rx) = mpsc::channel(OUTBOUND_CAPACITY);
        let publisher = tokio::spawn(publish(session.clone(), out_rx, counters.clone()));
        Ok((
            Wire {
                session,
                outbound: out_tx,
                publisher,
                subscribers,
                counters,
            },
            in_rx,
        ))
    }

    /// Hands a frame to the publisher task; never waits.
    pub(crate) fn send(&self, key: String, channel: Channel, bytes: Vec<u8>) {
        let frame = Frame {
            key,
            channel,
            bytes,
        };
        if self.outbound.try_send(frame).is_err() {
            self.counters.send_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// The counters.
    pub(crate) fn stats(&self) -> WireStats {
        self.counters.snapshot()
    }

    /// Publishes what is queued, undeclares everything and closes the
    /// session.
    pub(crate) async fn close(self) {
        let Wire {
            session,
            outbound,
            publisher,
            subscribers,
            ..
        } = self;
        drop(outbound);
        let _ = publisher.await;
        for s in subscribers {
            let _ = s.undeclare().await;
        }
        if let Err(e) = session.close().await {
            tracing::warn!("closing the zenoh session: {e}");
        }
    }
}

async fn publish(session: Session, mut rx: mpsc::Receiver<Frame>, counters: Arc<Counters>) {
    let mut publishers: HashMap<String, Publisher<'static>> = HashMap::new();
    while let Some(frame) = rx.recv().await {
        if !publishers.contains_key(&frame.key) {
            let qos = frame.channel.qos();
            match session
                .declare_publisher(frame.key.clone())
                .congestion_control(qos.congestion)
                .priority(qos.priority)
                .express(qos.express)
                .await
            {
                Ok(p) => {
                    publishers.insert(frame.key.clone(), p);
                }
                Err(e) => {
                    counters.put_errors.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!("declaring a publisher on {}: {e}", frame.key);
                    continue;
                }
            }
        }
        let Some(p) = publishers.get(&frame.key) else {
            continue;
        };
        let i = index(frame.channel);
        let n = frame.bytes.len() as u64;
        match p.put(frame.bytes).await {
            Ok(()) => {
                counters.frames[i].fetch_add(1, Ordering::Relaxed);
                counters.bytes[i].fetch_add(n, Ordering::Relaxed);
            }
            Err(e) => {
                counters.put_errors.fetch_add(1, Ordering::Relaxed);
                tracing::debug!("put on {}: {e}", frame.key);
            }
        }
    }
    for (_, p) in publishers.drain() {
        let _ = p.undeclare().await;
    }
}
