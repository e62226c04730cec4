//! Frame authentication: HMAC-SHA256 under keys derived from one mission
//! key, so that each console can speak only as itself.
//!
//! Every frame, both directions, carries a tag over its canonical bytes
//! (header plus message: everything but the tag). Commands move a robot, so
//! flight must refuse anything it cannot attribute to the console it names;
//! acks and status are tagged too, so a forged "completed" cannot mislead
//! the operator. Verification is constant time
//! ([`hmac::Mac::verify_slice`]). Replays of genuine frames are caught one
//! layer up, by sequence numbers, attempt numbers, epochs and expiry (see
//! [`super::receiver`]).
//!
//! Keys. Flight holds the mission key ([`LinkKey`]). Nothing is tagged
//! with it directly: each console's frames are tagged with that console's
//! uplink key, `HMAC(mission, "ptwl/uplink/" ‖ name)`, and flight's frames
//! with the downlink key, `HMAC(mission, "ptwl/downlink")`. A console may
//! be given the mission key file (the lab: one file for everything; it
//! derives its own two keys) or only its own console key file
//! ([`ConsoleKey`], written by `ptwl-flight keygen --console NAME`): then it
//! cannot tag a frame as any other console, because it lacks that console's
//! uplink key, and flight refuses the frame as forged. It can still read
//! and tag flight's frames (the downlink key is one for all consoles):
//! console-to-console impersonation of flight needs signatures, not MACs,
//! and is left to the transport's per-console certificates.
//!
//! Running without a key is possible only through [`DevelopmentMode`], a
//! value that has to be built on purpose by a call whose name says what it
//! does; an endpoint in that mode tells every peer so in its heartbeats and
//! logs an event, and a keyed endpoint refuses its untagged frames.
//!
//! Mission key files hold 64 hexadecimal characters (32 bytes) and nothing
//! else but surrounding whitespace; [`LinkKey::write_new`] makes one for the
//! demo. Console key files are described at [`ConsoleKey`].

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;

use crate::envelope::{Message, Tag, WireError, attach_tag, decode, encode_canonical};
use crate::ids::ConsoleId;

type HmacSha256 = Hmac<Sha256>;

/// A 256-bit key: the mission key, or one derived from it. Its `Debug`
/// never shows the bytes.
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
        if text.starts_with(ConsoleKey::HEADER) {
            return Err(KeyError::Format {
                path: path.to_path_buf(),
                problem: "a console's key file, not the mission key (flight needs the file \
                          `ptwl-flight keygen FILE` wrote)"
                    .into(),
            });
        }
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

    /// HMAC-SHA256 of `bytes` under this key.
    fn hmac(&self, bytes: &[u8]) -> [u8; 32] {
        let mut mac = self.mac();
        mac.update(bytes);
        mac.finalize().into_bytes().into()
    }

    /// Checks an HMAC-SHA256 of `bytes`, in constant time.
    fn check(&self, bytes: &[u8], tag: &[u8]) -> Result<(), AuthError> {
        let mut mac = self.mac();
        mac.update(bytes);
        mac.verify_slice(tag).map_err(|_| AuthError::BadTag)
    }

    /// The key console `console` tags its frames with (this being the
    /// mission key). Console names cannot hold `/`, so no two labels meet.
    pub fn uplink_key(&self, console: &ConsoleId) -> LinkKey {
        let label = format!("ptwl/uplink/{}", console.as_str());
        LinkKey(self.hmac(label.as_bytes()))
    }

    /// The key flight tags its frames with (this being the mission key).
    pub fn downlink_key(&self) -> LinkKey {
        LinkKey(self.hmac(b"ptwl/downlink"))
    }

    /// What console `console` needs of this mission key: its own uplink
    /// key and the downlink key.
    pub fn console_key(&self, console: &ConsoleId) -> ConsoleKey {
        ConsoleKey {
            console: console.clone(),
            uplink: self.uplink_key(console),
            downlink: self.downlink_key(),
        }
    }
}

