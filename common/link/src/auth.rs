//! Frame authentication: HMAC-SHA256 with a shared key from a key file.
//!
//! Every frame, both directions, carries a tag over its canonical bytes
//! (header plus message: everything but the tag). Commands move a robot, so
//! flight must refuse anything it cannot attribute to a holder of the
//! mission key; acks and status are tagged too, so a forged "completed"
//! cannot mislead the operator. Verification is constant time
//! ([`hmac::Mac::verify_slice`]). Replays of genuine frames are caught one
//! layer up, by sequence numbers, attempt numbers, epochs and expiry (see
//! [`super::receiver`]).
//!
//! Running without a key is possible only through [`DevelopmentMode`], a
//! value that has to be built on purpose by a call whose name says what it
//! does; an endpoint in that mode tells every peer so in its heartbeats and
//! logs an event, and a keyed endpoint refuses its untagged frames.
//!
//! Key files hold 64 hexadecimal characters (32 bytes) and nothing else but
//! surrounding whitespace; [`LinkKey::write_new`] makes one for the demo.

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;

use crate::envelope::{Message, Tag, WireError, attach_tag, decode, encode_canonical};

type HmacSha256 = Hmac<Sha256>;

/// The shared 256-bit mission key. Its `Debug` never shows the bytes.
#[derive(Clone, PartialEq, Eq)]
pub struct LinkKey([u8; 32]);

impl fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("LinkKey(<redacted>)")
    }
}

/// A key file that cannot be used; always names the file.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// Reading or writing failed.
    #[error("key file {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The content is not 64 hex characters.
    #[error("key file {}: {problem}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The OS random source failed while generating a key.
    #[error("cannot generate a key: {0}")]
    Random(String),
}

impl LinkKey {
    /// Key length in bytes.
    pub const LEN: usize = 32;

    /// Wraps raw key bytes.
    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        Self(bytes)
    }

    /// Parses 64 hex characters (surrounding whitespace ignored).
    pub fn from_hex(text: &str) -> Result<Self, String> {
        let text = text.trim();
        if text.len() != 2 * Self::LEN {
            return Err(format!(
                "expected {} hexadecimal characters (32 bytes), found {}",
                2 * Self::LEN,
                text.chars().count()
            ));
        }
        let mut out = [0u8; 32];
        for (i, pair) in text.as_bytes().chunks(2).enumerate() {
            let hi = hex_digit(pair[0]);
            let lo = hex_digit(pair[1]);
            match (hi, lo) {
                (Some(h), Some(l)) => out[i] = (h << 4) | l,
                _ => {
                    return Err(format!(
                        "character {} is not hexadecimal",
                        2 * i + usize::from(hi.is_some()) + 1
                    ));
                }
            }
        }
        Ok(Self(out))
    }

    /// The key as 64 lower-case hex characters.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Reads a key file.
    pub fn load(path: &Path) -> Result<Self, KeyError> {
        let text = std::fs::read_to_string(path).map_err(|source| KeyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_hex(&text).map_err(|problem| KeyError::Format {
            path: path.to_path_buf(),
            problem,
        })
    }

    /// A fresh key from the operating system's random source.
    pub fn generate() -> Result<Self, KeyError> {
        use rand::TryRng;
        let mut bytes = [0u8; 32];
        rand::rngs::SysRng
            .try_fill_bytes(&mut bytes)
            .map_err(|e| KeyError::Random(e.to_string()))?;
        Ok(Self(bytes))
    }

    /// Generates a key and writes it to a new file (never overwrites one),
    /// readable by the owner only on Unix; for the demo and first setup.
    pub fn write_new(path: &Path) -> Result<Self, KeyError> {
        let key = Self::generate()?;
        let io = |source| KeyError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = create_secret_file(path).map_err(io)?;
        writeln!(file, "{}", key.to_hex()).map_err(io)?;
        file.sync_all().map_err(io)?;
        Ok(key)
    }

    /// HMAC state keyed with this key. HMAC zero-pads keys shorter than the
    /// hash block (RFC 2104), which is exactly what filling the block-sized
    /// key array does, so this is infallible where `new_from_slice` is not
    /// in its signature.
    fn mac(&self) -> HmacSha256 {
        let mut block = hmac::digest::Key::<HmacSha256>::default();
        block[..Self::LEN].copy_from_slice(&self.0);
        HmacSha256::new(&block)
    }
}

/// Creates a new file for a secret (a link key, a TLS private key):
/// never over an existing one, and readable by its owner only on Unix.
pub fn create_secret_file(path: &Path) -> std::io::Result<std::fs::File> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    options.open(path)
}

