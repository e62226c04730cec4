//! `certgen DIR`: the certificates of a TLS link with mutual
//! authentication, so a deployment beyond the lab needs no openssl recipe.
//!
//! Written into a new folder:
//! - `ca.pem` and `ca.key`: the authority. `ca.pem` goes to every end;
//!   `ca.key` signs, and belongs offline once the certificates are made;
//! - `flight.pem` and `flight.key`: flight's certificate, naming every host
//!   a console may dial it by (a console checks the name it dialled). With
//!   `--flight NAME` (one per robot, for a router's access rules, which
//!   tell flights apart by their certificates' names) `NAME.pem` and
//!   `NAME.key` instead;
//! - `NAME.pem` and `NAME.key` for each `--router NAME`, naming the same
//!   hosts;
//! - `NAME.pem` and `NAME.key` for each console, its common name the
//!   console's id.
//!
//! Keys are ECDSA P-256, written readable by their owner only; every
//! certificate is valid from a day ago (clocks disagree) for `days` days
//! and carries both TLS uses, since a flight that dials a router is a TLS
//! client too.

use std::io::Write;
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use time::{Duration, OffsetDateTime};

use ptwl_link::auth::create_secret_file;
use ptwl_link::envelope::ConsoleId;
use ptwl_link::settings::TlsFiles;

use super::AppError;

/// What to issue.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CertPlan {
    /// Names consoles dial flight (and the routers) by (DNS names or IP
    /// addresses).
    pub flight_hosts: Vec<String>,
    /// Flights, one certificate each, its common name the name given
    /// ([`FLIGHT_NAME`] by default).
    pub flights: Vec<String>,
    /// Zenoh routers, one certificate each.
    pub routers: Vec<String>,
    /// Console ids, one certificate each.
    pub consoles: Vec<String>,
    /// Validity, days.
    pub days: u32,
}

impl Default for CertPlan {
    fn default() -> Self {
        Self {
            flight_hosts: vec!["localhost".into(), "127.0.0.1".into()],
            flights: vec![FLIGHT_NAME.into()],
            routers: Vec::new(),
            consoles: vec!["ops".into()],
            days: 365,
        }
    }
}

/// The name of flight's files in the folder.
pub const FLIGHT_NAME: &str = "flight";

/// Writes the authority, flight's and each console's certificate and key
/// into `dir` (created if missing; no file in it is ever overwritten), and
/// lists what it wrote on `out`.
pub fn certgen(dir: &Path, plan: &CertPlan, out: &mut dyn Write) -> Result<(), AppError> {
    let written = issue(dir, plan)?;
    for file in &written {
        writeln!(out, "wrote {}", file.display())?;
    }
    writeln!(
        out,
        "flight: [link.transport.tls] ca = \"{ca}\", certificate = \"{flight}.pem\", private_key = \"{flight}.key\" (paths relative to flight.toml), listen = [\"tls/…\"]; a console: --tls {dir} --console NAME; keep ca.key offline",
        ca = TlsFiles::CA_FILE,
        flight = plan.flights.first().map_or(FLIGHT_NAME, String::as_str),
        dir = dir.display(),
    )?;
    if !plan.consoles.is_empty() {
        let quoted: Vec<String> = plan.consoles.iter().map(|c| format!("{c:?}")).collect();
        writeln!(
            out,
            "access: [link.transport] consoles = [{}] grants each of them only its own frames",
            quoted.join(", ")
        )?;
    }
    Ok(())
}