/// One console's keys: its uplink key (it tags its frames with it) and the
/// downlink key (it checks flight's frames with it), without the mission
/// key, so a console holding only this cannot speak as another console.
///
/// The file (`ptwl-flight keygen --console NAME --mission FILE OUT`) is
/// three `name value` lines, `#` comments and blank lines aside:
///
/// ```text
/// # ptwl console key
/// console ops-1
/// uplink <64 hex characters>
/// downlink <64 hex characters>
/// ```
#[derive(Clone, PartialEq, Eq)]
pub struct ConsoleKey {
    console: ConsoleId,
    uplink: LinkKey,
    downlink: LinkKey,
}

impl fmt::Debug for ConsoleKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ConsoleKey({}, <redacted>)", self.console)
    }
}

impl ConsoleKey {
    /// The first line of every console key file; a mission-key reader that
    /// meets it says what the file is.
    pub const HEADER: &'static str = "# ptwl console key";

    /// The console these keys belong to.
    pub fn console(&self) -> &ConsoleId {
        &self.console
    }

    /// The file's text.
    pub fn to_text(&self) -> String {
        format!(
            "{}: for console {} alone (its --key)\nconsole {}\nuplink {}\ndownlink {}\n",
            Self::HEADER,
            self.console,
            self.console,
            self.uplink.to_hex(),
            self.downlink.to_hex()
        )
    }

    /// Parses a console key file's text; errors name the line.
    pub fn from_text(text: &str) -> Result<Self, String> {
        let (mut console, mut uplink, mut downlink) = (None, None, None);
        for (i, line) in text.lines().enumerate() {
            let n = i + 1;
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let (name, value) = line
                .split_once(char::is_whitespace)
                .map(|(a, b)| (a, b.trim()))
                .ok_or_else(|| format!("line {n}: expected `NAME VALUE`, found `{line}`"))?;
            let slot_taken = |what: &str| format!("line {n}: {what} given twice");
            match name {
                "console" => {
                    let id = ConsoleId::new(value).map_err(|e| format!("line {n}: {e}"))?;
                    if console.replace(id).is_some() {
                        return Err(slot_taken("console"));
                    }
                }
                "uplink" | "downlink" => {
                    let key =
                        LinkKey::from_hex(value).map_err(|e| format!("line {n}: {name}: {e}"))?;
                    let slot = if name == "uplink" {
                        &mut uplink
                    } else {
                        &mut downlink
                    };
                    if slot.replace(key).is_some() {
                        return Err(slot_taken(name));
                    }
                }
                other => {
                    return Err(format!(
                        "line {n}: unknown name `{other}` (expected console, uplink, downlink)"
                    ));
                }
            }
        }
        match (console, uplink, downlink) {
            (Some(console), Some(uplink), Some(downlink)) => Ok(Self {
                console,
                uplink,
                downlink,
            }),
            (c, u, _) => {
                let missing = if c.is_none() {
                    "console"
                } else if u.is_none() {
                    "uplink"
                } else {
                    "downlink"
                };
                Err(format!("no `{missing}` line"))
            }
        }
    }

    /// The keys console `console` uses from `path`: a console key file made
    /// for that console, or a mission key file (the keys are derived). A
    /// console key file made for another console is refused, naming both.
    pub fn load_for(path: &Path, console: &ConsoleId) -> Result<Self, KeyError> {
        let text = std::fs::read_to_string(path).map_err(|source| KeyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let format = |problem: String| KeyError::Format {
            path: path.to_path_buf(),
            problem,
        };
        let is_console_file = text.lines().any(|l| l.trim_start().starts_with("console"));
        if !is_console_file {
            return Ok(LinkKey::from_hex(&text)
                .map_err(format)?
                .console_key(console));
        }
        let key = Self::from_text(&text).map_err(format)?;
        if key.console != *console {
            return Err(format(format!(
                "made for console {}, not for {console}: each console has its own (`ptwl-flight keygen --console {console}`)",
                key.console
            )));
        }
        Ok(key)
    }

    /// Writes these keys to a new file (never over one), owner-only on
    /// Unix.
    pub fn write_new(&self, path: &Path) -> Result<(), KeyError> {
        let io = |source| KeyError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = create_secret_file(path).map_err(io)?;
        file.write_all(self.to_text().as_bytes()).map_err(io)?;
        file.sync_all().map_err(io)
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
    /// Holds the mission key: can tag and check every frame (flight, and a
    /// lab console given the mission file). The downlink key is derived
    /// once; uplink keys per frame, since they depend on its console.
    Mission {
        mission: LinkKey,
        downlink: LinkKey,
    },
    /// One console's keys.
    Console(ConsoleKey),
    Development,
}

/// Tags outgoing frames and checks incoming ones, for one endpoint. The key
/// of a frame follows from the frame: a ground-to-flight message is tagged
/// with the uplink key of the console it names, a flight-to-ground message
/// with the downlink key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Authenticator {
    mode: Mode,
}

impl Authenticator {
    /// Authenticates with the mission key (flight; or a console trusted
    /// with it).
    pub fn keyed(mission: LinkKey) -> Self {
        Self {
            mode: Mode::Mission {
                downlink: mission.downlink_key(),
                mission,
            },
        }
    }

