//! Build script: the git commit the binary is built from, for `run.json`'s
//! provenance (`KNEEBENCH_GIT_COMMIT`). Without git, or outside a repository, the
//! variable is left unset and the build goes on.

use std::path::PathBuf;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let s = String::from_utf8(out.stdout).ok()?.trim().to_owned();
    (!s.is_empty()).then_some(s)
}

fn main() {
    println!("cargo:rerun-if-changed=src/build.rs");
    println!("cargo:rerun-if-env-changed=KNEEBENCH_GIT_COMMIT");
    if let Ok(given) = std::env::var("KNEEBENCH_GIT_COMMIT") {
        // a packager that builds outside the repository passes the commit itself
        println!("cargo:rustc-env=KNEEBENCH_GIT_COMMIT={given}");
        return;
    }
    let Some(commit) = git(&["rev-parse", "HEAD"]) else {
        return;
    };
    println!("cargo:rustc-env=KNEEBENCH_GIT_COMMIT={commit}");
    // run again when HEAD moves: HEAD itself, and the branch it names
    let mut watch: Vec<PathBuf> = Vec::new();
    if let Some(dir) = git(&["rev-parse", "--git-dir"]) {
        watch.push(PathBuf::from(&dir).join("HEAD"));
    }
    if let (Some(common), Some(branch)) = (
        git(&["rev-parse", "--git-common-dir"]),
        git(&["symbolic-ref", "-q", "HEAD"]),
    ) {
        watch.push(PathBuf::from(&common).join(branch));
        watch.push(PathBuf::from(&common).join("packed-refs"));
    }
    for p in watch.into_iter().filter(|p| p.exists()) {
        println!("cargo:rerun-if-changed={}", p.display());
    }
}
