//! The simulator's byte stream through the product's own parser: every preset parses
//! cleanly, force blocks carry the loads put in, lost rows are marked, host commands
//! are answered, damage is what was asked for, and a seed makes it all repeatable.

use kneebench::profile::Profile;
use kneebench::protocol::annotation::Annotation;
use kneebench::protocol::force::{ForceBlock, ForceBlockError, ForceSampleTracker};
use kneebench::protocol::frame::FORCE_ROWS;
use kneebench::protocol::{FrameView, Info, PacketType, Status, StreamParser};
use kneebench::sim::damage::Damage;
use kneebench::sim::force::Loads;
use kneebench::sim::platform::{Fit, Plan};
use kneebench::sim::simulator::command_bytes;
use kneebench::sim::{Emitted, Preset, SimConfig, Simulator};

/// Runs a simulation to its end and returns the stream a capturing host would keep:
/// receiver bytes with the annotations inserted as ANNOTATION packets.
fn run(config: &SimConfig) -> Vec<u8> {
    let profile = Profile::reference();
    let mut sim = Simulator::new(&profile, config).unwrap();
    let mut bytes = Vec::new();
    sim.run(|e| match e {
        Emitted::Receiver(b) => bytes.extend_from_slice(&b),
        Emitted::Annotation(a) => a.encode(&mut bytes).unwrap(),
        Emitted::HostTime(t) => kneebench::protocol::packet::encode_host_time(t, &mut bytes),
    });
    bytes
}

fn short_plan() -> Plan {
    Plan::parse_list("0,0,0; 40,-10,5; 90,15,-15").unwrap()
}

#[derive(Default)]
struct Seen {
    frames: usize,
    status: usize,
    info: usize,
    blocks_ok: usize,
    blocks_lost_row: usize,
    lost_rows: usize,
    tracker: ForceSampleTracker,
}

/// Parses a stream and checks every frame against the spec and the annotations.
fn check(
    bytes: &[u8],
    width: usize,
    force_noise_n: f64,
) -> (Seen, kneebench::protocol::ParseStats) {
    let profile = Profile::reference();
    let mut seen = Seen::default();
    let mut setting: Option<Loads> = None;
    let mut parser = StreamParser::new();
    let mut on = |p: kneebench::protocol::RawPacket<'_>| match p.packet_type {
        PacketType::Annotation => {
            setting = match Annotation::decode(p.payload).unwrap() {
                Annotation::Setting(s) => Some(Loads {
                    medial_n: s.medial_n.unwrap(),
                    lateral_n: s.lateral_n.unwrap(),
                }),
                Annotation::Moving { .. } => None,
            };
        }
        PacketType::Status => {
            Status::decode(p.payload).unwrap();
            seen.status += 1;
        }
        PacketType::Info => {
            Info::decode(p.payload).unwrap();
            seen.info += 1;
        }
        PacketType::Frame => {
            let f = FrameView::parse(p.payload).unwrap();
            assert!(f.header.is_supported());
            assert_eq!(f.width(), width);
            seen.frames += 1;
            let lost = f.lost_rows();
            seen.lost_rows += lost;
            assert_eq!(usize::from(f.header.radio_expected), f.height());
            assert_eq!(usize::from(f.header.radio_received), f.height() - lost);
            for r in (0..f.height()).filter(|&r| !f.row_valid(r)) {
                assert!(f.row(r).iter().all(|&b| b == 0), "lost row {r} is zero");
            }
            match ForceBlock::decode(f.force_rows(), width * 2, |r| f.row_valid(r)) {
                Ok(block) => {
                    seen.blocks_ok += 1;
                    assert!(
                        (2..=5).contains(&block.samples.len()),
                        "{} samples at 8 fps",
                        block.samples.len()
                    );
                    seen.tracker.observe(&block.samples);
                    if let Some(loads) = setting {
                        let mean = block.mean_codes().unwrap();
                        let side = |medial: bool| -> f64 {
                            (0..6)
                                .filter(|&i| profile.is_medial(i) == medial)
                                .map(|i| profile.force_n(i, mean[i]))
                                .sum()
                        };
                        // three channels' noise averaged over n samples, 5 σ, plus rounding
                        let tol = 5.0 * force_noise_n * 3f64.sqrt()
                            / (block.samples.len() as f64).sqrt()
                            + 1e-3;
                        assert!(
                            (side(true) - loads.medial_n).abs() <= tol,
                            "medial {} vs {}",
                            side(true),
                            loads.medial_n
                        );
                        assert!(
                            (side(false) - loads.lateral_n).abs() <= tol,
                            "lateral {} vs {}",
                            side(false),
                            loads.lateral_n
                        );
                    }
                }
                Err(ForceBlockError::LostRow(r)) => {
                    assert!(r < FORCE_ROWS && !f.row_valid(r));
                    seen.blocks_lost_row += 1;
                }
                // a lost first row zeroes the magic itself
                Err(ForceBlockError::Magic) if !f.row_valid(0) => seen.blocks_lost_row += 1,
                Err(e) => panic!("frame {}: force block {e}", f.header.frame_seq),
            }
            // the image proper is not blank
            assert!(f.pixels[FORCE_ROWS * width * 2..].iter().any(|&b| b != 0));
        }
        _ => {}
    };
    parser.feed(bytes, &mut on);
    parser.finish(&mut on);
    (seen, *parser.stats())
}

