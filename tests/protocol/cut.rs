//! `kneebench cut`: frames cut out of a capture keep their packets byte for
//! byte, and with `--annotations` what a replay needs to know about them.

use std::path::{Path, PathBuf};
use std::process::Command;

use kneebench::capture::CaptureReader;
use kneebench::protocol::{FrameView, PacketType};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("captures/sweep-subset-240.kcap.zst")
}

/// Every packet of a capture: its type, the frame's sequence number, its bytes.
fn packets(path: &Path) -> Vec<(PacketType, Option<u32>, Vec<u8>)> {
    let mut out = Vec::new();
    CaptureReader::open(path)
        .unwrap()
        .for_each(|raw| {
            let seq = (raw.packet_type == PacketType::Frame)
                .then(|| FrameView::parse(raw.payload).unwrap().header.frame_seq);
            out.push((raw.packet_type, seq, raw.bytes.to_vec()));
        })
        .unwrap();
    out
}

/// `kneebench cut` of the fixture's `frames` into `out`.
fn cut_fixture(frames: &str, annotations: bool, out: &Path) -> std::process::Output {
    let fixture = fixture();
    let mut args = vec![fixture.to_str().unwrap(), "--frames", frames];
    if annotations {
        args.push("--annotations");
    }
    args.extend(["--out", out.to_str().unwrap()]);
    cut(&args)
}

fn cut(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .arg("cut")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn cut_frames_are_the_source_packets_byte_for_byte() {
    let source = packets(&fixture());
    let seqs: Vec<u32> = source.iter().filter_map(|p| p.1).collect();
    assert!(seqs.len() > 10, "the premise: a capture of many frames");
    let (a, b, c) = (seqs[2], seqs[7], seqs[9]);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cut.kcap.zst");
    let list = format!("{a},{b}-{c}");
    let o = cut_fixture(&list, false, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got = packets(&out);
    let want: Vec<_> = source
        .iter()
        .filter(|p| p.1.is_some_and(|s| s == a || (b..=c).contains(&s)))
        .cloned()
        .collect();
    assert_eq!(got.len(), 1 + (c - b + 1) as usize);
    assert_eq!(got, want, "frames only, as they came");
    // an existing output is not overwritten
    let o = cut_fixture(&list, false, &out);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("exists"), "{err}");
}

#[test]
fn cut_with_annotations_keeps_the_setting_and_clock_of_its_frames() {
    let source = packets(&fixture());
    let seqs: Vec<u32> = source.iter().filter_map(|p| p.1).collect();
    let (b, c) = (seqs[12], seqs[15]);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cut.kcap");
    let list = format!("{b}-{c}");
    let o = cut_fixture(&list, true, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got = packets(&out);
    // from the first kept frame to the last, every packet as it came
    let first = source.iter().position(|p| p.1 == Some(b)).unwrap();
    let last = source.iter().position(|p| p.1 == Some(c)).unwrap();
    let span = &source[first..=last];
    assert!(got.ends_with(span), "the packets of the span, in order");
    // and before them the last packet of each other type before the span
    let head = &got[..got.len() - span.len()];
    for kind in [
        PacketType::Info,
        PacketType::Annotation,
        PacketType::HostTime,
    ] {
        let last_before = source[..first].iter().rev().find(|p| p.0 == kind).unwrap();
        assert!(
            head.contains(last_before),
            "{kind:?}: the last one before the first frame"
        );
    }
    assert!(head.iter().all(|p| p.0 != PacketType::Frame));
}

#[test]
fn a_frame_list_without_frames_of_the_capture_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("none.kcap");
    let o = cut_fixture("4000000000", false, &out);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no frame"), "{err}");
    assert!(!out.exists(), "no empty capture left behind");
    let o = cut_fixture("7-3", false, Path::new("x.kcap"));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("\"7-3\""));
}