fn hex_digit(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// Proof that someone chose, in code, to run the link unauthenticated. The
/// only constructor says so in its name; [`DevelopmentMode::WARNING`] is the
/// text a driver must print.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DevelopmentMode(());

impl DevelopmentMode {
    /// What a driver prints (and keeps on screen) in this mode.
    pub const WARNING: &'static str = "LINK UNAUTHENTICATED (development mode): any host that can \
         reach the link can command the robot. Never use this with real hardware.";

    /// Opts in to unauthenticated running.
    pub fn accept_unauthenticated_link() -> Self {
        Self(())
    }
}

/// Why a frame's tag was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AuthError {
    /// The frame has no tag and this endpoint runs with a key.
    #[error(
        "untagged frame refused: the peer runs unauthenticated (development mode) or is not ours"
    )]
    MissingTag,
    /// The tag does not match: wrong key, corruption or forgery.
    #[error("authentication tag does not match (wrong key, corruption or forgery)")]
    BadTag,
}

/// Why received bytes were not accepted.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum OpenError {
    /// Not a frame this build can read.
    #[error(transparent)]
    Wire(#[from] WireError),
    /// A frame, but not authentic.
    #[error(transparent)]
    Auth(#[from] AuthError),
}

#[derive(Clone, Debug, PartialEq, Eq)]
enum Mode {
    Keyed(LinkKey),
    Development,
}

/// Tags outgoing frames and checks incoming ones, for one endpoint.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Authenticator {
    mode: Mode,
}

impl Authenticator {
    /// Authenticates with the shared key.
    pub fn keyed(key: LinkKey) -> Self {
        Self {
            mode: Mode::Keyed(key),
        }
    }

    /// No authentication, on purpose.
    pub fn development(_: DevelopmentMode) -> Self {
        Self {
            mode: Mode::Development,
        }
    }

    /// False in development mode.
    pub fn is_authenticated(&self) -> bool {
        matches!(self.mode, Mode::Keyed(_))
    }

    /// The tag for `canonical` bytes.
    pub fn tag(&self, canonical: &[u8]) -> Tag {
        match &self.mode {
            Mode::Keyed(k) => {
                let mut mac = k.mac();
                mac.update(canonical);
                Tag::HmacSha256(mac.finalize().into_bytes().into())
            }
            Mode::Development => Tag::None,
        }
    }

    /// Checks `tag` against `canonical`, in constant time.
    pub fn verify(&self, canonical: &[u8], tag: &Tag) -> Result<(), AuthError> {
        match (&self.mode, tag) {
            (Mode::Keyed(k), Tag::HmacSha256(t)) => {
                let mut mac = k.mac();
                mac.update(canonical);
                mac.verify_slice(t).map_err(|_| AuthError::BadTag)
            }
            (Mode::Keyed(_), Tag::None) => Err(AuthError::MissingTag),
            // Without a key nothing can be checked: accept, loudly (the
            // endpoint reports the mode).
            (Mode::Development, _) => Ok(()),
        }
    }

    /// Encodes and tags a message into a frame.
    pub fn seal(&self, message: &Message) -> Result<Vec<u8>, WireError> {
        let canonical = encode_canonical(message)?;
        let tag = self.tag(&canonical);
        attach_tag(canonical, &tag)
    }

    /// Decodes a frame and checks its tag.
    pub fn open(&self, bytes: &[u8]) -> Result<Message, OpenError> {
        let d = decode(bytes)?;
        self.verify(d.canonical, &d.tag)?;
        Ok(d.message)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::LinkTime;
    use crate::cop::CommandEnvelope;
    use crate::events::EventRequest;
    use crate::heartbeat::{Echo, GroundHeartbeat, HeartbeatTimes};
    use crate::ids::{CommandId, FlightEpoch, Lane, SessionId};
    use crate::test_support::{console, sample_commands};

    fn key() -> LinkKey {
        let mut b = [0u8; 32];
        for (i, v) in b.iter_mut().enumerate() {
            *v = i as u8;
        }
        LinkKey::from_bytes(b)
    }

    fn msg() -> Message {
        Message::EventRequest(EventRequest {
            console: console("ops-1"),
            flight_epoch: FlightEpoch(3),
            from_seq: 10,
        })
    }

    #[test]
    fn the_tag_is_standard_hmac_sha256() {
        // Python: hmac.new(bytes(range(32)), b"ptwl", hashlib.sha256).hexdigest()
        let Tag::HmacSha256(t) = Authenticator::keyed(key()).tag(b"ptwl") else {
            panic!("keyed authenticator must tag");
        };
        let hex: String = t.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            hex,
            "cc383c5428d264e3e62bbd8b027e01081afc008ff9c3c89418db80709056416f"
        );
        let mut reference = HmacSha256::new_from_slice(&key().0).unwrap();
        reference.update(b"ptwl");
        assert_eq!(&reference.finalize().into_bytes()[..], &t[..]);
    }