/// The files of [`certgen`], without the report: what tests call.
pub fn issue(dir: &Path, plan: &CertPlan) -> Result<Vec<PathBuf>, AppError> {
    check_plan(plan)?;
    std::fs::create_dir_all(dir)
        .map_err(|e| AppError::Invalid(format!("{}: {e}", dir.display())))?;
    let listeners = plan.flights.iter().chain(&plan.routers);
    let names = listeners.clone().chain(&plan.consoles);
    let mut planned = vec![dir.join(TlsFiles::CA_FILE), dir.join("ca.key")];
    for name in names {
        let f = TlsFiles::in_dir(dir, name);
        planned.extend([f.certificate, f.private_key]);
    }
    if let Some(there) = planned.iter().find(|p| p.exists()) {
        return Err(AppError::Invalid(format!(
            "{}: already exists; certgen never overwrites (use a new folder)",
            there.display()
        )));
    }

    let now = OffsetDateTime::now_utc();
    let valid = |p: &mut CertificateParams| {
        p.not_before = now - Duration::days(1);
        p.not_after = now + Duration::days(i64::from(plan.days));
    };
    let failed = |what: &str, e: rcgen::Error| AppError::Invalid(format!("{what}: {e}"));

    let ca_key = KeyPair::generate().map_err(|e| failed("the authority's key", e))?;
    let mut ca = CertificateParams::default();
    ca.distinguished_name
        .push(DnType::CommonName, "PTWL link authority");
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    valid(&mut ca);
    let ca_cert = ca
        .self_signed(&ca_key)
        .map_err(|e| failed("the authority's certificate", e))?;
    let issuer = Issuer::new(ca, ca_key);

    let mut written = Vec::new();
    let mut write = |path: PathBuf, text: &str, secret: bool| -> Result<(), AppError> {
        let io = |e: std::io::Error| AppError::Invalid(format!("{}: {e}", path.display()));
        let mut file = if secret {
            create_secret_file(&path).map_err(io)?
        } else {
            std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
                .map_err(io)?
        };
        file.write_all(text.as_bytes()).map_err(io)?;
        file.sync_all().map_err(io)?;
        written.push(path);
        Ok(())
    };
    write(dir.join(TlsFiles::CA_FILE), &ca_cert.pem(), false)?;
    write(dir.join("ca.key"), &issuer.key().serialize_pem(), true)?;

    let ends = listeners
        .map(|l| (l.as_str(), plan.flight_hosts.clone()))
        .chain(plan.consoles.iter().map(|c| (c.as_str(), Vec::new())));
    for (name, hosts) in ends {
        let key = KeyPair::generate().map_err(|e| failed(name, e))?;
        let mut p = CertificateParams::new(hosts).map_err(|e| failed(name, e))?;
        p.distinguished_name.push(DnType::CommonName, name);
        p.use_authority_key_identifier_extension = true;
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        valid(&mut p);
        let cert = p.signed_by(&key, &issuer).map_err(|e| failed(name, e))?;
        let files = TlsFiles::in_dir(dir, name);
        write(files.certificate, &cert.pem(), false)?;
        write(files.private_key, &key.serialize_pem(), true)?;
    }
    Ok(written)
}

