//! The commissioning certificate of a simulated sweep: written twice it is the same
//! bytes; every number on the page is the one its source file holds; the force
//! agreement is recomputed independently (`tests/scripts/bland_altman_check.py`);
//! a real headless Chromium renders the page; a directory without a sweep, or
//! whose logs disagree, gets a one-line error naming the file and nothing written.

use crate::support::logs;
use crate::support::sweeps;

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// One small simulated sweep (12 settings, 2 frames each, its capture recorded),
/// shared by the tests of this file.
fn sweep_dir() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &DIR.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let plan = tmp.path().join("plan.csv");
        let mut text = String::from("pitch_deg,yaw_deg,tx_mm\n");
        for (i, p) in (0..=90).step_by(10).enumerate().take(12) {
            let y = [-10, 0, 10][i % 3];
            let t = [-10, 5, 0, 10][i % 4];
            writeln!(text, "{p},{y},{t}").unwrap();
        }
        text.push_str("40,15,-15\n45,-15,15\n");
        std::fs::write(&plan, text).unwrap();
        let out = tmp.path().join("run");
        let capture = tmp.path().join("sweep.kcap.zst");
        sweeps::sweep(&plan, 2, &out, &["--capture", capture.to_str().unwrap()]);
        (tmp, out)
    })
    .1
}

/// A copy of the sweep's run to certify (the tests do not share outputs).
fn copy_of_run(name: &str) -> (tempfile::TempDir, PathBuf) {
    let src = sweep_dir();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join(name);
    std::fs::create_dir(&dir).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    (tmp, dir)
}

/// `kneebench certificate DIR`, whatever its outcome.
fn certify(dir: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .arg("certificate")
        .arg(dir)
        .output()
        .unwrap()
}

#[test]
fn twice_the_same_bytes_and_self_contained() {
    let (_tmp, dir) = copy_of_run("twice");
    let o = certify(&dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read(dir.join("certificate.html")).unwrap();
    let json = std::fs::read(dir.join("certificate.json")).unwrap();
    let o = certify(&dir);
    assert!(o.status.success());
    assert!(html == std::fs::read(dir.join("certificate.html")).unwrap());
    assert!(json == std::fs::read(dir.join("certificate.json")).unwrap());
    let text = String::from_utf8(html).unwrap();
    // nothing to fetch: every picture inline, no link, script or stylesheet file
    assert!(!text.contains("http://") && !text.contains("https://"));
    assert!(!text.contains("<script") && !text.contains("<link"));
    let images = text.matches("<img ").count();
    assert_eq!(
        images,
        text.matches("src=\"data:image/png;base64,").count(),
        "every image inline"
    );
    // two heat maps and the force agreement
    assert_eq!(images, 3, "{images} pictures");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("certificate.html"), "{stdout}");
}

/// The certificate's JSON value at `row`/`col` as the page's cells name it.
fn json_value(json: &serde_json::Value, row: &str, col: &str) -> Option<f64> {
    let v = match row {
        "frames" => &json[col],
        "cross_check" => &json["cross_check"][col],
        r if r.starts_with("provenance.") => {
            let i: usize = r["provenance.".len()..].parse().ok()?;
            &json["provenance"][i]["residuals"][col]
        }
        compartment => json["agreement"]
            .as_array()?
            .iter()
            .find(|a| a["compartment"] == compartment)?
            .get(col)?,
    };
    v.as_f64()
}

/// Every `<td class="num" data-src=… data-row=… data-col=…>` cell of the page.
fn number_cells(html: &str) -> Vec<[String; 4]> {
    let attr = |tag: &str, name: &str| -> String {
        let key = format!("{name}=\"");
        let at = tag.find(&key).unwrap() + key.len();
        tag[at..at + tag[at..].find('"').unwrap()].to_owned()
    };
    let mut out = Vec::new();
    let mut rest = html;
    while let Some(at) = rest.find("<td class=\"num\"") {
        rest = &rest[at..];
        let close = rest.find('>').unwrap();
        let tag = &rest[..close];
        let end = rest.find("</td>").unwrap();
        let text = rest[close + 1..end].to_owned();
        out.push([
            attr(tag, "data-src"),
            attr(tag, "data-row"),
            attr(tag, "data-col"),
            text,
        ]);
        rest = &rest[end..];
    }
    out
}