    /// Authenticates as one console, with its own keys only.
    pub fn console(key: ConsoleKey) -> Self {
        Self {
            mode: Mode::Console(key),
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
        !matches!(self.mode, Mode::Development)
    }

    /// The key `message` is tagged with; `None` in development mode. A
    /// console's authenticator answers its own uplink key for every
    /// ground-to-flight message, whichever console the message names: a
    /// frame it seals claiming another console carries a tag flight
    /// refuses, and another console's frame never checks here.
    fn key_for(&self, message: &Message) -> Option<std::borrow::Cow<'_, LinkKey>> {
        use std::borrow::Cow;
        match (&self.mode, message.sender()) {
            (Mode::Mission { mission, .. }, Some(console)) => {
                Some(Cow::Owned(mission.uplink_key(console)))
            }
            (Mode::Mission { downlink, .. }, None) => Some(Cow::Borrowed(downlink)),
            (Mode::Console(k), Some(_)) => Some(Cow::Borrowed(&k.uplink)),
            (Mode::Console(k), None) => Some(Cow::Borrowed(&k.downlink)),
            (Mode::Development, _) => None,
        }
    }

    /// Encodes and tags a message into a frame.
    pub fn seal(&self, message: &Message) -> Result<Vec<u8>, WireError> {
        let canonical = encode_canonical(message)?;
        let tag = match self.key_for(message) {
            Some(key) => Tag::HmacSha256(key.hmac(&canonical)),
            None => Tag::None,
        };
        attach_tag(canonical, &tag)
    }

