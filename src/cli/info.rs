//! `kneebench info CAPTURE [--json]`: what a capture holds and how damaged it is.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use serde::Serialize;

use crate::analysis::{Analyzer, Event, GroundTruth, LinkStats};
use crate::capture::CaptureReader;
use crate::profile::Profile;
use crate::protocol::{Info, PacketType, ParseStats};

/// Arguments of `info`.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// Capture file (raw or .kcap.zst).
    pub capture: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Device profile for force conversion (a path, or a name under profiles/).
    #[arg(long, env = "KNEEBENCH_PROFILE", default_value = "reference")]
    pub profile: String,
}

/// The facts `info` prints; also its JSON form.
#[derive(Debug, Serialize)]
pub struct CaptureInfo {
    /// the file
    pub path: PathBuf,
    /// bytes on disk
    pub file_bytes: u64,
    /// zstd-compressed
    pub compressed: bool,
    /// packets by type name
    pub packets: BTreeMap<&'static str, u64>,
    /// the parser's counters
    pub parse: ParseStats,
    /// frames, sizes, time spans, radio and force-sample losses
    pub link: LinkStats,
    /// setting annotations
    pub settings: u64,
    /// distinct setting labels
    pub setting_labels: usize,
    /// `moving` annotations
    pub moving: u64,
    /// annotations that could not be understood
    pub bad_annotations: u64,
    /// the receiver, if an INFO was seen
    pub receiver: Option<Info>,
    /// a zstd stream cut short
    pub compression_damage: Option<String>,
}

/// Reads the whole capture and gathers [`CaptureInfo`].
pub fn gather(capture: &std::path::Path, profile: Profile) -> anyhow::Result<CaptureInfo> {
    let reader = CaptureReader::open(capture)?;
    let mut analyzer = Analyzer::new(profile);
    let (mut settings, mut moving) = (0, 0);
    let mut labels = std::collections::BTreeSet::new();
    let report = reader.for_each(|raw| match analyzer.packet(&raw, None) {
        Event::Annotation(GroundTruth::Setting(s)) => {
            settings += 1;
            if let Some(l) = s.label {
                labels.insert(l);
            }
        }
        Event::Annotation(GroundTruth::Moving(_)) => moving += 1,
        _ => {}
    })?;
    analyzer.link.parse = report.parse;
    Ok(CaptureInfo {
        path: capture.to_owned(),
        file_bytes: report.file_bytes,
        compressed: report.compressed,
        packets: PacketType::ALL
            .iter()
            .map(|t| (t.name(), report.parse.count(*t)))
            .collect(),
        parse: report.parse,
        link: analyzer.link.clone(),
        settings,
        setting_labels: labels.len(),
        moving,
        bad_annotations: analyzer.bad_annotations,
        receiver: analyzer.info.clone(),
        compression_damage: report.compression_damage,
    })
}

fn span(s: Option<(u64, u64)>) -> String {
    s.map_or_else(
        || "-".to_owned(),
        |(a, b)| format!("{:.3} s ({a} to {b} µs)", (b - a) as f64 * 1e-6),
    )
}

/// Runs `info`.
pub fn run(args: &InfoArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::find(&args.profile)?;
    let info = gather(&args.capture, profile)?;
    if args.json {
        println!("{}", serde_json::to_string(&info)?);
        return Ok(ExitCode::SUCCESS);
    }
    let p = &info.parse;
    let l = &info.link;
    println!(
        "capture     {:?} ({} bytes{})",
        info.path,
        info.file_bytes,
        if info.compressed { ", zstd" } else { "" }
    );
    let packets: Vec<String> = info
        .packets
        .iter()
        .filter(|(_, n)| **n > 0)
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    println!(
        "packets     {}",
        if packets.is_empty() {
            "none".to_owned()
        } else {
            packets.join(", ")
        }
    );
    let sizes: Vec<String> = l
        .frames_by_size
        .iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    println!("frames      {} ({})", l.frames, sizes.join(", "));
    println!("device time {}", span(l.device_time_span_us));
    println!("host time   {}", span(l.host_time_span_us));
    if let Some(fps) = l.mean_device_fps() {
        println!("frame rate  {fps:.2} fps (device clock)");
    }
    println!(
        "settings    {} annotations ({} labels), {} moving, {} not understood",
        info.settings, info.setting_labels, info.moving, info.bad_annotations
    );
    println!(
        "radio       {} lost rows, {} loss, {} force blocks rejected, {} force samples missing",
        l.lost_rows,
        l.radio_loss_pct()
            .map_or_else(|| "-".to_owned(), |v| format!("{v:.2} %")),
        l.force_blocks_rejected,
        l.missing_samples
    );
    println!(
        "damage      {} garbage bytes, {} bad crc, {} bad flags, {} too long, {} unknown type, {} short payload, {} truncated",
        p.garbage_bytes,
        p.bad_crc,
        p.bad_flags,
        p.too_long,
        p.unknown_type,
        p.short_payload,
        p.truncated
    );
    if let Some(z) = &info.compression_damage {
        println!("compressed  stream cut short: {z}");
    }
    if let Some(r) = &info.receiver {
        println!(
            "receiver    {} firmware {}.{}.{} device {:#010x}",
            r.serial, r.firmware[0], r.firmware[1], r.firmware[2], r.device_id
        );
    }
    Ok(ExitCode::SUCCESS)
}
