//! The command line: one clap-derive enum of commands, dispatched in one `match`.
//!
//! This is the binary layer: the only place that uses `anyhow`, and where errors
//! become one line on stderr and a non-zero exit status.

mod accuracy;
mod bench;
mod calibrate;
mod certificate;
mod console;
mod cut;
mod devices;
mod diff;
mod info;
mod kinetic;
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
    /// What to do; without a command, the console opens.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// Every command of the binary.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The live dashboard (also what `kneebench` alone opens).
    Console(console::ConsoleArgs),
    /// Device profiles: print a commented template, or check one.
    #[command(subcommand)]
    Profile(profile::ProfileCommand),
    /// Replay captures headless: frames.csv, summary.csv and run.json into --out
    /// (several captures: a directory each, in parallel).
    Replay(replay::ReplayArgs),
    /// Compare two runs (single or batch directories): provenance, frames changed
    /// beyond the tolerance, summary.csv side by side; exit 0 agree, 1 differ, 2
    /// not comparable.
    Diff(diff::DiffArgs),
    /// Summarise a capture: packets, frames, time span, settings, damage.
    Info(info::InfoArgs),
    /// Cut frames out of a capture into a capture of their own (test fixtures).
    Cut(cut::CutArgs),
    /// Record a receiver's stream headless to a capture (and frames.csv with --log).
    Record(record::RecordArgs),
    /// List receivers (serial and vendor bulk) and other serial ports.
    Devices(devices::DevicesArgs),
    /// Plots (PNG) from the logs in DIR: errors per setting, imbalance, trajectory, heat maps,
    /// force agreement.
    Report(report::ReportArgs),
    /// The commissioning certificate of a sweep's run in DIR: certificate.html (one
    /// self-contained page) and certificate.json, PASS / FAIL against the profile's
    /// [acceptance] limits.
    Certificate(certificate::CertificateArgs),
    /// Simulate the spacer, receiver and test platform: write a capture or serve live.
    Sim(Box<sim::SimArgs>),
    /// Run a bench sweep (against the simulator with --simulate); resumes in --out.
    Sweep(Box<sweep::SweepArgs>),
    /// Per-stage times of the per-frame chain on simulated frames.
    Bench(bench::BenchArgs),
    /// The pose accuracy table (paper's Table 2 format) for the analytic P4P and the
    /// refined pose: simulated sweeps at each resolution into --out.
    Accuracy(accuracy::AccuracyArgs),
    /// Commissioning: calibrate the camera (chessboard views) or the force sensors
    /// (known weights) and write the device's profile.
    #[command(subcommand)]
    Calibrate(calibrate::CalibrateCommand),
}

/// Parses the command line, runs the command, and turns an error into one line on
/// stderr and exit status 1.
#[must_use]
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        None => console::run(&console::ConsoleArgs::from_env()),
        Some(Command::Console(a)) => console::run(&a),
        Some(Command::Profile(c)) => profile::run(c),
        Some(Command::Replay(a)) => replay::run(&a),
        Some(Command::Diff(a)) => Ok(diff::run(&a)),
        Some(Command::Info(a)) => info::run(&a),
        Some(Command::Cut(a)) => cut::run(&a),
        Some(Command::Record(a)) => record::run(&a),
        Some(Command::Devices(a)) => devices::run(&a),
        Some(Command::Report(a)) => report::run(&a),
        Some(Command::Certificate(a)) => certificate::run(&a),
        Some(Command::Sim(a)) => sim::run(&a),
        Some(Command::Sweep(a)) => sweep::run(&a),
        Some(Command::Bench(a)) => bench::run(&a),
        Some(Command::Accuracy(a)) => accuracy::run(&a),
        Some(Command::Calibrate(c)) => calibrate::run(&c),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("kneebench: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// The chain of causes joined on one line; a cause the message already quotes (the
/// core errors name their source in their own text) is not repeated.
fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string().replace('\n', " ");
        if !line.contains(&text) {
            if !line.is_empty() {
                line.push_str(": ");
            }
            line.push_str(&text);
        }
    }
    line
}
