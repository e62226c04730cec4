//! The ATI Net F/T RDT client: its own thread, streaming records and
//! publishing the newest wrench.
//!
//! The thread asks the sensor to stream (`start`, sample count 0 = endless),
//! receives 36-byte records, converts counts with the configured
//! [`CountsPerUnit`], stamps each sample with its receive time on the shared
//! [`FlightClock`], and publishes it into a [`latest`] slot
//! the EGM loop reads without waiting. It counts sequence gaps, duplicates,
//! sequence restarts, undecodable records, records with a fault status and
//! datagrams from elsewhere; flags the stream stale when no record has come
//! for the staleness limit; re-sends `start` while the stream stays silent
//! (the sensor rebooted, or the first request was lost); and sends `stop`
//! when shut down.
//!
//! A record whose status word reports a fault is counted but not published:
//! the core then sees the previous sample age and trips on stale data,
//! rather than steering on a reading the sensor itself disowns.

use std::io;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use ptwl_control::netft::{
    Command, CountsPerUnit, RECORD_LEN, RdtRecord, decode_record, encode_request,
};
use ptwl_control::wrench::WrenchSample;

use super::clock::FlightClock;
use super::wrench_source::NetFtWrench;
use ptwl_control::latest::{self, Publisher};

/// Receive buffer size: larger than any UDP payload, so a record that is
/// too long is seen as too long rather than cut to 36 bytes.
const RECEIVE_BUFFER: usize = 65_536;

/// Longest the thread sleeps in one receive, so shutdown and the silence
/// checks are never late by more than this.
const MAX_POLL: Duration = Duration::from_millis(20);

/// What the client needs to know.
#[derive(Clone, Debug, PartialEq)]
pub struct NetFtClientConfig {
    /// The sensor's RDT address (port [`RDT_PORT`](ptwl_control::netft::RDT_PORT)
    /// on a real sensor).
    pub sensor: SocketAddr,
    /// Local address to bind; `None` binds an ephemeral port on the
    /// unspecified address of the sensor's family.
    pub bind: Option<SocketAddr>,
    /// The sensor's calibration scale.
    pub counts: CountsPerUnit,
    /// No record for this long flags the stream stale.
    pub stale_after: Duration,
    /// No record for this long (since the last record or the last request)
    /// re-sends the start request.
    pub restart_after: Duration,
}

/// Live counters of the client, shared with whoever watches it.
#[derive(Debug, Default)]
pub struct NetFtStats {
    records: AtomicU64,
    published: AtomicU64,
    lost: AtomicU64,
    duplicates: AtomicU64,
    sequence_restarts: AtomicU64,
    bad_records: AtomicU64,
    status_faults: AtomicU64,
    last_fault_status: AtomicU32,
    foreign: AtomicU64,
    start_requests: AtomicU64,
    stop_requests: AtomicU64,
    send_errors: AtomicU64,
    receive_errors: AtomicU64,
    stale_events: AtomicU64,
    stale: AtomicBool,
}

/// A copy of [`NetFtStats`] at one moment.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct NetFtCounters {
    /// Records decoded.
    pub records: u64,
    /// Samples published (healthy, not duplicated records).
    pub published: u64,
    /// Records missing from the sequence (gaps in `rdt_sequence`).
    pub lost: u64,
    /// Records repeating the previous `rdt_sequence`.
    pub duplicates: u64,
    /// Times `rdt_sequence` went backwards (the stream restarted).
    pub sequence_restarts: u64,
    /// Datagrams from the sensor that are not 36-byte records.
    pub bad_records: u64,
    /// Records whose status word reports a fault (not published).
    pub status_faults: u64,
    /// The last fault status word seen (0 if none).
    pub last_fault_status: u32,
    /// Datagrams from an address other than the sensor's (ignored).
    pub foreign: u64,
    /// Start requests sent (the first one and every re-send).
    pub start_requests: u64,
    /// Stop requests sent.
    pub stop_requests: u64,
    /// Requests the socket refused to send.
    pub send_errors: u64,
    /// Receive errors other than the poll timeout.
    pub receive_errors: u64,
    /// Times the stream went stale.
    pub stale_events: u64,
    /// True while no record has arrived within the staleness limit.
    pub stale: bool,
}

impl NetFtStats {
    /// The counters now.
    pub fn counters(&self) -> NetFtCounters {
        let r = |a: &AtomicU64| a.load(Ordering::Relaxed);
        NetFtCounters {
            records: r(&self.records),
            published: r(&self.published),
            lost: r(&self.lost),
            duplicates: r(&self.duplicates),
            sequence_restarts: r(&self.sequence_restarts),
            bad_records: r(&self.bad_records),
            status_faults: r(&self.status_faults),
            last_fault_status: self.last_fault_status.load(Ordering::Relaxed),
            foreign: r(&self.foreign),
            start_requests: r(&self.start_requests),
            stop_requests: r(&self.stop_requests),
            send_errors: r(&self.send_errors),
            receive_errors: r(&self.receive_errors),
            stale_events: r(&self.stale_events),
            stale: self.stale.load(Ordering::Relaxed),
        }
    }
}

fn bump(a: &AtomicU64) {
    a.fetch_add(1, Ordering::Relaxed);
}

/// A running Net F/T client thread. Dropping it shuts it down (and sends
/// the stop request) like [`NetFtClient::shutdown`].
#[derive(Debug)]
pub struct NetFtClient {
    stop: Arc<AtomicBool>,
    stats: Arc<NetFtStats>,
    local: SocketAddr,
    thread: Option<JoinHandle<()>>,
}