    #[test]
    fn sealed_frames_open_and_any_flipped_bit_is_refused() {
        let a = Authenticator::keyed(key());
        let frame = a.seal(&msg()).unwrap();
        assert_eq!(a.open(&frame).unwrap(), msg());
        for i in 3..frame.len() {
            let mut f = frame.clone();
            f[i] ^= 0x01;
            assert!(a.open(&f).is_err(), "flip at byte {i} accepted");
        }
        let other = Authenticator::keyed(LinkKey::from_bytes([7; 32]));
        assert_eq!(
            other.open(&frame).unwrap_err(),
            OpenError::Auth(AuthError::BadTag)
        );
    }

    #[test]
    fn development_mode_is_explicit_and_refused_by_keyed_peers() {
        let dev = Authenticator::development(DevelopmentMode::accept_unauthenticated_link());
        assert!(!dev.is_authenticated());
        let frame = dev.seal(&msg()).unwrap();
        assert_eq!(dev.open(&frame).unwrap(), msg());
        assert_eq!(
            Authenticator::keyed(key()).open(&frame).unwrap_err(),
            OpenError::Auth(AuthError::MissingTag)
        );
        assert!(DevelopmentMode::WARNING.contains("UNAUTHENTICATED"));
        let _ = LinkTime::ZERO;
    }

    #[test]
    fn key_files_load_and_errors_name_the_file() {
        let dir = std::env::temp_dir().join(format!("ptwl-key-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("link.key");
        let _ = std::fs::remove_file(&path);
        let k = LinkKey::write_new(&path).unwrap();
        assert_eq!(LinkKey::load(&path).unwrap(), k);
        assert!(matches!(
            LinkKey::write_new(&path),
            Err(KeyError::Io { .. })
        ));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_eq!(mode & 0o077, 0, "key file readable by others: {mode:o}");
        }

        let bad = dir.join("short.key");
        std::fs::write(&bad, "abcd\n").unwrap();
        let e = LinkKey::load(&bad).unwrap_err().to_string();
        assert!(e.contains("short.key") && e.contains("found 4"), "{e}");
        let mut text = "0".repeat(64);
        text.replace_range(10..11, "g");
        std::fs::write(&bad, &text).unwrap();
        let e = LinkKey::load(&bad).unwrap_err().to_string();
        assert!(e.contains("character 11 is not hexadecimal"), "{e}");
        let missing = dir.join("missing.key");
        let e = LinkKey::load(&missing).unwrap_err().to_string();
        assert!(e.contains("missing.key"), "{e}");
        assert_eq!(LinkKey::from_hex(&k.to_hex()).unwrap(), k);
        assert_eq!(format!("{k:?}"), "LinkKey(<redacted>)");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn frames_are_compact_next_to_json() {
        let a = Authenticator::keyed(LinkKey::from_bytes([1; 32]));
        let big = 1_700_000_000_000_000;
        let t = LinkTime::from_secs(1.7e9);
        let mut messages: Vec<Message> = sample_commands()
            .into_iter()
            .map(|command| {
                Message::Command(CommandEnvelope {
                    console: console("ops-1"),
                    id: CommandId {
                        session: SessionId(big),
                        lane: Lane::Queued,
                        seq: 1234,
                    },
                    flight_epoch: FlightEpoch(big),
                    created_at: t,
                    expires_at: t.plus(300.0),
                    attempt: 1,
                    command,
                })
            })
            .collect();
        messages.push(Message::GroundHeartbeat(GroundHeartbeat {
            console: console("ops-1"),
            session: SessionId(big),
            times: HeartbeatTimes {
                seq: 100,
                sent_at: t,
                echo: Some(Echo {
                    peer_seq: 99,
                    peer_sent_at: t,
                    received_at: t,
                }),
            },
        }));
        for m in &messages {
            let sealed = a.seal(m).unwrap().len();
            let json = serde_json::to_string(m).unwrap().len();
            assert!(
                sealed <= 300 && 2 * sealed < json,
                "{:?}: {sealed} vs json {json}",
                m.kind()
            );
        }
    }
}
