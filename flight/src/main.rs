//! `ptwl-flight`: the flight-side program. The work is done in the library
//! (`ptwl_flight::app`); this reads the command line (see the `cli` module
//! for every command) and sets the exit code: 2 for invalid input, as for
//! a usage error, 1 for other failures.

mod cli;

use std::io::Write;
use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let result = cli::run(cli, &mut out).and_then(|()| Ok(out.flush()?));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let status = e.exit_code();
            eprintln!("error: {:#}", anyhow::Error::from(e));
            ExitCode::from(status)
        }
    }
}
