//! `kneebench devices`: receivers found over serial and vendor bulk, other serial ports
//! marked as such.

use std::process::ExitCode;

use clap::Args;

use crate::link::devices::{DeviceKind, scan};

/// Arguments of `devices`.
#[derive(Debug, Args)]
pub struct DevicesArgs {
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Lists devices.
pub fn run(args: &DevicesArgs) -> anyhow::Result<ExitCode> {
    let found = scan();
    if args.json {
        println!("{}", serde_json::to_string(&found)?);
        return Ok(ExitCode::SUCCESS);
    }
    if found.is_empty() {
        println!("no serial ports or receivers found (the console will run its simulator)");
    }
    for d in &found {
        let kind = match d.kind {
            DeviceKind::ReceiverSerial => "receiver (cdc-acm)",
            DeviceKind::ReceiverUsb => "receiver (vendor bulk)",
            DeviceKind::OtherSerial => "other serial port",
        };
        println!(
            "{:<28} {kind}{}",
            d.path,
            d.serial
                .as_deref()
                .map(|s| format!(" serial {s}"))
                .unwrap_or_default()
        );
    }
    Ok(ExitCode::SUCCESS)
}