    /// Decodes a frame and checks its tag, in constant time, with the key
    /// of the console it names (or flight's).
    pub fn open(&self, bytes: &[u8]) -> Result<Message, OpenError> {
        let d = decode(bytes)?;
        match (self.key_for(&d.message), &d.tag) {
            (Some(key), Tag::HmacSha256(t)) => key.check(d.canonical, t)?,
            (Some(_), Tag::None) => return Err(AuthError::MissingTag.into()),
            // Without a key nothing can be checked: accept, loudly (the
            // endpoint reports the mode).
            (None, _) => {}
        }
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

    fn hex(bytes: &[u8]) -> String {
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }

    #[test]
    fn the_tag_is_standard_hmac_sha256() {
        // Python: hmac.new(bytes(range(32)), b"ptwl", hashlib.sha256).hexdigest()
        let t = key().hmac(b"ptwl");
        assert_eq!(
            hex(&t),
            "cc383c5428d264e3e62bbd8b027e01081afc008ff9c3c89418db80709056416f"
        );
        let mut reference = HmacSha256::new_from_slice(&key().0).unwrap();
        reference.update(b"ptwl");
        assert_eq!(&reference.finalize().into_bytes()[..], &t[..]);
    }

    #[test]
    fn console_and_flight_keys_are_hmacs_of_their_labels() {
        // Python: hmac.new(bytes(range(32)), b"ptwl/uplink/ops-1", hashlib.sha256)
        assert_eq!(
            key().uplink_key(&console("ops-1")).to_hex(),
            "1d8c20eaf23192bd89217f95e73e58b2ad31a018a1e676828054ecb70414a5bc"
        );
        assert_eq!(
            key().downlink_key().to_hex(),
            "f388838251fe8c8c033664dd0cdcce860aa0c6170cd7f818ae666d465cf780b9"
        );
        assert_ne!(
            key().uplink_key(&console("ops-1")),
            key().uplink_key(&console("ops-2"))
        );
    }

    #[test]
    fn a_console_key_speaks_only_as_its_console() {
        let flight = Authenticator::keyed(key());
        let ops2 = Authenticator::console(key().console_key(&console("ops-2")));
        // Its own frames check at flight; flight's check at it.
        let own = Message::EventRequest(EventRequest {
            console: console("ops-2"),
            flight_epoch: FlightEpoch(3),
            from_seq: 10,
        });
        assert_eq!(flight.open(&ops2.seal(&own).unwrap()).unwrap(), own);
        let down = Message::Events(crate::events::EventBatch {
            to: None,
            flight_epoch: FlightEpoch(3),
            first_available: 1,
            last_seq: 0,
            events: Vec::new(),
        });
        assert_eq!(ops2.open(&flight.seal(&down).unwrap()).unwrap(), down);
        // A frame claiming ops-1, sealed by ops-2: flight refuses it; and
        // ops-2 cannot check ops-1's genuine frames either.
        let lie = ops2.seal(&msg()).unwrap();
        assert_eq!(
            flight.open(&lie).unwrap_err(),
            OpenError::Auth(AuthError::BadTag)
        );
        let genuine = flight.seal(&msg()).unwrap();
        assert_eq!(
            ops2.open(&genuine).unwrap_err(),
            OpenError::Auth(AuthError::BadTag)
        );
        // A console given the mission file tags exactly as its console key.
        let ops1 = Authenticator::console(key().console_key(&console("ops-1")));
        assert_eq!(ops1.seal(&msg()).unwrap(), flight.seal(&msg()).unwrap());
    }

    #[test]
    fn console_key_files_round_trip_and_errors_name_the_line() {
        let dir = std::env::temp_dir().join(format!("ptwl-ckey-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ops1 = key().console_key(&console("ops-1"));
        let path = dir.join("ops-1.key");
        let _ = std::fs::remove_file(&path);
        ops1.write_new(&path).unwrap();
        assert_eq!(
            ConsoleKey::load_for(&path, &console("ops-1")).unwrap(),
            ops1
        );
        assert!(ops1.write_new(&path).is_err(), "overwrote a key file");
        let e = ConsoleKey::load_for(&path, &console("ops-2"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("ops-1.key") && e.contains("made for console ops-1, not for ops-2"),
            "{e}"
        );
        // Flight refuses it as its mission key, saying what it is.
        let e = LinkKey::load(&path).unwrap_err().to_string();
        assert!(e.contains("a console's key file"), "{e}");
        // A mission key file serves any console.
        let mission = dir.join("mission.key");
        std::fs::write(&mission, format!("{}\n", key().to_hex())).unwrap();
        assert_eq!(
            ConsoleKey::load_for(&mission, &console("ops-1")).unwrap(),
            ops1
        );
        assert_eq!(format!("{ops1:?}"), "ConsoleKey(ops-1, <redacted>)");
        std::fs::remove_dir_all(&dir).unwrap();

        let text = ops1.to_text();
        let cases = [
            (
                text.replace("uplink ", "upload "),
                "line 3: unknown name `upload`",
            ),
            (text.replace("console ops-1\n", ""), "no `console` line"),
            (
                format!("{text}console ops-1\n"),
                "line 5: console given twice",
            ),
            (
                text.replacen("uplink ", "uplink 12", 1),
                "line 3: uplink: expected 64",
            ),
            (
                text.replace("console ops-1\n", "console ops/1\n"),
                "line 2:",
            ),
            (
                text.replace("downlink ", "downlink\n"),
                "line 4: expected `NAME VALUE`",
            ),
        ];
        for (bad, want) in cases {
            let e = ConsoleKey::from_text(&bad).unwrap_err();
            assert!(e.contains(want), "{want}: {e}");
        }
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
