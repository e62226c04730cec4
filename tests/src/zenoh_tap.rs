//! A third party on the zenoh network, for attack tests: it dials flight
//! like any console would, records every uplink frame it hears (a
//! wiretap), and publishes frames of its choice (replays, forgeries). It
//! holds no key; what it sends is either a copy of a genuine frame or
//! sealed with the wrong key.

use std::net::TcpListener;
use std::sync::{Arc, Mutex, PoisonError};

use ptwl_common::link::transport::config::{Role, TransportConfig, session_config};
use zenoh::Session;
use zenoh::pubsub::Subscriber;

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
    /// Dials `transport`'s connect endpoints and records `key_expr`.
    pub async fn connect(transport: &TransportConfig, key_expr: &str) -> Tap {
        let config = session_config(transport, Role::Ground).expect("tap config");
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
