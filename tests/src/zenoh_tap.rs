//! A third party on the zenoh network, for attack tests: it records every
//! uplink frame it hears (a wiretap) and publishes frames of its choice to
//! flight (replays, forgeries). It holds no key; what it sends is either a
//! copy of a genuine frame or sealed with the wrong key.
//!
//! Peers do not forward for each other, so to hear a console the tap must
//! be one of its direct peers: it listens on its own endpoint, which the
//! console under attack also dials (its `connect` list names flight and
//! the tap), and it dials flight itself to inject. Every pair still has a
//! single dialler: console → flight, console → tap, tap → flight.

use std::net::TcpListener;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use zenoh::pubsub::Subscriber;
use zenoh::{Config, Session};

/// A free TCP port on 127.0.0.1 (free when asked; bind it soon).
pub fn free_tcp_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    l.local_addr().expect("local address").port()
}

/// One recorded frame: the key it was published on and its bytes.
pub type Frame = (String, Vec<u8>);

/// The wiretap.
pub struct Tap {
    session: Session,
    _subscriber: Subscriber<()>,
    frames: Arc<Mutex<Vec<Frame>>>,
}

impl Tap {
    /// Listens on `listen`, dials `flight`, and records `key_expr`.
    pub async fn start(listen: &str, flight: &str, key_expr: &str) -> Tap {
        let mut config = Config::default();
        for (key, value) in [
            ("mode", "\"peer\"".to_string()),
            ("listen/endpoints", format!("[{listen:?}]")),
            ("connect/endpoints", format!("[{flight:?}]")),
            ("scouting/multicast/enabled", "false".to_string()),
        ] {
            config
                .insert_json5(key, &value)
                .unwrap_or_else(|e| panic!("tap config {key}: {e}"));
        }
        let session = zenoh::open(config).await.expect("tap session");
        let frames: Arc<Mutex<Vec<Frame>>> = Arc::default();
        let sink = frames.clone();
        let subscriber = session
            .declare_subscriber(key_expr.to_string())
            .callback(move |s| {
                let f = (
                    s.key_expr().to_string(),
                    s.payload().to_bytes().into_owned(),
                );
                sink.lock().unwrap_or_else(PoisonError::into_inner).push(f);
            })
            .await
            .expect("tap subscriber");
        Tap {
            session,
            _subscriber: subscriber,
            frames,
        }
    }

    /// Every frame heard so far.
    pub fn frames(&self) -> Vec<Frame> {
        self.frames
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Publishes `bytes` on `key`.
    pub async fn put(&self, key: &str, bytes: Vec<u8>) {
        self.session
            .put(key.to_string(), bytes)
            .await
            .expect("tap put");
    }

    /// Leaves the network.
    pub async fn close(self) {
        let _ = self.session.close().await;
    }
}

/// A session of its own (a certified console's, a flight's: whatever
/// `config` shows), subscribed to each of a few key expressions, counting
/// what each hears: for access-control tests. Give a subscription that
/// must hear nothing a listener of its own, since zenoh hands a sample a
/// session receives to every matching subscriber in that session.
pub struct Listener {
    session: Session,
    heard: Vec<(String, Arc<AtomicUsize>)>,
    _subscribers: Vec<Subscriber<()>>,
}

impl Listener {
    /// Opens the session and subscribes.
    pub async fn open(config: Config, key_exprs: &[String]) -> Listener {
        let session = zenoh::open(config).await.expect("listener session");
        let mut heard = Vec::new();
        let mut subscribers = Vec::new();
        for k in key_exprs {
            let n = Arc::new(AtomicUsize::new(0));
            let count = n.clone();
            subscribers.push(
                session
                    .declare_subscriber(k.clone())
                    .callback(move |_| {
                        count.fetch_add(1, Ordering::Relaxed);
                    })
                    .await
                    .expect("subscriber"),
            );
            heard.push((k.clone(), n));
        }
        Listener {
            session,
            heard,
            _subscribers: subscribers,
        }
    }

    /// Publishes `bytes` on `key` from this session (a forgery attempt).
    pub async fn put(&self, key: &str, bytes: Vec<u8>) {
        self.session
            .put(key.to_string(), bytes)
            .await
            .expect("listener put");
    }

    /// Samples heard on `key_expr` so far.
    pub fn heard(&self, key_expr: &str) -> usize {
        self.heard
            .iter()
            .find(|(k, _)| k == key_expr)
            .map_or(0, |(_, n)| n.load(Ordering::Relaxed))
    }

    /// Leaves the network.
    pub async fn close(self) {
        let _ = self.session.close().await;
    }
}
