//! Captures made by `kneebench sim`: read cleanly by the independent checker
//! (`../shared/tools/kcap-check`, Python), and the example captures in `captures/`
//! remade byte for byte from the commands in `captures/README.md`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn kneebench() -> Command {
    Command::new(env!("CARGO_BIN_EXE_kneebench"))
}

fn decompress(path: &Path) -> Vec<u8> {
    zstd::stream::decode_all(std::fs::File::open(path).unwrap()).unwrap()
}

/// The `kneebench sim …` command lines of `captures/README.md`, as argument lists
/// (shell quotes removed; no argument there holds a space).
fn readme_commands() -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(root().join("captures/README.md")).unwrap();
    text.lines()
        .filter(|l| l.starts_with("kneebench sim ") && l.contains("captures/"))
        .map(|l| {
            l.split_whitespace()
                .skip(1)
                .map(|a| a.replace('"', ""))
                .collect()
        })
        .collect()
}

fn out_of(args: &[String]) -> String {
    let i = args.iter().position(|a| a == "--out").unwrap();
    args[i + 1].clone()
}

#[test]
fn an_example_capture_is_remade_byte_for_byte() {
    let commands = readme_commands();
    assert_eq!(commands.len(), 4, "the README lists the four captures");
    for c in &commands {
        assert!(
            root().join(out_of(c)).is_file(),
            "{} is in captures/",
            out_of(c)
        );
    }
    let args = commands
        .iter()
        .find(|c| out_of(c).contains("kinetic-good"))
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("remade.kcap.zst");
    let mut args = args.clone();
    let i = args.iter().position(|a| a == "--out").unwrap();
    args[i + 1] = out.display().to_string();
    let st = kneebench()
        .args(&args)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let kept = decompress(&root().join("captures/kinetic-good-240.kcap.zst"));
    let remade = decompress(&out);
    assert_eq!(kept.len(), remade.len());
    assert!(
        kept == remade,
        "the remade capture differs from the kept one"
    );
}

/// Runs kcap-check, or `None` (with a message) where python3 or the tool is absent.
fn kcap_check(capture: &Path) -> Option<(serde_json::Value, Vec<serde_json::Value>)> {
    let tool = root().join("../shared/tools/kcap-check");
    if !tool.is_file() {
        eprintln!("skipped: {} not found", tool.display());
        return None;
    }
    let out = match Command::new("python3")
        .arg(&tool)
        .arg(capture)
        .arg("--frames")
        .output()
    {
        Ok(o) => o,
        Err(e) => {
            eprintln!("skipped: python3 not available ({e})");
            return None;
        }
    };
    assert!(
        out.status.success(),
        "kcap-check: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let summary = lines.pop().unwrap();
    Some((summary, lines))
}

fn n(v: &serde_json::Value, k: &str) -> u64 {
    v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"))
}

#[test]
fn kcap_check_reads_a_sim_capture_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let capture = dir.path().join("sim.kcap");
    let st = kneebench()
        .args([
            "sim",
            "--preset",
            "harsh",
            "--plan",
            "list",
            "--settings",
            "0,0,0;30,-5,10;70,15,-15",
        ])
        .args([
            "--loads",
            "40,35;20,44",
            "--frames-per-setting",
            "4",
            "--seed",
            "3",
            "--out",
        ])
        .arg(&capture)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let Some((summary, frames)) = kcap_check(&capture) else {
        return;
    };
    for k in [
        "bad_crc",
        "garbage_bytes",
        "too_long",
        "unknown_type",
        "short_payload",
        "bad_flags",
        "truncated",
    ] {
        assert_eq!(n(&summary, k), 0, "{k}: {summary}");
    }
    assert_eq!(n(&summary, "frames") as usize, frames.len());
    assert!(frames.len() >= 12);
    let mut checked = 0;
    for f in &frames {
        let lost: Vec<u64> = f["lost_rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_u64().unwrap())
            .collect();
        // a block is rejected only when its own row was lost on the radio
        assert_eq!(f["force_block"] == "ok", !lost.contains(&0), "{f}");
        if f["setting"]["kind"] == "setting" && f["force_block"] == "ok" {
            let forces: Vec<f64> = f["forces_n"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let medial: f64 = forces[..3].iter().sum();
            let lateral: f64 = forces[3..].iter().sum();
            // harsh: 0.2 N per channel per sample
            assert!(
                (medial - f["setting"]["medial_n"].as_f64().unwrap()).abs() < 1.0,
                "{f}"
            );
            assert!(
                (lateral - f["setting"]["lateral_n"].as_f64().unwrap()).abs() < 1.0,
                "{f}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 10, "{checked} frames under settings");
}

#[test]
fn kcap_check_reads_the_example_captures() {
    let dir = tempfile::tempdir().unwrap();
    for name in [
        "sweep-subset-240",
        "kinetic-good-240",
        "kinetic-bad-240",
        "damaged-link-240",
    ] {
        let raw = dir.path().join(format!("{name}.kcap"));
        std::fs::write(
            &raw,
            decompress(&root().join(format!("captures/{name}.kcap.zst"))),
        )
        .unwrap();
        let Some((summary, frames)) = kcap_check(&raw) else {
            return;
        };
        assert!(frames.len() >= 15, "{name}: {} frames", frames.len());
        if name.starts_with("damaged") {
            assert!(
                n(&summary, "bad_crc") > 0 && n(&summary, "garbage_bytes") > 0,
                "{name}: {summary}"
            );
            assert_eq!(n(&summary, "truncated"), 1, "{name}: {summary}");
        } else {
            for k in ["bad_crc", "garbage_bytes", "truncated"] {
                assert_eq!(n(&summary, k), 0, "{name}: {k}");
            }
            assert!(
                frames
                    .iter()
                    .all(|f| f["force_block"] == "ok" || f["lost_rows"][0] == 0),
                "{name}"
            );
        }
    }
}

#[test]
fn bad_options_are_refused_with_the_value_quoted() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.kcap");
    for (args, needle) in [
        (vec!["--vignetting", "3"], "'3'"),
        (vec!["--resolution", "320"], "320"),
        (vec!["--fps", "9"], "9 fps"),
        (vec!["--plan", "list", "--settings", "10,x,0"], "\"x\""),
        (vec!["--loads", "40"], "\"40\""),
        (vec!["--preset", "dim"], "\"dim\""),
        (vec!["--rssi", "-200"], "'-200'"),
    ] {
        let o = kneebench()
            .arg("sim")
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}
