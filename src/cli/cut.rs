//! `kneebench cut CAPTURE --frames LIST --out FILE`: a few frames of a capture
//! into a capture of their own, packets byte for byte as they came (what the
//! fixtures under `captures/` are made with).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::Args;

use crate::capture::{CaptureReader, CaptureWriter, Compression};
use crate::protocol::{FrameView, PacketType};

/// Arguments of `cut`.
#[derive(Debug, Args)]
pub struct CutArgs {
    /// Capture file to cut from (raw or .kcap.zst).
    pub capture: PathBuf,
    /// Frame sequence numbers to keep: comma-separated numbers and ranges, e.g.
    /// `52,119-121`.
    #[arg(long, value_parser = parse_frame_list)]
    pub frames: FrameList,
    /// Also keep the packets that are not FRAMEs (receiver INFO, host time,
    /// status, setting and `moving` annotations) from the first kept frame to
    /// the last, and the last of each type before the first, so a replay of
    /// the cut knows the receiver, the clock and the setting.
    #[arg(long)]
    pub annotations: bool,
    /// Output capture (zstd, level 19, when it ends in .zst; raw otherwise). An
    /// existing file is refused.
    #[arg(long)]
    pub out: PathBuf,
}

/// Inclusive ranges of frame sequence numbers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameList(Vec<(u32, u32)>);

impl FrameList {
    fn contains(&self, seq: u32) -> bool {
        self.0.iter().any(|&(a, b)| (a..=b).contains(&seq))
    }

    fn last(&self) -> u32 {
        self.0.iter().map(|r| r.1).max().unwrap_or(0)
    }
}

/// Parses `52,119-121` into its ranges; an empty item, a reversed range or a
/// number out of range is an error that quotes it.
fn parse_frame_list(s: &str) -> Result<FrameList, String> {
    let number = |t: &str| {
        t.trim()
            .parse::<u32>()
            .map_err(|_| format!("bad frame number \"{}\" in \"{s}\"", t.trim()))
    };
    let mut ranges = Vec::new();
    for item in s.split(',') {
        let range = if let Some((a, b)) = item.split_once('-') {
            (number(a)?, number(b)?)
        } else {
            let n = number(item)?;
            (n, n)
        };
        if range.0 > range.1 {
            return Err(format!(
                "reversed frame range \"{}\" in \"{s}\"",
                item.trim()
            ));
        }
        ranges.push(range);
    }
    Ok(FrameList(ranges))
}

/// Runs `cut`: prints what it kept.
pub fn run(args: &CutArgs) -> anyhow::Result<ExitCode> {
    if args.out.exists() {
        bail!("output \"{}\" exists: not overwritten", args.out.display());
    }
    let compression = match Compression::for_path(&args.out) {
        Compression::Zstd(_) => Compression::Zstd(19),
        Compression::Raw => Compression::Raw,
    };
    let reader = CaptureReader::open(&args.capture)?;
    let mut writer = CaptureWriter::create(&args.out, compression, false)?;
    let (mut frames, mut others) = (0u64, 0u64);
    let mut failed = None;
    // before the first kept frame: the last packet of each other type, with
    // its offset in the stream; after the last frame of the list: nothing more
    let mut before: Vec<(u64, PacketType, Vec<u8>)> = Vec::new();
    let (mut started, mut done) = (false, false);
    let report = reader.for_each(|raw| {
        if failed.is_some() || done {
            return;
        }
        let mut out: Vec<&[u8]> = Vec::new();
        if raw.packet_type == PacketType::Frame {
            let Ok(view) = FrameView::parse(raw.payload) else {
                return;
            };
            let seq = view.header.frame_seq;
            if !args.frames.contains(seq) {
                return;
            }
            done = seq >= args.frames.last();
            if !started {
                started = true;
                before.sort_by_key(|p| p.0);
                for p in &before {
                    out.push(&p.2);
                    others += 1;
                }
            }
            frames += 1;
            out.push(raw.bytes);
        } else if args.annotations {
            if started {
                others += 1;
                out.push(raw.bytes);
            } else {
                before.retain(|p| p.1 != raw.packet_type);
                before.push((raw.offset, raw.packet_type, raw.bytes.to_vec()));
            }
        }
        for bytes in out {
            if let Err(e) = writer.received(bytes) {
                failed = Some(e);
                return;
            }
        }
    })?;
    if let Some(e) = failed {
        return Err(e).with_context(|| format!("writing \"{}\"", args.out.display()));
    }
    let bytes = writer.finish()?;
    if let Some(damage) = report.compression_damage {
        eprintln!(
            "kneebench: \"{}\" ends early: {damage}",
            args.capture.display()
        );
    }
    if frames == 0 {
        std::fs::remove_file(&args.out)
            .with_context(|| format!("removing the empty \"{}\"", args.out.display()))?;
        bail!(
            "no frame of \"{}\" has a sequence number in the list",
            args.capture.display()
        );
    }
    println!(
        "{}: {frames} frames and {others} other packets, {bytes} bytes",
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_lists_are_numbers_and_inclusive_ranges() {
        let l = parse_frame_list("52,119-121").unwrap();
        assert_eq!(l, FrameList(vec![(52, 52), (119, 121)]));
        assert!(l.contains(52) && l.contains(119) && l.contains(121));
        assert!(!l.contains(53) && !l.contains(118) && !l.contains(122));
    }

    #[test]
    fn bad_frame_lists_quote_the_bad_item() {
        let e = parse_frame_list("52,x").unwrap_err();
        assert!(e.contains("\"x\""), "{e}");
        let e = parse_frame_list("9-3").unwrap_err();
        assert!(e.contains("\"9-3\""), "{e}");
        assert!(parse_frame_list("1,,2").is_err());
    }
}
