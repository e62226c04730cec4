//! A small TCP relay between the console's zenoh session and flight's, to
//! break the transport underneath the link the way networks break it.
//!
//! The console dials the relay; the relay dials flight and copies bytes
//! both ways. Three modes: **pass**; **cut**, a hard cut: every open
//! connection is closed at once and new ones are refused until the mode
//! changes (zenoh sees its TCP link die and redials); **stall**, a silent
//! stall: connections stay open but no byte moves either way (zenoh sees
//! nothing but silence until its lease runs out). A stall holds the bytes
//! read before it (at most one buffer per direction) and sends them when
//! it ends, as a network queue would.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;

/// What the relay does with traffic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RelayMode {
    /// Copy bytes both ways.
    Pass,
    /// Close every connection; refuse new ones.
    Cut,
    /// Keep connections open; move nothing.
    Stall,
}

/// The relay's counters.
#[derive(Debug, Default)]
pub struct RelayStats {
    /// Connections accepted and dialled through.
    pub connections: AtomicU64,
    /// Connections refused or closed by a cut.
    pub cut: AtomicU64,
    /// Bytes copied, both directions.
    pub bytes: AtomicU64,
}

/// A running relay; dropping it stops accepting (open connections end
/// with the runtime).
#[derive(Debug)]
pub struct Relay {
    /// Where consoles dial.
    pub listen: SocketAddr,
    mode: watch::Sender<RelayMode>,
    /// The counters.
    pub stats: Arc<RelayStats>,
    task: tokio::task::JoinHandle<()>,
}

impl Relay {
    /// Listens on a free loopback port and relays to `target`.
    pub async fn start(target: SocketAddr) -> std::io::Result<Relay> {
        let listener = TcpListener::bind(("127.0.0.1", 0)).await?;
        let listen = listener.local_addr()?;
        let (mode, rx) = watch::channel(RelayMode::Pass);
        let stats = Arc::new(RelayStats::default());
        let task = tokio::spawn(accept(listener, target, rx, Arc::clone(&stats)));
        Ok(Relay {
            listen,
            mode,
            stats,
            task,
        })
    }

    /// The zenoh endpoint a console dials instead of `dialled` (flight's):
    /// the relay's address with `dialled`'s protocol, so a TLS session
    /// stays TLS end to end through it.
    pub fn endpoint_for(&self, dialled: &str) -> String {
        let protocol = dialled.split_once('/').map_or("tcp", |(p, _)| p);
        format!("{protocol}/{}", self.listen)
    }

    /// Changes the mode for every connection at once.
    pub fn set(&self, mode: RelayMode) {
        self.mode.send_replace(mode);
    }

    /// The mode now.
    pub fn mode(&self) -> RelayMode {
        *self.mode.borrow()
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.task.abort();
    }
}

async fn accept(
    listener: TcpListener,
    target: SocketAddr,
    mode: watch::Receiver<RelayMode>,
    stats: Arc<RelayStats>,
) {
    loop {
        let Ok((inbound, _)) = listener.accept().await else {
            continue;
        };
        if *mode.borrow() == RelayMode::Cut {
            stats.cut.fetch_add(1, Ordering::Relaxed);
            drop(inbound);
            continue;
        }
        let mode = mode.clone();
        let stats = Arc::clone(&stats);
        tokio::spawn(async move {
            let Ok(outbound) = TcpStream::connect(target).await else {
                return;
            };
            let _ = inbound.set_nodelay(true);
            let _ = outbound.set_nodelay(true);
            stats.connections.fetch_add(1, Ordering::Relaxed);
            let (ri, wi) = inbound.into_split();
            let (ro, wo) = outbound.into_split();
            let up = pipe(ri, wo, mode.clone(), Arc::clone(&stats));
            let down = pipe(ro, wi, mode, Arc::clone(&stats));
            // Either direction ending (a cut, a close) ends both.
            tokio::select! {
                () = up => {}
                () = down => {}
            }
        });
    }
}