fn check_plan(plan: &CertPlan) -> Result<(), AppError> {
    if plan.flight_hosts.is_empty() {
        return Err(AppError::Invalid(
            "--host: give at least one name consoles dial flight by".into(),
        ));
    }
    if !(1..=3650).contains(&plan.days) {
        return Err(AppError::Invalid(format!(
            "--days {}: must be 1 to 3650",
            plan.days
        )));
    }
    if plan.flights.is_empty() {
        return Err(AppError::Invalid(
            "--flight: give at least one flight's name".into(),
        ));
    }
    let mut seen = std::collections::BTreeSet::new();
    let named = plan
        .flights
        .iter()
        .map(|n| ("--flight", n))
        .chain(plan.routers.iter().map(|n| ("--router", n)))
        .chain(plan.consoles.iter().map(|n| ("--console", n)));
    for (arg, c) in named {
        ConsoleId::new(c.clone()).map_err(|e| AppError::Invalid(format!("{arg} {c}: {e}")))?;
        if c == "ca" {
            return Err(AppError::Invalid(format!(
                "{arg} {c}: the name is taken by the authority's files"
            )));
        }
        if !seen.insert(c) {
            return Err(AppError::Invalid(format!(
                "{arg} {c}: the name is taken by another certificate of the folder"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("ptwl-certgen-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn the_folder_holds_an_authority_flight_and_each_console_and_is_never_overwritten() {
        let dir = scratch("files");
        let plan = CertPlan {
            consoles: vec!["ops-1".into(), "ops-2".into()],
            ..CertPlan::default()
        };
        let mut out = Vec::new();
        certgen(&dir, &plan, &mut out).unwrap();
        let names: Vec<String> = issue_names(&dir);
        assert_eq!(
            names,
            [
                "ca.key",
                "ca.pem",
                "flight.key",
                "flight.pem",
                "ops-1.key",
                "ops-1.pem",
                "ops-2.key",
                "ops-2.pem"
            ]
        );
        let text = String::from_utf8(out).unwrap();
        assert_eq!(text.matches("wrote ").count(), 8, "{text}");
        assert!(text.contains(r#"consoles = ["ops-1", "ops-2"]"#), "{text}");
        let pem = std::fs::read_to_string(dir.join("ops-1.pem")).unwrap();
        assert!(pem.starts_with("-----BEGIN CERTIFICATE-----"), "{pem}");
        let key = std::fs::read_to_string(dir.join("ops-1.key")).unwrap();
        assert!(key.starts_with("-----BEGIN PRIVATE KEY-----"), "{key}");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            for f in ["ca.key", "flight.key", "ops-2.key"] {
                let mode = std::fs::metadata(dir.join(f)).unwrap().permissions().mode();
                assert_eq!(mode & 0o077, 0, "{f} is readable by others: {mode:o}");
            }
        }
        // A second run into the same folder changes nothing.
        let before = std::fs::read(dir.join("ca.pem")).unwrap();
        let e = issue(&dir, &plan).unwrap_err();
        assert!(e.to_string().contains("never overwrites"), "{e}");
        assert_eq!(std::fs::read(dir.join("ca.pem")).unwrap(), before);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn issue_names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_flight_per_robot_and_each_router_get_a_certificate_of_their_own() {
        let dir = scratch("routed");
        let plan = CertPlan {
            flights: vec!["flight-a".into(), "flight-b".into()],
            routers: vec!["hub".into()],
            consoles: vec!["ops-1".into()],
            ..CertPlan::default()
        };
        issue(&dir, &plan).unwrap();
        assert_eq!(
            issue_names(&dir),
            [
                "ca.key",
                "ca.pem",
                "flight-a.key",
                "flight-a.pem",
                "flight-b.key",
                "flight-b.pem",
                "hub.key",
                "hub.pem",
                "ops-1.key",
                "ops-1.pem"
            ]
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_bad_plan_is_refused_naming_the_argument_before_anything_is_written() {
        let dir = scratch("bad");
        for (plan, want) in [
            (
                CertPlan {
                    consoles: vec!["ops 1".into()],
                    ..CertPlan::default()
                },
                "--console ops 1",
            ),
            (
                CertPlan {
                    consoles: vec!["flight".into()],
                    ..CertPlan::default()
                },
                "taken by another certificate",
            ),
            (
                CertPlan {
                    consoles: vec!["ca".into()],
                    ..CertPlan::default()
                },
                "taken by the authority",
            ),
            (
                CertPlan {
                    routers: vec!["hub".into()],
                    consoles: vec!["hub".into()],
                    ..CertPlan::default()
                },
                "--console hub",
            ),
            (
                CertPlan {
                    flights: Vec::new(),
                    ..CertPlan::default()
                },
                "--flight",
            ),
            (
                CertPlan {
                    consoles: vec!["a".into(), "a".into()],
                    ..CertPlan::default()
                },
                "taken by another certificate",
            ),
            (
                CertPlan {
                    flight_hosts: Vec::new(),
                    ..CertPlan::default()
                },
                "--host",
            ),
            (
                CertPlan {
                    days: 0,
                    ..CertPlan::default()
                },
                "--days 0",
            ),
        ] {
            let e = issue(&dir, &plan).unwrap_err().to_string();
            assert!(e.contains(want), "{want}: {e}");
        }
        assert!(!dir.exists(), "nothing written");
    }
}
