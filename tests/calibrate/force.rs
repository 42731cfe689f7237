//! Force calibration (issue 9): the simulator's deliberately miscalibrated device
//! (`ForceModel::miscalibrated`) is put through the weight sequence (`sim::weights`), and
//! the fitted profile must read every load from 0 to 45 N within 0.1 N of the truth;
//! headless from a capture whose `setting` annotations carry `channel_n`, through the
//! command, with the profile written, read back and its provenance.
#![allow(clippy::float_cmp)] // positions copied unchanged compare exactly

use std::process::Command;

use kneebench::calibrate::force::{Collector, fit, standard_sequence};
use kneebench::calibrate::{apply_force, force::ForceFit};
use kneebench::profile::Profile;
use kneebench::protocol::StreamParser;
use kneebench::sim::Emitted;
use kneebench::sim::force::ForceModel;
use kneebench::sim::weights::{WeightSession, run};

fn session(miscalibration: u64, sequence: Vec<[f64; 6]>) -> WeightSession {
    WeightSession {
        sequence,
        seconds_per_step: 1.5,
        seed: miscalibration + 100,
        miscalibration: Some(miscalibration),
        noise_n: 0.05,
    }
}

/// Runs a session through the protocol parser into the collector, as a capture would be.
fn calibrate(profile: &Profile, s: &WeightSession) -> (ForceFit, ForceModel) {
    let mut parser = StreamParser::new();
    let mut collector = Collector::new(6);
    let truth = run(profile, s, |e| {
        let mut bytes = Vec::new();
        match e {
            Emitted::Annotation(a) => a.encode(&mut bytes).unwrap(),
            Emitted::Receiver(b) => bytes = b,
            Emitted::HostTime(_) => {}
        }
        parser.feed(&bytes, |p| collector.packet(&p));
    })
    .unwrap();
    assert_eq!(collector.bad_blocks, 0);
    (
        fit(&collector.finish(), profile.force.range_n).unwrap(),
        truth,
    )
}

/// Largest error of the profile's reading of the true device over 0–45 N, per channel.
fn worst_error_n(profile: &Profile, truth: &ForceModel) -> [f64; 6] {
    std::array::from_fn(|c| {
        (0..=90)
            .map(|k| {
                let f = f64::from(k) * 0.5;
                let code = (truth.offsets()[c] + f / truth.gains()[c]).round();
                (profile.force_n(c, code) - f).abs()
            })
            .fold(0.0, f64::max)
    })
}

#[test]
fn the_miscalibrated_device_is_recovered_within_a_tenth_of_a_newton_over_0_to_45_n() {
    let reference = Profile::reference();
    for seed in [9, 23, 77] {
        let s = session(seed, standard_sequence(&[10.0, 20.0, 30.0, 45.0]));
        let (fit, truth) = calibrate(&reference, &s);
        let before = worst_error_n(&reference, &truth);
        let mut calibrated = reference.clone();
        apply_force(&mut calibrated, &fit);
        let after = worst_error_n(&calibrated, &truth);
        eprintln!("seed {seed}: worst error before {before:.3?} N, after {after:.4?} N");
        // the device really is off, by more than the acceptance on every channel
        assert!(before.iter().all(|&e| e > 0.3), "{before:?}");
        assert!(after.iter().all(|&e| e < 0.1), "{after:?}");
        for (c, ch) in fit.channels.iter().enumerate() {
            // a linear sensor with instant weights: linearity and hysteresis are noise
            assert!(ch.linearity_n < 0.05, "ch {c}: {}", ch.linearity_n);
            assert!(
                ch.hysteresis_n.is_some_and(|h| h < 0.05),
                "ch {c}: {:?}",
                ch.hysteresis_n
            );
            assert!(
                (ch.noise_n - 0.05).abs() < 0.01,
                "ch {c}: noise {}",
                ch.noise_n
            );
            assert_eq!(ch.loaded_stretches, 7);
            assert!((ch.max_load_n - 45.0).abs() < 1e-12);
        }
    }
}

#[test]
fn a_single_weight_per_sensor_is_enough_for_the_gain_but_gives_no_hysteresis() {
    let reference = Profile::reference();
    let (fit, truth) = calibrate(&reference, &session(5, standard_sequence(&[40.0])));
    let mut p = reference.clone();
    apply_force(&mut p, &fit);
    assert!(worst_error_n(&p, &truth).iter().all(|&e| e < 0.1));
    assert!(fit.channels.iter().all(|c| c.hysteresis_n.is_none()));
    assert!(fit.hysteresis_percent(0).is_none());
}

fn kneebench(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args(args)
        .env_remove("KNEEBENCH_PROFILE")
        .output()
        .unwrap()
}