#[test]
fn every_preset_parses_cleanly_and_carries_its_loads() {
    for preset in Preset::ALL {
        let noise = match preset {
            Preset::Clean => 0.0,
            Preset::Bench => 0.05,
            Preset::Harsh => 0.2,
        };
        let config = SimConfig {
            preset,
            plan: short_plan(),
            loads: vec![
                Loads {
                    medial_n: 40.0,
                    lateral_n: 35.0,
                },
                Loads {
                    medial_n: 12.5,
                    lateral_n: 60.0,
                },
            ],
            frames_per_setting: if preset == Preset::Harsh { 12 } else { 3 },
            seed: 9,
            ..SimConfig::default()
        };
        let bytes = run(&config);
        let (seen, stats) = check(&bytes, 240, noise);
        assert_eq!(stats.damage_events(), 0, "{preset}: {stats:?}");
        assert_eq!(stats.garbage_bytes, 0, "{preset}");
        assert_eq!(
            seen.info, 1,
            "{preset}: INFO answers the host's START_STREAM"
        );
        assert!(seen.frames >= 9 && seen.status >= 1, "{preset}");
        assert_eq!(seen.blocks_ok + seen.blocks_lost_row, seen.frames);
        // 30 Hz samples with an incrementing sequence: missing only where a block was lost
        if seen.blocks_lost_row == 0 {
            assert_eq!(seen.tracker.missing, 0, "{preset}");
        }
        match preset {
            Preset::Clean => assert_eq!(seen.lost_rows, 0),
            Preset::Harsh => assert!(
                seen.lost_rows > seen.frames,
                "harsh loses rows: {}",
                seen.lost_rows
            ),
            Preset::Bench => {}
        }
    }
}

#[test]
fn a_480_stream_at_3_fps_carries_about_ten_samples_a_frame() {
    let config = SimConfig {
        preset: Preset::Clean,
        resolution: 480,
        fps: 3.0,
        plan: Plan::settings(&[(20.0, 0.0, 0.0)]),
        frames_per_setting: 4,
        ..SimConfig::default()
    };
    let bytes = run(&config);
    let mut counts = Vec::new();
    kneebench::protocol::parser::parse_all(&bytes, |p| {
        if p.packet_type == PacketType::Frame {
            let f = FrameView::parse(p.payload).unwrap();
            assert_eq!(f.width(), 480);
            counts.push(
                ForceBlock::decode(f.force_rows(), 960, |r| f.row_valid(r))
                    .unwrap()
                    .samples
                    .len(),
            );
        }
    });
    assert_eq!(counts.len(), 4);
    assert!(counts[1..].iter().all(|&n| n == 10), "{counts:?}");
    let profile = Profile::reference();
    let bad = SimConfig { fps: 5.0, ..config };
    let e = Simulator::new(&profile, &bad).unwrap_err().to_string();
    assert!(e.contains("5 fps at 480x480"), "{e}");
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let config = SimConfig {
        plan: Plan::Kinetic(Fit::Bad),
        frames_per_setting: 1,
        fps: 8.0,
        ..SimConfig::default()
    };
    let a = run(&config);
    assert_eq!(a, run(&config));
    assert_ne!(a, run(&SimConfig { seed: 2, ..config }));
}