#[test]
fn every_number_on_the_page_is_its_source_files() {
    let (_tmp, dir) = copy_of_run("numbers");
    assert!(certify(&dir).status.success());
    let html = std::fs::read_to_string(dir.join("certificate.html")).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("certificate.json")).unwrap())
            .unwrap();
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    let csv: HashMap<&str, Vec<HashMap<String, String>>> =
        ["summary.csv", "rig.csv", "registered.csv"]
            .into_iter()
            .map(|f| (f, logs::rows(&dir.join(f))))
            .collect();
    // the rest of the page's text holds no number outside these cells but the
    // identities (serials, checksums, dates, version): checked by the cell count
    let cells = number_cells(&html);
    let mut by_source: HashMap<String, usize> = HashMap::new();
    for [src, row, col, text] in &cells {
        *by_source.entry(src.clone()).or_default() += 1;
        let want: Option<String> = match src.as_str() {
            "summary.csv" | "rig.csv" | "registered.csv" => csv[src.as_str()]
                .iter()
                .find(|r| r["quantity"] == *row)
                .map(|r| r[col].clone()),
            "run.json" => run[row.as_str()][col.as_str()]
                .as_f64()
                .map(|v| v.to_string()),
            "certificate.json" => json_value(&json, row, col).map(|v| v.to_string()),
            other => panic!("a cell from {other:?}"),
        };
        let want = want.unwrap_or_else(|| panic!("{src} has no {row}/{col}"));
        let (got, want_num) = (text.parse::<f64>(), want.parse::<f64>());
        match (got, want_num) {
            (Ok(g), Ok(w)) => assert!(
                (g - w).abs() <= 5e-7 * w.abs().max(1.0),
                "{src} {row}/{col}: page {text}, file {want}"
            ),
            _ => assert!(
                text == "–" && want.is_empty(),
                "{src} {row}/{col}: page {text:?}, file {want:?}"
            ),
        }
        // the page prints a CSV's cell exactly as the file does
        if ["summary.csv", "rig.csv", "registered.csv"].contains(&src.as_str()) && !want.is_empty()
        {
            assert_eq!(*text, want, "{src} {row}/{col}");
        }
    }
    // Table 2 and Table 1 raw and registered for pitch, yaw and tx, the rig's six rows
    for (src, at_least) in [
        ("summary.csv", 3 * 7 + 6 * 7 + 3 * 7),
        ("registered.csv", 3 * 7 + 6),
        ("rig.csv", 6 * 3 + 6),
        ("certificate.json", 3 + 4 + 2 * 7),
        ("run.json", 4 + 10),
    ] {
        let n = by_source.get(src).copied().unwrap_or(0);
        assert!(n >= at_least, "{n} cells from {src}: {by_source:?}");
    }
    // the verdict is the judged lines'
    let judged = json["judged"].as_array().unwrap();
    let failed = judged.iter().any(|j| j["verdict"] == "FAIL");
    assert_eq!(json["verdict"], if failed { "FAIL" } else { "PASS" });
    assert!(html.contains(&format!(
        "Verdict: <span class=\"{0}\">{0}</span>",
        json["verdict"].as_str().unwrap()
    )));
    // identity and provenance come from the run
    assert_eq!(json["capture_sha256"], run["capture_sha256"]);
    assert_eq!(json["profile_sha256"], run["profile_sha256"]);
    assert_eq!(json["receiver"]["serial"], run["receiver"]["serial"]);
    assert!(html.contains(run["capture_sha256"].as_str().unwrap()));
    assert!(run["capture_sha256"].as_str().unwrap().len() == 64);
}

#[test]
fn force_agreement_equals_an_independent_recomputation() {
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("python3 missing: bland_altman_check.py skipped");
        return;
    }
    let (_tmp, dir) = copy_of_run("agreement");
    assert!(certify(&dir).status.success());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/bland_altman_check.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("agree: 2 compartments"), "{stdout}");
    // the simulated loads vary, so the slope is determined
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("certificate.json")).unwrap())
            .unwrap();
    for a in json["agreement"].as_array().unwrap() {
        assert!(a["slope"].is_f64() && a["loa_high"].is_f64(), "{a}");
    }
}

/// Chromium from the distribution (`chromium`, or `chromium-browser` on some).
fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser"].into_iter().find(|c| {
        Command::new(c)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

