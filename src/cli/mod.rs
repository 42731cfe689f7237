//! The command line: one clap-derive enum of commands, dispatched in one `match`.
//!
//! This is the binary layer: the only place that uses `anyhow`, and where errors
//! become one line on stderr and a non-zero exit status.

mod profile;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Console for commissioning and bench-testing the wireless sensing knee spacer.
#[derive(Debug, Parser)]
#[command(name = "kneebench", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Every command of the binary.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Device profiles: print a commented template, or check one.
    #[command(subcommand)]
    Profile(profile::ProfileCommand),
}

/// Parses the command line, runs the command, and turns an error into one line on
/// stderr and exit status 1.
#[must_use]
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Profile(c) => profile::run(c),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            // one line: the chain of causes joined
            let msg: Vec<String> = e.chain().map(ToString::to_string).collect();
            eprintln!("kneebench: {}", msg.join(": "));
            ExitCode::FAILURE
        }
    }
}
