//! `kneebench report DIR`: plots from the logs of a replay, record or sweep.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;

use crate::report::plots;

/// Arguments of `report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Directory holding frames.csv (the plots are written next to it).
    pub dir: PathBuf,
}

/// Makes the plots.
pub fn run(args: &ReportArgs) -> anyhow::Result<ExitCode> {
    let records = crate::report::resume::records(&args.dir.join("frames.csv"))?;
    let rows: Vec<plots::PlotRow> = records.iter().map(plots::PlotRow::from).collect();
    let mut written = plots::make_all(&rows, &args.dir)?;
    if let Some(png) = plots::agreement_png(&records)? {
        let path = args.dir.join(plots::AGREEMENT_PNG);
        std::fs::write(&path, png).with_context(|| format!("plot {path:?}"))?;
        written.push(path);
    }
    let names: Vec<String> = written
        .iter()
        .filter_map(|p| p.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .collect();
    println!(
        "report {:?}: {} frames, wrote {}",
        args.dir,
        rows.len(),
        names.join(", ")
    );
    Ok(ExitCode::SUCCESS)
}
