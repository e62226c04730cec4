//! Bad input at the link's doors: frames opened with the key (HMAC and
//! postcard), frames decoded before any key is checked, the presets file
//! `links.toml` and the key file's hex. Arbitrary bytes and valid frames
//! broken by [`ptwl_common::fuzz`]'s mutations: never a panic, every
//! refusal says what is wrong, and no frame that differs from one sealed
//! with the key by even a bit opens. `PTWL_FUZZ_CASES` sets the cases per
//! target.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use ptwl_common::fuzz::{
    self, arbitrary_bytes, arbitrary_text, config_error_located, ensure, mutated_bytes,
    mutated_text,
};

use crate::auth::{Authenticator, LinkKey};
use crate::clock::LinkTime;
use crate::cop::CommandEnvelope;
use crate::envelope::{Message, decode};
use crate::heartbeat::{GroundHeartbeat, HeartbeatTimes};
use crate::ids::{CommandId, FlightEpoch, Lane, SessionId};
use crate::profile::LinkPresets;
use crate::test_support::{console, sample_commands};

fn key(fill: u8) -> LinkKey {
    LinkKey::from_bytes([fill; 32])
}

/// A command envelope of every command shape, and a heartbeat.
fn messages() -> Vec<Message> {
    let mut all: Vec<Message> = sample_commands()
        .into_iter()
        .enumerate()
        .map(|(i, command)| {
            Message::Command(CommandEnvelope {
                console: console("ops-1"),
                id: CommandId {
                    session: SessionId(7),
                    lane: if i % 2 == 0 {
                        Lane::Queued
                    } else {
                        Lane::Urgent
                    },
                    seq: i as u64,
                },
                flight_epoch: FlightEpoch(3),
                created_at: LinkTime::from_secs(10.0),
                expires_at: LinkTime::from_secs(70.0),
                attempt: 0,
                command,
            })
        })
        .collect();
    all.push(Message::GroundHeartbeat(GroundHeartbeat {
        console: console("ops-1"),
        session: SessionId(7),
        times: HeartbeatTimes {
            seq: 3,
            sent_at: LinkTime::from_secs(1.5),
            echo: None,
        },
    }));
    all
}

#[test]
fn envelope_open_with_the_key() {
    let auth = Authenticator::keyed(key(0x5a));
    let sealed: Vec<Vec<u8>> = messages().iter().map(|m| auth.seal(m).unwrap()).collect();
    let strategy = prop_oneof![
        1 => arbitrary_bytes(400),
        1 => arbitrary_bytes(400).prop_map(|b| [&b"PL\x01"[..], &b].concat()),
        6 => mutated_bytes(sealed.clone()),
    ];
    fuzz::run("envelope open (auth + postcard)", 512, strategy, |bytes| {
        match auth.open(&bytes) {
            // Only a frame exactly as sealed opens.
            Ok(m) => ensure(sealed.contains(&bytes), || {
                format!("a frame not sealed with the key opened: {m:?}")
            }),
            Err(e) => ensure(!e.to_string().trim().is_empty(), || {
                format!("{e:?}: empty refusal")
            }),
        }
    });
}

#[test]
fn envelope_under_a_wrong_key_never_opens() {
    let ours = Authenticator::keyed(key(0x5a));
    let theirs = Authenticator::keyed(key(0xa5));
    let forged: Vec<Vec<u8>> = messages().iter().map(|m| theirs.seal(m).unwrap()).collect();
    let strategy = prop_oneof![
        proptest::sample::select(forged.clone()),
        mutated_bytes(forged),
    ];
    fuzz::run("envelope open (wrong key)", 256, strategy, |bytes| {
        ensure(ours.open(&bytes).is_err(), || {
            "a forged frame opened".into()
        })
    });
}

/// What decoding yields before the tag is checked (development mode
/// trusts it): a command in it must still be checkable without a panic.
#[test]
fn envelope_decode_then_validate() {
    let dev = Authenticator::keyed(key(1));
    let sealed: Vec<Vec<u8>> = messages().iter().map(|m| dev.seal(m).unwrap()).collect();
    fuzz::run(
        "envelope decode + command validate",
        512,
        mutated_bytes(sealed),
        |bytes| {
            match decode(&bytes) {
                Ok(d) => {
                    if let Message::Command(c) = &d.message
                        && let Err(e) = c.command.validate()
                    {
                        ensure(!e.to_string().trim().is_empty(), || "empty refusal".into())?;
                    }
                }
                Err(e) => ensure(!e.to_string().trim().is_empty(), || {
                    format!("{e:?}: empty refusal")
                })?,
            }
            Ok(())
        },
    );
}

#[test]
fn config_links_toml() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/links.toml");
    let valid = std::fs::read_to_string(&path).unwrap();
    let origin = PathBuf::from("config/links.toml");
    LinkPresets::parse(&valid, &origin).unwrap();
    let strategy = prop_oneof![1 => arbitrary_text(), 6 => mutated_text(vec![valid])];
    fuzz::run(
        "config links.toml",
        256,
        strategy,
        |text| match LinkPresets::parse(&text, &origin) {
            Ok(_) => Ok(()),
            Err(e) => config_error_located(&e, &origin, &text),
        },
    );
}

#[test]
fn key_file_hex() {
    let valid = key(0x3c).to_hex();
    let strategy = prop_oneof![arbitrary_text(), mutated_text(vec![valid.clone()])];
    fuzz::run(
        "key file hex",
        256,
        strategy,
        |text| match LinkKey::from_hex(&text) {
            Ok(k) => ensure(k.to_hex() == text.trim().to_ascii_lowercase(), || {
                format!("{text:?} read as {}", k.to_hex())
            }),
            Err(e) => ensure(!e.trim().is_empty(), || "empty refusal".into()),
        },
    );
}
