//! `keygen FILE`: a new random mission key; `keygen --console NAME
//! --mission KEY FILE`: one console's key file derived from it.

use std::io::Write;
use std::path::Path;

use ptwl_link::auth::LinkKey;
use ptwl_link::ids::ConsoleId;

use super::AppError;

/// Writes a new random link key (64 hex characters) to `file`, readable by
/// the owner only, and says so on `out`; never overwrites a file (that is
/// [`AppError::Invalid`]).
pub fn keygen(file: &Path, out: &mut dyn Write) -> Result<(), AppError> {
    LinkKey::write_new(file).map_err(|e| AppError::Invalid(e.to_string()))?;
    writeln!(out, "wrote a new link key to {}", file.display())?;
    Ok(())
}

/// Writes console `name`'s key file (its uplink key and the downlink key,
/// derived from the mission key in `mission`) to the new file `file`.
pub fn console_keygen(
    file: &Path,
    name: &str,
    mission: &Path,
    out: &mut dyn Write,
) -> Result<(), AppError> {
    let console = ConsoleId::new(name.to_owned())
        .map_err(|e| AppError::Invalid(format!("--console: {e}")))?;
    let key = LinkKey::load(mission).map_err(|e| AppError::Invalid(e.to_string()))?;
    key.console_key(&console)
        .write_new(file)
        .map_err(|e| AppError::Invalid(e.to_string()))?;
    writeln!(
        out,
        "wrote console {console}'s key to {} (give it to that console alone: --key)",
        file.display()
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptwl_link::auth::ConsoleKey;

    #[test]
    fn a_console_key_file_derives_from_the_mission_key_and_serves_that_console_only() {
        let dir = std::env::temp_dir().join(format!("ptwl-keygen-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mission = dir.join("link.key");
        let mut out = Vec::new();
        keygen(&mission, &mut out).unwrap();
        let ops1 = dir.join("ops-1.key");
        console_keygen(&ops1, "ops-1", &mission, &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("console ops-1's key"), "{text}");

        let ops = ConsoleId::new("ops-1").unwrap();
        let derived = LinkKey::load(&mission).unwrap().console_key(&ops);
        assert_eq!(ConsoleKey::load_for(&ops1, &ops).unwrap(), derived);
        let ops2 = ConsoleId::new("ops-2").unwrap();
        assert!(ConsoleKey::load_for(&ops1, &ops2).is_err());

        // A bad name, a console file as the mission, an existing file.
        let e = console_keygen(&dir.join("x.key"), "ops/1", &mission, &mut Vec::new());
        assert!(e.unwrap_err().to_string().contains("--console"));
        let e = console_keygen(&dir.join("y.key"), "ops-2", &ops1, &mut Vec::new());
        assert!(e.unwrap_err().to_string().contains("a console's key file"));
        assert!(console_keygen(&ops1, "ops-1", &mission, &mut Vec::new()).is_err());
        assert!(!dir.join("x.key").exists() && !dir.join("y.key").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
