//! `kneebench bench`: per-stage times of the per-frame chain on simulated frames, one
//! thread, as a quick table (`cargo bench` holds the benchmarks proper). Stages the
//! command times itself are timed in the thread's CPU time, which other work on a
//! shared machine does not inflate, and so are the tracker's own stages (its
//! [`TrackTimings`]).
//!
//! [`TrackTimings`]: crate::track::TrackTimings

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;

use crate::pose::{self, Method, PoseInput};
use crate::profile::Profile;
use crate::protocol::{FrameView, StreamParser};
use crate::sim::{Emitted, SimConfig, Simulator};
use crate::track::{FrameInput, TrackConfig, Tracker};
use crate::vision::{Denoiser, GrayImage, PreprocessConfig, Preprocessed, Preprocessor};

/// Arguments of `bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Frames per resolution.
    #[arg(long, default_value_t = 40)]
    pub frames: usize,
    /// Also time BM3D (slow: about 0.1 s a 240² frame).
    #[arg(long)]
    pub bm3d: bool,
    /// Device profile (a path, or a name under profiles/).
    #[arg(long, env = "KNEEBENCH_PROFILE", default_value = "reference")]
    pub profile: String,
}

#[derive(Default)]
struct Stage(Vec<Duration>);

impl Stage {
    /// Runs `f`, timing it in the thread's CPU time.
    fn time<T>(&mut self, f: impl FnOnce() -> T) -> T {
        let t = cpu_time::ThreadTime::now();
        let out = f();
        self.0.push(t.elapsed());
        out
    }

    fn push(&mut self, d: Duration) {
        self.0.push(d);
    }

    fn median_us(&self) -> Option<f64> {
        let mut v: Vec<f64> = self.0.iter().map(|d| d.as_secs_f64() * 1e6).collect();
        v.sort_by(f64::total_cmp);
        (!v.is_empty()).then(|| v[v.len() / 2])
    }
}