#[test]
fn host_commands_as_the_spec_says() {
    let profile = Profile::reference();
    let config = SimConfig {
        auto_start: false,
        repeat: true,
        plan: short_plan(),
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&profile, &config).unwrap();
    let kinds = |out: &[Emitted]| -> Vec<PacketType> {
        let mut v = Vec::new();
        for e in out {
            if let Emitted::Receiver(b) = e {
                kneebench::protocol::parser::parse_all(b, |p| v.push(p.packet_type));
            }
        }
        v
    };
    let mut out = Vec::new();
    while sim.now_us() < 2_500_000 {
        sim.step(&mut out);
    }
    let before = kinds(&out);
    assert!(
        !before.contains(&PacketType::Frame),
        "no frames before START_STREAM"
    );
    assert_eq!(
        before.iter().filter(|&&k| k == PacketType::Status).count(),
        2,
        "STATUS once a second"
    );
    out.clear();
    sim.host_bytes(&command_bytes(PacketType::GetInfo), &mut out);
    assert_eq!(kinds(&out), [PacketType::Info]);
    out.clear();
    let start = command_bytes(PacketType::StartStream);
    sim.host_bytes(&start[..3], &mut out);
    assert!(out.is_empty(), "half a command is not a command");
    sim.host_bytes(&start[3..], &mut out);
    while sim.now_us() < 4_500_000 {
        sim.step(&mut out);
    }
    let streaming = kinds(&out);
    assert_eq!(
        streaming[0],
        PacketType::Info,
        "START_STREAM is answered by INFO"
    );
    assert!(
        streaming
            .iter()
            .filter(|&&k| k == PacketType::Frame)
            .count()
            >= 14
    );
    out.clear();
    sim.host_bytes(&command_bytes(PacketType::StopStream), &mut out);
    while sim.now_us() < 6_500_000 {
        sim.step(&mut out);
    }
    let stopped = kinds(&out);
    assert!(!stopped.contains(&PacketType::Frame) && stopped.contains(&PacketType::Status));
    // older firmware streams from power-up
    let old = SimConfig {
        old_firmware: true,
        ..config
    };
    let mut sim = Simulator::new(&profile, &old).unwrap();
    let mut out = Vec::new();
    while sim.now_us() < 500_000 {
        sim.step(&mut out);
    }
    assert!(kinds(&out).contains(&PacketType::Frame));
}

#[test]
fn damage_is_what_was_asked_for() {
    let clean = run(&SimConfig {
        plan: short_plan(),
        ..SimConfig::default()
    });
    let damaged = run(&SimConfig {
        plan: short_plan(),
        damage: Damage {
            garbage_rate: 0.3,
            bad_crc_rate: 0.2,
            truncate: true,
        },
        ..SimConfig::default()
    });
    let count = |b: &[u8]| {
        let mut frames = 0;
        let stats = kneebench::protocol::parser::parse_all(b, |p| {
            frames += usize::from(p.packet_type == PacketType::Frame);
        });
        (frames, stats)
    };
    let (f0, s0) = count(&clean);
    let (f1, s1) = count(&damaged);
    assert_eq!(s0.damage_events() + s0.garbage_bytes, 0);
    assert!(
        s1.garbage_bytes > 0 && s1.bad_crc > 0 && s1.truncated == 1,
        "{s1:?}"
    );
    assert!(f1 < f0 && f1 * 2 > f0, "{f1} of {f0} frames survive");
}

#[test]
fn the_truth_of_each_frame_is_known() {
    let profile = Profile::reference();
    let config = SimConfig {
        plan: short_plan(),
        frames_per_setting: 2,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&profile, &config).unwrap();
    let mut out = Vec::new();
    let mut settings = 0;
    while !sim.finished() {
        out.clear();
        sim.step(&mut out);
        for e in &out {
            let Emitted::Receiver(b) = e else { continue };
            kneebench::protocol::parser::parse_all(b, |p| {
                if p.packet_type != PacketType::Frame {
                    return;
                }
                let f = FrameView::parse(p.payload).unwrap();
                let truth = sim.last_frame().unwrap();
                assert!(truth.forwarded);
                assert_eq!(
                    (truth.frame_seq, truth.device_time_us),
                    (f.header.frame_seq, f.header.device_time_us)
                );
                if let Annotation::Setting(s) = &truth.annotation {
                    let pose = kneebench::geometry::Pose::from_setting(
                        s.pitch_deg.unwrap(),
                        s.yaw_deg.unwrap(),
                        s.tx_mm.unwrap(),
                        37.0,
                    );
                    assert_eq!(truth.pose, pose);
                    settings += 1;
                }
            });
        }
    }
    assert_eq!(settings, 6);
}