impl NetFtClient {
    /// Binds the socket, starts the `netft` thread (which sends the start
    /// request at once) and returns the client with the wrench source the
    /// EGM loop reads.
    pub fn spawn(config: NetFtClientConfig, clock: FlightClock) -> io::Result<(Self, NetFtWrench)> {
        let bind = config.bind.unwrap_or(match config.sensor {
            SocketAddr::V4(_) => SocketAddr::from((Ipv4Addr::UNSPECIFIED, 0)),
            SocketAddr::V6(_) => SocketAddr::from((Ipv6Addr::UNSPECIFIED, 0)),
        });
        let socket = UdpSocket::bind(bind)?;
        let shortest = config.stale_after.min(config.restart_after);
        socket.set_read_timeout(Some(
            (shortest / 4).clamp(Duration::from_millis(1), MAX_POLL),
        ))?;
        let local = socket.local_addr()?;
        let (publisher, latest) = latest::slot(None);
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(NetFtStats::default());
        let worker = Worker {
            socket,
            config,
            clock,
            publisher,
            stats: Arc::clone(&stats),
            stop: Arc::clone(&stop),
        };
        let thread = thread::Builder::new()
            .name("netft".into())
            .spawn(move || worker.run())?;
        Ok((
            Self {
                stop,
                stats,
                local,
                thread: Some(thread),
            },
            NetFtWrench::new(latest),
        ))
    }

    /// The local address records are received on.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// The live counters.
    pub fn stats(&self) -> Arc<NetFtStats> {
        Arc::clone(&self.stats)
    }

    /// Stops the thread, which sends the stop request before it ends, and
    /// returns the final counters.
    pub fn shutdown(mut self) -> NetFtCounters {
        self.stop_and_join();
        self.stats.counters()
    }

    fn stop_and_join(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("the Net F/T thread panicked");
        }
    }
}

impl Drop for NetFtClient {
    fn drop(&mut self) {
        self.stop_and_join();
    }
}

/// The state the `netft` thread owns.
struct Worker {
    socket: UdpSocket,
    config: NetFtClientConfig,
    clock: FlightClock,
    publisher: Publisher<Option<WrenchSample>>,
    stats: Arc<NetFtStats>,
    stop: Arc<AtomicBool>,
}

impl Worker {
    fn request(&self, command: Command) {
        let bytes = encode_request(command, 0);
        let counter = match command {
            Command::StartStreaming => &self.stats.start_requests,
            Command::Stop => &self.stats.stop_requests,
        };
        match self.socket.send_to(&bytes, self.config.sensor) {
            Ok(_) => bump(counter),
            Err(e) => {
                bump(&self.stats.send_errors);
                tracing::warn!(sensor = %self.config.sensor, "Net F/T {command:?} request not sent: {e}");
            }
        }
    }

    fn run(mut self) {
        let mut buf = vec![0u8; RECEIVE_BUFFER];
        let mut last_sequence: Option<u32> = None;
        let mut last_record: Option<Instant> = None;
        self.request(Command::StartStreaming);
        let started = Instant::now();
        let mut last_request = started;
        while !self.stop.load(Ordering::Relaxed) {
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) if from == self.config.sensor => {
                    let at = Instant::now();
                    if let Some(rec) = self.record(&buf[..n], &mut last_sequence) {
                        last_record = Some(at);
                        if self.stats.stale.swap(false, Ordering::Relaxed) {
                            tracing::info!(sensor = %self.config.sensor, "Net F/T stream resumed");
                        }
                        if rec.is_healthy() {
                            let sample = WrenchSample {
                                wrench: self.config.counts.to_wrench(&rec.counts),
                                received: self.clock.at(at),
                            };
                            self.publisher.publish(Some(sample));
                            bump(&self.stats.published);
                        }
                    }
                }
                Ok(_) => bump(&self.stats.foreign),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) => {}
                Err(_) => bump(&self.stats.receive_errors),
            }
            let now = Instant::now();
            let silent_since = last_record.unwrap_or(started);
            if now.duration_since(silent_since) > self.config.stale_after
                && !self.stats.stale.swap(true, Ordering::Relaxed)
            {
                bump(&self.stats.stale_events);
                tracing::warn!(
                    sensor = %self.config.sensor,
                    "Net F/T stream stale: no record for {:?}",
                    now.duration_since(silent_since)
                );
            }
            let quiet_since = last_record.map_or(last_request, |r| r.max(last_request));
            if now.duration_since(quiet_since) > self.config.restart_after {
                tracing::info!(sensor = %self.config.sensor, "re-sending the Net F/T start request");
                self.request(Command::StartStreaming);
                last_request = now;
            }
        }
        self.request(Command::Stop);
    }

    /// Decodes one datagram from the sensor and follows the sequence;
    /// returns the record unless it is undecodable or a duplicate.
    fn record(&self, bytes: &[u8], last_sequence: &mut Option<u32>) -> Option<RdtRecord> {
        let Ok(rec) = decode_record(bytes) else {
            debug_assert_ne!(bytes.len(), RECORD_LEN);
            bump(&self.stats.bad_records);
            return None;
        };
        bump(&self.stats.records);
        if let Some(last) = *last_sequence {
            let ahead = rec.rdt_sequence.wrapping_sub(last);
            if ahead == 0 {
                bump(&self.stats.duplicates);
                return None;
            } else if ahead > u32::MAX / 2 {
                bump(&self.stats.sequence_restarts);
            } else {
                self.stats
                    .lost
                    .fetch_add(u64::from(ahead - 1), Ordering::Relaxed);
            }
        }
        *last_sequence = Some(rec.rdt_sequence);
        if !rec.is_healthy() {
            bump(&self.stats.status_faults);
            self.stats
                .last_fault_status
                .store(rec.status, Ordering::Relaxed);
        }
        Some(rec)
    }
}
