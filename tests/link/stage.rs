//! The motorised-stage driver against a simulated stage on a pseudo-terminal: the
//! driver opens the port through `serialport` as it would a real stage.

use std::io::{Read, Write};
use std::time::Duration;

use kneebench::sweep::stage::{PlatformDriver, Reading, SimulatedStage, StagePlatform};
use kneebench::sweep::{PlannedSetting, SweepPlan};
use serialport::{SerialPort, TTYPort};

#[test]
fn stage_driver_reports_the_scales_not_the_plan() {
    let (mut master, slave) = TTYPort::pair().unwrap();
    let path = slave.name().unwrap();
    master.set_timeout(Duration::from_millis(20)).unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    let server = std::thread::spawn(move || {
        let _keep = slave;
        let mut stage = SimulatedStage::with_scale_offset([0.1, -0.05, 0.02]);
        let mut line = Vec::new();
        let mut b = [0u8; 64];
        let mut commands = 0;
        while !stop2.load(std::sync::atomic::Ordering::SeqCst) {
            if let Ok(n) = master.read(&mut b) {
                for &c in &b[..n] {
                    if c == b'\n' {
                        let reply = stage.answer(&String::from_utf8_lossy(&line));
                        master.write_all(format!("{reply}\n").as_bytes()).unwrap();
                        line.clear();
                        commands += 1;
                    } else {
                        line.push(c);
                    }
                }
            }
        }
        commands
    });
    let port = serialport::new(&path, 115_200)
        .timeout(Duration::from_millis(50))
        .open()
        .unwrap();
    let mut driver = StagePlatform::new(port);
    driver.poll = Duration::from_millis(1);
    assert_eq!(driver.command("ID?").unwrap(), "ID kneebench-sim-stage 1.0");
    let plan = SweepPlan {
        settings: SweepPlan::grid(&kneebench::profile::Profile::reference()).settings[..3].to_vec(),
    };
    for planned in &plan.settings {
        let Reading::Values(got) = driver.set(planned).unwrap() else {
            panic!("stage skipped")
        };
        assert!(
            (got.pitch_deg - (planned.pitch_deg + 0.1)).abs() < 1e-9,
            "{got:?}"
        );
        assert!((got.yaw_deg - (planned.yaw_deg - 0.05)).abs() < 1e-9);
        assert!((got.tx_mm - (planned.tx_mm + 0.02)).abs() < 1e-9);
    }
    let e = driver.command("JUMP").unwrap();
    assert!(e.starts_with("ERR"), "{e}");
    let bad = PlannedSetting {
        pitch_deg: f64::NAN,
        yaw_deg: 0.0,
        tx_mm: 0.0,
        medial_n: None,
        lateral_n: None,
        label: None,
    };
    assert!(
        driver.set(&bad).is_err(),
        "a refused MOVE is an error, not a hang"
    );
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    assert!(server.join().unwrap() > 5);
}
