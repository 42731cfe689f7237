//! `kneebench certificate DIR`: the commissioning certificate of a sweep's run
//! ([`crate::report::certificate`]).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

use crate::report::certificate;

/// Arguments of `certificate`.
#[derive(Debug, Args)]
pub struct CertificateArgs {
    /// Directory of a `replay` or `sweep` run (frames.csv, summary.csv, rig.csv,
    /// registered.csv, run.json); certificate.html and certificate.json go there.
    pub dir: PathBuf,
}

/// Writes the certificate; exit 0 whatever its verdict (the verdict is printed).
pub fn run(args: &CertificateArgs) -> anyhow::Result<ExitCode> {
    let c = certificate::write(&args.dir)?;
    let failed: Vec<&str> = c
        .judged
        .iter()
        .filter(|j| j.verdict == "FAIL")
        .map(|j| j.what.as_str())
        .collect();
    println!(
        "certificate {:?}: {} ({} lines judged{}), wrote {}, {}",
        args.dir,
        c.verdict,
        c.judged.len(),
        if failed.is_empty() {
            String::new()
        } else {
            format!("; failed: {}", failed.join("; "))
        },
        certificate::HTML_FILE,
        certificate::JSON_FILE
    );
    Ok(ExitCode::SUCCESS)
}