#[test]
fn headless_from_a_capture_writes_a_profile_that_loads_with_its_provenance() {
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("weights.kcap.zst");
    let first = dir.path().join("sim.toml");
    // the simulated session, recorded as a capturing host would
    let o = kneebench(&[
        "calibrate",
        "force",
        "--simulate",
        "--miscalibration-seed",
        "31",
        "--weights",
        "15,45",
        "--samples",
        "30",
        "--record",
        cap.to_str().unwrap(),
        "--out",
        first.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("spacer.toml");
    let o = kneebench(&[
        "calibrate",
        "force",
        "--capture",
        cap.to_str().unwrap(),
        "--name",
        "spacer-17",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout.contains("linearity") && stdout.contains("hysteresis"),
        "{stdout}"
    );
    let p = Profile::load(&out).unwrap();
    assert_eq!(p.name, "spacer-17");
    // the capture gives exactly what the live run gave
    assert_eq!(p.force, Profile::load(&first).unwrap().force);
    let truth = ForceModel::new(&Profile::reference(), 0.0).miscalibrated(31);
    assert!(
        worst_error_n(&p, &truth).iter().all(|&e| e < 0.1),
        "{:?}",
        worst_error_n(&p, &truth)
    );
    // only the offsets and gains changed
    let r = Profile::reference();
    assert_eq!(p.camera, r.camera);
    assert_eq!(
        (p.force.range_n, p.force.medial_side),
        (r.force.range_n, r.force.medial_side)
    );
    assert!(
        p.force
            .channel
            .iter()
            .zip(&r.force.channel)
            .all(|(a, b)| a.x_mm == b.x_mm && a.y_mm == b.y_mm)
    );
    let prov = &p.provenance[0];
    assert_eq!(prov.section, "force");
    assert_eq!(prov.input.len(), 1);
    assert_eq!(prov.input[0].bytes, std::fs::metadata(&cap).unwrap().len());
    assert!(
        prov.residuals.contains_key("ch5-linearity-n")
            && prov.residuals.contains_key("ch0-hysteresis-n")
    );
}

#[test]
fn a_capture_without_an_unloaded_stretch_is_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("no-tare.kcap");
    let mut bytes = Vec::new();
    let sequence: Vec<[f64; 6]> = standard_sequence(&[20.0])
        .into_iter()
        .filter(|l| l.iter().any(|&f| f > 0.0))
        .collect();
    run(&Profile::reference(), &session(3, sequence), |e| match e {
        Emitted::Annotation(a) => a.encode(&mut bytes).unwrap(),
        Emitted::Receiver(b) => bytes.extend_from_slice(&b),
        Emitted::HostTime(_) => {}
    })
    .unwrap();
    std::fs::write(&cap, &bytes).unwrap();
    let out = dir.path().join("p.toml");
    let o = kneebench(&[
        "calibrate",
        "force",
        "--capture",
        cap.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.trim().lines().count() == 1,
        "{stderr}"
    );
    assert!(
        stderr.contains("no unloaded stretch to tare from"),
        "{stderr}"
    );
    assert!(!out.exists());
    let o = kneebench(&[
        "calibrate",
        "force",
        "--simulate",
        "--weights",
        "10,x",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("\"10,x\""),
        "{stderr}"
    );
}

/// The guided mode's plumbing over a live link: the simulated receiver on a
/// pseudo-terminal (it applies no weights, so the gains are meaningless here), the
/// prompts answered on stdin, the force samples of every step read and recorded.
#[cfg(unix)]
#[test]
fn guided_over_a_live_link_prompts_for_each_step_and_records_them() {
    use std::io::{BufRead, BufReader, Write};
    use std::process::Stdio;
    let mut sim = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args([
            "sim",
            "--pty",
            "--speed",
            "4",
            "--duration-s",
            "60",
            "--plan",
            "list",
            "--settings",
            "0,0,0",
            "--frames-per-setting",
            "5000",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(sim.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let port = line.trim().to_owned();
    let dir = tempfile::tempdir().unwrap();
    let (out, cap) = (dir.path().join("g.toml"), dir.path().join("g.kcap"));
    let mut guided = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args([
            "calibrate",
            "force",
            "--port",
            &port,
            "--weights",
            "10",
            "--samples",
            "4",
            "--settle-samples",
            "1",
        ])
        .args([
            "--record",
            cap.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // one Enter per step: unloaded, then 10 N on each sensor and off again
    guided
        .stdin
        .take()
        .unwrap()
        .write_all(&[b'\n'; 13])
        .unwrap();
    let o = guided.wait_with_output().unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("step 0: take every weight off")
            && stderr.contains("step 1: place 10 N on sensor 0"),
        "{stderr}"
    );
    assert_eq!(stderr.matches(" samples").count(), 13, "{stderr}");
    let p = Profile::load(&out).unwrap();
    assert_eq!(
        p.provenance[0].input[0].bytes,
        std::fs::metadata(&cap).unwrap().len()
    );
    // the recorded capture holds the thirteen stretches
    let again = dir.path().join("again.toml");
    let o = kneebench(&[
        "calibrate",
        "force",
        "--capture",
        cap.to_str().unwrap(),
        "--settle-samples",
        "1",
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("force: 13 stretches"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
}