#[test]
fn a_headless_browser_renders_the_page() {
    let Some(browser) = chromium() else {
        eprintln!(
            "skipped: no chromium on PATH to render certificate.html (install the \
             distribution's package: apt-get install chromium)"
        );
        return;
    };
    let (tmp, dir) = copy_of_run("browser");
    assert!(certify(&dir).status.success());
    let page = dir.join("certificate.html");
    let url = format!("file://{}", page.display());
    let profile = tmp.path().join("chromium-profile");
    let shot = tmp.path().join("shot.png");
    let base = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
    ];
    let run = |extra: &[String]| {
        Command::new(browser)
            .args(base)
            .arg(format!("--user-data-dir={}", profile.display()))
            .args(extra)
            .arg(&url)
            .output()
            .unwrap()
    };
    let dom = run(&["--dump-dom".to_owned()]);
    let text = String::from_utf8_lossy(&dom.stdout);
    assert!(
        dom.status.success(),
        "{}",
        String::from_utf8_lossy(&dom.stderr)
    );
    // the browser parsed the whole page: the title, the verdict, every table and
    // every picture decoded from its data: URI
    assert!(text.contains("Commissioning certificate"), "{text}");
    assert!(text.contains("id=\"verdict\""), "{text}");
    assert!(text.contains("Rig registration") && text.contains("Force agreement"));
    assert_eq!(text.matches("data:image/png;base64,").count(), 3);
    let shot_arg = format!("--screenshot={}", shot.display());
    let o = run(&[shot_arg, "--window-size=1200,3000".to_owned()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let png = std::fs::read(&shot).unwrap();
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "{} bytes",
        png.len()
    );
}

/// A certificate refused: exit 1, one line on stderr naming `file`, nothing written.
fn refused(dir: &Path, file: &str, why: &str) {
    let o = certify(dir);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains(file) && err.contains(why), "{err}");
    for f in ["certificate.html", "certificate.json"] {
        assert!(!dir.join(f).exists(), "{f} written: {err}");
    }
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn no_sweep_or_logs_that_disagree_are_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    refused(tmp.path(), "frames.csv", "missing");
    // a run whose frames fall under no setting
    let (_t, dir) = copy_of_run("kinetic");
    let mut rdr = csv::Reader::from_path(dir.join("frames.csv")).unwrap();
    let head = rdr.headers().unwrap().clone();
    let kind = head.iter().position(|c| c == "gt_kind").unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(Result::unwrap).collect();
    let mut w = csv::Writer::from_path(dir.join("frames.csv")).unwrap();
    w.write_record(&head).unwrap();
    for r in rows {
        let cells: Vec<&str> = r
            .iter()
            .enumerate()
            .map(|(i, c)| if i == kind { "moving" } else { c })
            .collect();
        w.write_record(cells).unwrap();
    }
    w.flush().unwrap();
    refused(&dir, "frames.csv", "not a sweep");
    // a summary edited after the run
    let (_t, dir) = copy_of_run("edited");
    let s = std::fs::read_to_string(dir.join("summary.csv")).unwrap();
    let pitch = s.lines().find(|l| l.starts_with("pitch,")).unwrap();
    let mut cells: Vec<String> = pitch.split(',').map(str::to_owned).collect();
    cells[3] = "0.001".to_owned();
    std::fs::write(dir.join("summary.csv"), s.replace(pitch, &cells.join(","))).unwrap();
    refused(&dir, "summary.csv", "disagree");
    // a rig file of another run
    let (_t, dir) = copy_of_run("rig");
    let r = std::fs::read_to_string(dir.join("rig.csv")).unwrap();
    let tz = r.lines().find(|l| l.starts_with("tz,")).unwrap();
    std::fs::write(dir.join("rig.csv"), r.replace(tz, "tz,mm,0.9,0.01,20")).unwrap();
    refused(&dir, "rig.csv", "disagree");
    // run.json counting other frames
    let (_t, dir) = copy_of_run("run");
    let mut run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    run["frames"]["total"] = serde_json::json!(3);
    std::fs::write(dir.join("run.json"), run.to_string()).unwrap();
    refused(&dir, "run.json", "disagree");
    // a log missing
    let (_t, dir) = copy_of_run("missing");
    std::fs::remove_file(dir.join("registered.csv")).unwrap();
    refused(&dir, "registered.csv", "missing");
}

#[test]
fn a_replay_of_the_sweeps_capture_registers_the_same_rig() {
    let run = sweep_dir();
    let capture = run.parent().unwrap().join("sweep.kcap.zst");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("replay");
    sweeps::replay(&capture, &out);
    for f in ["rig.csv", "registered.csv"] {
        let a = std::fs::read_to_string(run.join(f)).unwrap();
        let b = std::fs::read_to_string(out.join(f)).unwrap();
        assert_eq!(a, b, "{f}");
    }
    // and the replay's run is certified alike
    let o = certify(&out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
