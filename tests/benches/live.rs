//! Issue 7: latency from a FRAME's last byte read off the link to its record in the
//! screen state, with the recorder and the CSV logs running (target ≤ 20 ms at 240²).
//!
//! A link source hands out one simulated frame per iteration; the time measured runs
//! from handing its bytes to the reader until the screen's `watch` shows the frame.
//! `cargo bench --bench live`

use std::sync::mpsc;
use std::time::Duration;

use kneebench::live::{Live, LiveOptions};
use kneebench::profile::Profile;
use kneebench::sim::{Emitted, SimConfig, Simulator};

fn main() {
    divan::main();
}

#[path = "support/channel.rs"]
mod channel;
use channel::ChannelConnector;

/// Simulated 240² frames (whole packets) of the reference sweep.
fn frames(n: usize) -> Vec<Vec<u8>> {
    let profile = Profile::reference();
    let config = SimConfig {
        plan: kneebench::sim::platform::Plan::grid(&profile),
        frames_per_setting: 1,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&profile, &config).unwrap();
    let mut out = Vec::new();
    let mut frames = Vec::new();
    while frames.len() < n && !sim.finished() {
        sim.step(&mut out);
        for e in out.drain(..) {
            if let Emitted::Receiver(b) = e {
                if b.len() > 100_000 {
                    frames.push(b);
                }
            }
        }
    }
    frames
}

#[divan::bench(sample_count = 60, sample_size = 1)]
fn frame_to_screen_state_240(bencher: divan::Bencher) {
    let dir = tempfile::tempdir().unwrap();
    let (tx, rx) = mpsc::channel();
    let mut options = LiveOptions::new(Profile::reference());
    options.record = Some((
        dir.path().join("bench.kcap"),
        kneebench::capture::Compression::Raw,
    ));
    options.log_dir = Some(dir.path().to_owned());
    let live = Live::start(Box::new(ChannelConnector(Some(rx))), options).unwrap();
    let mut watch = live.watch();
    let frames = frames(60);
    let mut i = 0;
    bencher.bench_local(|| {
        let before = watch.borrow().frames;
        tx.send(frames[i % frames.len()].clone()).unwrap();
        i += 1;
        while watch.borrow().frames == before {
            // blocking wait for the next snapshot
            futures_lite_block(&mut watch);
        }
    });
    drop(tx);
    let _ = live.stop();
}

fn futures_lite_block(
    w: &mut tokio::sync::watch::Receiver<std::sync::Arc<kneebench::live::Snapshot>>,
) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .unwrap();
    rt.block_on(async {
        let _ = tokio::time::timeout(Duration::from_millis(200), w.changed()).await;
    });
}
