//! `kneebench profile …`

use std::process::ExitCode;

use clap::Subcommand;

use crate::profile::{Profile, TEMPLATE};

/// `kneebench profile` subcommands.
#[derive(Debug, Subcommand)]
pub enum ProfileCommand {
    /// Print a commented profile template (the reference device's values).
    Template,
    /// Check a profile (by path or name under profiles/) and print its summary.
    Check {
        /// path, or name under profiles/
        #[arg(env = "KNEEBENCH_PROFILE", default_value = "reference")]
        profile: String,
    },
}

/// Runs a `profile` subcommand.
pub fn run(cmd: ProfileCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        ProfileCommand::Template => print!("{TEMPLATE}"),
        ProfileCommand::Check { profile } => {
            let p = Profile::find(&profile)?;
            let res: Vec<String> = p
                .camera
                .calibration
                .iter()
                .map(|c| format!("{}x{} {:?}", c.width, c.height, c.model))
                .collect();
            println!(
                "profile {:?} ok: cameras {}, {} control points, {} force channels, sweep of {} settings",
                p.name,
                res.join(", "),
                p.control_points().len(),
                p.force.channel.len(),
                p.sweep_grid().len()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