/// Copies `from` to `to` while the mode allows; returns on a cut, an
/// error or the end of the stream.
async fn pipe(
    mut from: tokio::net::tcp::OwnedReadHalf,
    mut to: tokio::net::tcp::OwnedWriteHalf,
    mut mode: watch::Receiver<RelayMode>,
    stats: Arc<RelayStats>,
) {
    let mut buf = vec![0u8; 16 * 1024];
    loop {
        // Wait while stalled; leave on a cut.
        loop {
            let now = *mode.borrow_and_update();
            match now {
                RelayMode::Pass => break,
                RelayMode::Cut => {
                    stats.cut.fetch_add(1, Ordering::Relaxed);
                    return;
                }
                RelayMode::Stall => {}
            }
            if mode.changed().await.is_err() {
                return;
            }
        }
        let n = tokio::select! {
            r = from.read(&mut buf) => match r {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            },
            changed = mode.changed() => {
                if changed.is_err() {
                    return;
                }
                continue;
            }
        };
        // Bytes read just before a stall wait for its end.
        loop {
            let now = *mode.borrow_and_update();
            match now {
                RelayMode::Pass => break,
                RelayMode::Cut => {
                    stats.cut.fetch_add(1, Ordering::Relaxed);
                    return;
                }
                RelayMode::Stall => {
                    if mode.changed().await.is_err() {
                        return;
                    }
                }
            }
        }
        if to.write_all(&buf[..n]).await.is_err() {
            return;
        }
        stats.bytes.fetch_add(n as u64, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    async fn echo_server() -> SocketAddr {
        let l = TcpListener::bind(("127.0.0.1", 0)).await.unwrap();
        let addr = l.local_addr().unwrap();
        tokio::spawn(async move {
            loop {
                let (mut s, _) = l.accept().await.unwrap();
                tokio::spawn(async move {
                    let mut b = [0u8; 64];
                    while let Ok(n) = s.read(&mut b).await {
                        if n == 0 || s.write_all(&b[..n]).await.is_err() {
                            break;
                        }
                    }
                });
            }
        });
        addr
    }

    #[tokio::test]
    async fn a_console_dials_the_relay_in_flights_protocol() {
        let relay = Relay::start(echo_server().await).await.unwrap();
        let port = relay.listen.port();
        assert_eq!(
            relay.endpoint_for("tls/flight.lab:7447"),
            format!("tls/127.0.0.1:{port}")
        );
        assert_eq!(
            relay.endpoint_for("tcp/127.0.0.1:7447"),
            format!("tcp/127.0.0.1:{port}")
        );
    }

    #[tokio::test]
    async fn the_relay_passes_stalls_without_loss_and_cuts_hard() {
        let relay = Relay::start(echo_server().await).await.unwrap();
        let mut c = TcpStream::connect(relay.listen).await.unwrap();
        c.write_all(b"ping").await.unwrap();
        let mut b = [0u8; 4];
        c.read_exact(&mut b).await.unwrap();
        assert_eq!(&b, b"ping");

        relay.set(RelayMode::Stall);
        c.write_all(b"held").await.unwrap();
        let stalled = tokio::time::timeout(Duration::from_millis(300), c.read_exact(&mut b)).await;
        assert!(stalled.is_err(), "nothing moves during a stall");
        relay.set(RelayMode::Pass);
        c.read_exact(&mut b).await.unwrap();
        assert_eq!(&b, b"held", "the stalled bytes arrive after it");

        relay.set(RelayMode::Cut);
        let mut rest = Vec::new();
        let n = tokio::time::timeout(Duration::from_secs(5), c.read_to_end(&mut rest))
            .await
            .expect("a cut closes the connection")
            .unwrap_or(0);
        assert_eq!(n, 0);
        // Refused while cut: the connection is closed at once.
        let mut d = TcpStream::connect(relay.listen).await.unwrap();
        let n = tokio::time::timeout(Duration::from_secs(5), d.read(&mut b))
            .await
            .expect("refused at once")
            .unwrap_or(0);
        assert_eq!(n, 0);
        relay.set(RelayMode::Pass);
        let mut e = TcpStream::connect(relay.listen).await.unwrap();
        e.write_all(b"back").await.unwrap();
        e.read_exact(&mut b).await.unwrap();
        assert_eq!(&b, b"back");
        assert!(relay.stats.cut.load(Ordering::Relaxed) >= 2);
    }
}
