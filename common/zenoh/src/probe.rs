//! Why a console hears nothing from flight, when one look at the socket
//! can tell: zenoh re-dials silently, so a console dialling plain TCP at a
//! flight that listens with TLS (or a port nobody serves) would otherwise
//! show only "never heard".
//!
//! The look is one TCP connection to a `tcp/` endpoint: refused means
//! nothing listens there; accepted, it sends a few bytes that are neither
//! a zenoh frame nor a TLS record, and a TLS server answers those with an
//! alert record (content type 21) before it closes, which a zenoh TCP
//! listener never sends. Anything else (a timeout, a silent close) tells
//! nothing and is not reported.

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// How long each step of the look may take.
const STEP: Duration = Duration::from_secs(2);

/// A TLS record of type alert, then the protocol's major version.
const TLS_ALERT: [u8; 2] = [21, 3];

/// Bytes no TLS server takes for a record: content type 0 is undefined.
const NOT_A_RECORD: [u8; 8] = [0, 0, 0, 0, 0, 0, 0, 0];

/// What the look found at `endpoint`, as one line for the operator; `None`
/// when the endpoint is not plain TCP or the look tells nothing.
pub async fn diagnose(endpoint: &str) -> Option<String> {
    let address = endpoint.strip_prefix("tcp/")?;
    let address = address.split(['?', '#']).next()?;
    let connect = tokio::time::timeout(STEP, TcpStream::connect(address)).await;
    let mut stream = match connect {
        Ok(Ok(s)) => s,
        Ok(Err(e)) => return Some(format!("nothing listens at {endpoint}: {e}")),
        Err(_) => return None,
    };
    stream.write_all(&NOT_A_RECORD).await.ok()?;
    let mut head = [0u8; 2];
    match tokio::time::timeout(STEP, stream.read_exact(&mut head)).await {
        Ok(Ok(_)) if head == TLS_ALERT => Some(format!(
            "flight at {endpoint} answers in TLS: dial tls/{address} with the certificates of its authority (--tls DIR)"
        )),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::net::TcpListener;

    #[tokio::test]
    async fn a_tls_answer_and_a_closed_port_are_told_apart_from_silence() {
        // A server that answers like TLS: an alert record.
        let tls = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let tls_at = format!("tcp/{}", tls.local_addr().unwrap());
        tokio::spawn(async move {
            let (mut s, _) = tls.accept().await.unwrap();
            let mut buf = [0u8; 8];
            let _ = s.read_exact(&mut buf).await;
            let _ = s.write_all(&[21, 3, 3, 0, 2, 2, 50]).await;
        });
        let why = diagnose(&tls_at).await.expect("a TLS answer is told");
        assert!(
            why.contains("answers in TLS") && why.contains("tls/127.0.0.1"),
            "{why}"
        );

        // A server that reads and closes, as a zenoh listener would.
        let plain = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let plain_at = format!("tcp/{}", plain.local_addr().unwrap());
        tokio::spawn(async move {
            let (mut s, _) = plain.accept().await.unwrap();
            let mut buf = [0u8; 8];
            let _ = s.read_exact(&mut buf).await;
        });
        assert_eq!(diagnose(&plain_at).await, None);

        // A port nobody serves.
        let closed = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let closed_at = format!("tcp/{}", closed.local_addr().unwrap());
        drop(closed);
        let why = diagnose(&closed_at)
            .await
            .expect("a refused connection is told");
        assert!(why.contains("nothing listens"), "{why}");

        assert_eq!(
            diagnose("tls/127.0.0.1:1").await,
            None,
            "only plain TCP is probed"
        );
    }
}
