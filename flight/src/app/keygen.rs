//! `keygen FILE`: a new random link key for flight and every console.

use std::io::Write;
use std::path::Path;

use ptwl_link::auth::LinkKey;

use super::AppError;

/// Writes a new random link key (64 hex characters) to `file`, readable by
/// the owner only, and says so on `out`; never overwrites a file (that is
/// [`AppError::Invalid`]).
pub fn keygen(file: &Path, out: &mut dyn Write) -> Result<(), AppError> {
    LinkKey::write_new(file).map_err(|e| AppError::Invalid(e.to_string()))?;
    writeln!(out, "wrote a new link key to {}", file.display())?;
    Ok(())
}