/// Times every stage at 240² and 480².
pub fn run(args: &BenchArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::find(&args.profile)?;
    println!(
        "{:<40} {:>12} {:>12}",
        "stage (median per frame, CPU)", "240²", "480²"
    );
    let mut rows: Vec<(String, [Option<f64>; 2])> = Vec::new();
    for (col, res) in [240u32, 480].into_iter().enumerate() {
        let Some(camera) = profile.camera(res, res) else {
            continue;
        };
        let grid = profile.sweep_grid();
        let step = (grid.len() / args.frames.max(1)).max(1);
        let list: Vec<(f64, f64, f64)> = grid
            .iter()
            .step_by(step)
            .take(args.frames)
            .copied()
            .collect();
        let fps = if res >= 480 { 3.0 } else { 8.0 };
        let config = SimConfig {
            resolution: res,
            fps,
            plan: crate::sim::platform::Plan::settings(&list),
            frames_per_setting: 1,
            ..SimConfig::default()
        };
        let mut sim = Simulator::new(&profile, &config)?;
        let mut render = Stage::default();
        let mut packets = Vec::new();
        let mut out = Vec::new();
        while !sim.finished() && packets.len() < args.frames {
            render.time(|| sim.step(&mut out));
            for e in out.drain(..) {
                if let Emitted::Receiver(b) = e {
                    if b.len() > 1000 {
                        packets.push(b);
                    }
                }
            }
        }
        let (mut parse, mut gray, mut fast, mut bm3d, mut p4p) = Default::default();
        let (mut acquire, mut track, mut identify) =
            (Stage::default(), Stage::default(), Stage::default());
        let (mut refine, mut tracked_frame, mut chain) =
            (Stage::default(), Stage::default(), Stage::default());
        let mut tracker = Tracker::new(&profile, &camera, TrackConfig::default())?;
        let mut pre = Preprocessor::new(PreprocessConfig {
            denoiser: Denoiser::default(),
            ..PreprocessConfig::default()
        })?;
        let mut bm3d_pre = Preprocessor::new(PreprocessConfig {
            denoiser: Denoiser::from_name("bm3d", 8.0 / 255.0)?,
            ..PreprocessConfig::default()
        })?;
        let mut scratch = Preprocessed::default();
        let contact_model = crate::contact::ContactModel::new(&profile).ok();
        let (mut contact, mut map) = (Stage::default(), crate::contact::ContactMap::default());
        for (k, bytes) in packets.iter().enumerate() {
            let mut payload = Vec::new();
            Stage::time(&mut parse, || {
                let mut p = StreamParser::new();
                p.feed(bytes, |raw| payload = raw.payload.to_vec());
            });
            let Ok(view) = FrameView::parse(&payload) else {
                continue;
            };
            let image = Stage::time(&mut gray, || GrayImage::from_frame(&view))?;
            Stage::time(&mut fast, || pre.run_frame(&view, None, &mut scratch))?;
            if args.bm3d && k < 3 {
                Stage::time(&mut bm3d, || bm3d_pre.run_frame(&view, None, &mut scratch))?;
            }
            // the global search on a frame alone, then the same frame tracked
            // from its own pose (what a frame costs while the track holds)
            tracker.reset();
            let input = FrameInput {
                image: &image,
                time_s: k as f64,
                prior: None,
            };
            let found = tracker.track(&input)?;
            acquire.push(found.timings.acquire + found.timings.identify);
            let again = Stage::time(&mut tracked_frame, || {
                tracker.track(&FrameInput {
                    time_s: k as f64 + 0.125,
                    ..input
                })
            })?;
            // parse, G channel and the tracked frame: what a frame costs the live
            // chain (the pre-processing above is for the console's picture only)
            let parse_gray = parse.0.last().copied().unwrap_or_default()
                + gray.0.last().copied().unwrap_or_default();
            chain.push(parse_gray + tracked_frame.0.last().copied().unwrap_or_default());
            track.push(again.timings.track);
            identify.push(again.timings.identify);
            refine.push(again.timings.refine);
            let Ok(tracked) = again.pose else { continue };
            let points = crate::pipeline::image_points(&tracked);
            let input = PoseInput::free(&points, &camera, &profile, Method::PaperP4p);
            let _ = Stage::time(&mut p4p, || pose::solve(&input));
            if let Some(m) = &contact_model {
                contact.time(|| m.map_into(&tracked.pose, &mut map));
            }
        }
        let stages: [(&str, &Stage); 13] = [
            ("simulator: render + encode", &render),
            ("parse (sync, CRC, views)", &parse),
            ("G channel + validity", &gray),
            ("denoise (fast) + retinex", &fast),
            ("denoise (BM3D) + retinex", &bm3d),
            ("track: global search (a frame alone)", &acquire),
            ("track: contour fit from the last pose", &track),
            ("track: identity check", &identify),
            ("track: photometric refinement", &refine),
            ("track: a tracked frame, whole", &tracked_frame),
            ("chain: parse → pose, tracking", &chain),
            ("pose: paper P4P (measured centres)", &p4p),
            ("contact: gap maps of both compartments", &contact),
        ];
        for (i, (name, s)) in stages.iter().enumerate() {
            if rows.len() <= i {
                rows.push(((*name).to_owned(), [None, None]));
            }
            rows[i].1[col] = s.median_us();
        }
    }
    let fmt = |v: Option<f64>| {
        v.map_or_else(
            || "-".to_owned(),
            |us| {
                if us >= 1000.0 {
                    format!("{:.2} ms", us / 1000.0)
                } else {
                    format!("{us:.1} µs")
                }
            },
        )
    };
    for (name, [a, b]) in rows {
        println!("{name:<40} {:>12} {:>12}", fmt(a), fmt(b));
    }
    Ok(ExitCode::SUCCESS)
}
