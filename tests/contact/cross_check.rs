//! The force–vision cross-check and the contact map on the simulator, through the
//! console's chain (release-mode measurements: `cargo test --release --test
//! contact_cross_check -- --nocapture`).
//!
//! - A device whose forces follow its contact (`contact.md` §4) over a spread of the
//!   reference sweep: the cross-check says `ok` on at least 98 % of the checked
//!   compartments; with two sensors' wires swapped (`--swap-wires 0,3`, the two
//!   anterior sensors' leads crossed between the compartments) it says `disagree`
//!   on most of them.
//! - The ill-fitted kinetic plan: a compartment the truth says lifted off (gap over
//!   0.6 mm) shows no contact, one in contact (gap under 0.4 mm) shows contact, on at
//!   least 95 % of the posed frames.

use crate::support::logs;
use crate::support::sweeps;

use std::collections::HashMap;
use std::path::Path;

use kneebench::analysis::FrameRecord;
use kneebench::contact::ContactModel;
use kneebench::geometry::Pose;
use kneebench::profile::Profile;
use kneebench::session::Session;
use kneebench::sim::platform::{Fit, Plan};
use kneebench::sim::{Emitted, SimConfig, Simulator};

/// The cross-check words of a simulated sweep's frames under settings: (ok,
/// disagree, unchecked).
fn sweep_checks(dir: &Path, name: &str, extra: &[&str]) -> (usize, usize, usize) {
    let out = dir.join(name);
    sweeps::sweep(&sweeps::grid_plan(dir, 7), 2, &out, extra);
    let mut n = (0, 0, 0);
    for r in logs::rows(&out.join("frames.csv"))
        .iter()
        .filter(|r| r["gt_kind"] == "setting")
    {
        for side in ["medial", "lateral"] {
            match r[&format!("cross_check_{side}")].as_str() {
                "ok" => n.0 += 1,
                "disagree" => n.1 += 1,
                "unchecked" => n.2 += 1,
                other => panic!("cross_check_{side} = {other:?}"),
            }
        }
    }
    n
}

#[test]
#[cfg_attr(debug_assertions, ignore = "a measurement: run with --release")]
fn the_cross_check_passes_a_consistent_device_and_catches_swapped_wires() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, dis, unchecked) = sweep_checks(dir.path(), "consistent", &[]);
    let rate = ok as f64 / (ok + dis) as f64;
    eprintln!(
        "consistent: ok {ok}, disagree {dis}, unchecked {unchecked}: ok on {:.1} %",
        100.0 * rate
    );
    assert!(ok + dis > 100, "too few checked: {ok} + {dis}");
    assert!(
        rate >= 0.98,
        "ok on {:.1} % of the checked compartments",
        100.0 * rate
    );
    let (ok, dis, unchecked) = sweep_checks(dir.path(), "swapped", &["--swap-wires", "0,3"]);
    let rate = dis as f64 / (ok + dis) as f64;
    eprintln!(
        "wires 0 and 3 swapped: ok {ok}, disagree {dis}, unchecked {unchecked}: disagree on {:.1} %",
        100.0 * rate
    );
    assert!(rate > 0.5, "disagree on {:.1} %", 100.0 * rate);
}

/// The ill-fitted kinetic plan through the chain: each posed frame's contact at its
/// pose against the contact at the simulator's true pose.
#[test]
#[cfg_attr(debug_assertions, ignore = "a measurement: run with --release")]
fn lift_off_and_contact_on_the_ill_fitted_plan() {
    let profile = Profile::reference();
    let model = ContactModel::reference();
    let (mut frames, mut right_frames, mut judged, mut right) = (0, 0, 0, 0);
    let (mut lifted, mut touching) = (0, 0);
    for seed in 1..=3 {
        let config = SimConfig {
            seed,
            plan: Plan::Kinetic(Fit::Bad),
            frames_per_setting: 2,
            ..SimConfig::default()
        };
        let mut sim = Simulator::new(&profile, &config).unwrap();
        let mut session = Session::new(profile.clone(), None, None, false).unwrap();
        let mut truth: HashMap<u32, (Pose, bool)> = HashMap::new();
        let mut records: Vec<FrameRecord> = Vec::new();
        let mut out = Vec::new();
        let mut host_time = None;
        while !sim.finished() {
            sim.step(&mut out);
            if let Some(f) = sim.last_frame() {
                let kinetic =
                    matches!(f.annotation, kneebench::protocol::Annotation::Moving { .. });
                truth.entry(f.frame_seq).or_insert((f.pose, kinetic));
            }
            for e in out.drain(..) {
                match e {
                    Emitted::HostTime(t) => host_time = Some(t),
                    Emitted::Annotation(a) => session.annotate(a),
                    Emitted::Receiver(bytes) => session
                        .bytes(&bytes, host_time.take(), |r, _| records.push(r.clone()))
                        .unwrap(),
                }
            }
        }
        session.finish().unwrap();
        for r in &records {
            let Some(&(pose, true)) = truth.get(&r.header.frame_seq) else {
                continue;
            };
            let Some(est) = r.contact.contact else {
                continue;
            };
            let want = model.contact(&pose);
            frames += 1;
            let mut all = true;
            for k in 0..2 {
                let Some(gap) = want[k].gap_mm else { continue };
                let shows = est[k].cells > 0;
                let ok = if gap > 0.6 {
                    lifted += 1;
                    !shows
                } else if gap < 0.4 {
                    touching += 1;
                    shows
                } else {
                    continue;
                };
                judged += 1;
                right += usize::from(ok);
                all &= ok;
            }
            right_frames += usize::from(all);
        }
    }
    let frame_rate = right_frames as f64 / frames as f64;
    eprintln!(
        "ill fitted, 3 seeds: {frames} posed frames, {:.1} % right; {judged} compartments judged ({lifted} lifted off, {touching} in contact), {:.1} % right",
        100.0 * frame_rate,
        100.0 * right as f64 / judged as f64
    );
    assert!(
        lifted >= 10 && touching >= 10,
        "the plan lifts off and touches: {lifted}, {touching}"
    );
    assert!(
        frame_rate >= 0.95,
        "{:.1} % of posed frames",
        100.0 * frame_rate
    );
}
