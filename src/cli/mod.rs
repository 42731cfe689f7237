//! The command line: one clap-derive enum of commands, dispatched in one `match`.
//!
//! This is the binary layer: the only place that uses `anyhow`, and where errors
//! become one line on stderr and a non-zero exit status.

mod devices;
mod info;
mod link_args;
mod profile;
mod record;
mod replay;
mod report;
mod sim;
mod sweep;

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
    /// Replay a capture headless: frames.csv and summary.csv into --out.
    Replay(replay::ReplayArgs),
    /// Summarise a capture: packets, frames, time span, settings, damage.
    Info(info::InfoArgs),
    /// Record a receiver's stream headless to a capture (and frames.csv with --log).
    Record(record::RecordArgs),
    /// List receivers (serial and vendor bulk) and other serial ports.
    Devices(devices::DevicesArgs),
    /// Plots (PNG) from the logs in DIR: errors per setting, imbalance, trajectory, heat maps.
    Report(report::ReportArgs),
    /// Simulate the spacer, receiver and test platform: write a capture or serve live.
    Sim(Box<sim::SimArgs>),
    /// Run a bench sweep (against the simulator with --simulate); resumes in --out.
    Sweep(Box<sweep::SweepArgs>),
}

/// Parses the command line, runs the command, and turns an error into one line on
/// stderr and exit status 1.
#[must_use]
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Profile(c) => profile::run(c),
        Command::Replay(a) => replay::run(&a),
        Command::Info(a) => info::run(&a),
        Command::Record(a) => record::run(&a),
        Command::Devices(a) => devices::run(&a),
        Command::Report(a) => report::run(&a),
        Command::Sim(a) => sim::run(&a),
        Command::Sweep(a) => sweep::run(&a),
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
