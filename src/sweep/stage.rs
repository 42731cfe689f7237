//! Test-platform drivers behind one trait: the engineer at the bench (manual entry),
//! and a motorised stage over a line-based serial protocol.
//!
//! ## The motorised stage protocol
//!
//! ASCII lines ending in `\n`, one reply line per command (the baud rate is ignored on
//! USB-serial stages). Angles in degrees, translation in millimetres, plain decimals.
//!
//! | host sends | stage answers |
//! | --- | --- |
//! | `ID?` | `ID <name> <firmware>` |
//! | `MOVE <pitch> <yaw> <tx>` | `OK MOVING` (starts the motion) or `ERR <why>` |
//! | `POS?` | `POS <pitch> <yaw> <tx> MOVING` or `POS <pitch> <yaw> <tx> SETTLED` — the values read from its scales |
//! | `STOP` | `OK STOPPED` |
//!
//! Any other line is answered `ERR unknown command "<line>"`. The driver sends `MOVE`,
//! polls `POS?` until `SETTLED`, and takes the reported values — not the planned ones —
//! as the ground truth. [`SimulatedStage`] implements the stage side, for tests and the
//! simulator.

use std::io::{BufRead, Write};
use std::time::{Duration, Instant};

use super::{Error, PlannedSetting, Result};

/// What the platform reports after a setting.
#[derive(Debug, Clone, PartialEq)]
pub enum Reading {
    /// the values read from the scales
    Values(PlannedSetting),
    /// the engineer skipped this setting
    Skip,
    /// the engineer ended the sweep
    Abort,
}

/// A test platform: moves to a setting (or has it dialled) and reads it back.
pub trait PlatformDriver {
    /// What it is.
    fn describe(&self) -> String;
    /// Brings the platform to `planned`; returns the readings to use as ground truth.
    fn set(&mut self, planned: &PlannedSetting) -> Result<Reading>;
}

/// The engineer dials the platform and types the scale readings.
pub struct ManualPlatform<R, W> {
    input: R,
    prompt: W,
}

impl<R: BufRead, W: Write> ManualPlatform<R, W> {
    /// Reads entries from `input` and prompts on `prompt` (stdin and stderr in the CLI).
    pub fn new(input: R, prompt: W) -> Self {
        Self { input, prompt }
    }
}

/// Parses an entry: empty = as planned, `skip`, `quit`, or `pitch yaw tx [medial lateral]`.
pub fn parse_entry(line: &str, planned: &PlannedSetting) -> std::result::Result<Reading, String> {
    let line = line.trim();
    match line {
        "" => return Ok(Reading::Values(planned.clone())),
        "skip" | "s" => return Ok(Reading::Skip),
        "quit" | "q" => return Ok(Reading::Abort),
        _ => {}
    }
    let nums: Vec<f64> = line
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<f64>()
                .map_err(|_| format!("{s:?} is not a number"))
        })
        .collect::<std::result::Result<_, _>>()?;
    if !(nums.len() == 3 || nums.len() == 5) || nums.iter().any(|v| !v.is_finite()) {
        return Err(format!(
            "entry {line:?}: expected pitch yaw tx [medial lateral], empty for as planned, skip or quit"
        ));
    }
    if !(-180.0..=180.0).contains(&nums[0])
        || !(-90.0..=90.0).contains(&nums[1])
        || nums[2].abs() > 100.0
    {
        return Err(format!(
            "entry {line:?}: pitch within ±180°, yaw within ±90°, tx within ±100 mm"
        ));
    }
    let mut s = PlannedSetting {
        pitch_deg: nums[0],
        yaw_deg: nums[1],
        tx_mm: nums[2],
        label: None,
        ..planned.clone()
    };
    if nums.len() == 5 {
        if nums[3] < 0.0 || nums[4] < 0.0 {
            return Err(format!("entry {line:?}: loads are not negative"));
        }
        s.medial_n = Some(nums[3]);
        s.lateral_n = Some(nums[4]);
    }
    Ok(Reading::Values(s))
}

impl<R: BufRead, W: Write> PlatformDriver for ManualPlatform<R, W> {
    fn describe(&self) -> String {
        "manual entry".into()
    }

    fn set(&mut self, planned: &PlannedSetting) -> Result<Reading> {
        let io = |e: std::io::Error| Error::Platform(e.to_string());
        loop {
            write!(
                self.prompt,
                "dial pitch {}°, yaw {}°, tx {} mm; enter the scale readings (pitch yaw tx [medial lateral]; empty = as dialled, skip, quit): ",
                planned.pitch_deg, planned.yaw_deg, planned.tx_mm
            )
            .map_err(io)?;
            self.prompt.flush().map_err(io)?;
            let mut line = String::new();
            if self.input.read_line(&mut line).map_err(io)? == 0 {
                return Ok(Reading::Abort);
            }
            match parse_entry(&line, planned) {
                Ok(r) => return Ok(r),
                Err(why) => writeln!(self.prompt, "{why}").map_err(io)?,
            }
        }
    }
}

/// A motorised stage speaking the line protocol over any byte stream.
pub struct StagePlatform<S> {
    port: S,
    line: Vec<u8>,
    /// how long a move may take to settle
    pub settle_timeout: Duration,
    /// pause between `POS?` polls
    pub poll: Duration,
}

impl<S: std::io::Read + Write> StagePlatform<S> {
    /// Drives a stage on `port` (a serial port with a read timeout).
    pub fn new(port: S) -> Self {
        Self {
            port,
            line: Vec::new(),
            settle_timeout: Duration::from_secs(60),
            poll: Duration::from_millis(50),
        }
    }

    /// Sends one command and returns the reply line.
    pub fn command(&mut self, cmd: &str) -> Result<String> {
        let io = |e: std::io::Error| Error::Platform(format!("stage: {e}"));
        self.port.write_all(cmd.as_bytes()).map_err(io)?;
        self.port.write_all(b"\n").map_err(io)?;
        self.port.flush().map_err(io)?;
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut byte = [0u8; 1];
        loop {
            if Instant::now() > deadline {
                return Err(Error::Platform(format!("stage did not answer {cmd:?}")));
            }
            match self.port.read(&mut byte) {
                Ok(1) if byte[0] == b'\n' => {
                    let l = String::from_utf8_lossy(&self.line).trim().to_owned();
                    self.line.clear();
                    if l.is_empty() {
                        continue;
                    }
                    return Ok(l);
                }
                Ok(1) => self.line.push(byte[0]),
                Ok(_) => {}
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(io(e)),
            }
        }
    }
}

fn parse_pos(reply: &str) -> Option<(f64, f64, f64, bool)> {
    let mut it = reply.split_whitespace();
    if it.next()? != "POS" {
        return None;
    }
    let p = it.next()?.parse().ok()?;
    let y = it.next()?.parse().ok()?;
    let t = it.next()?.parse().ok()?;
    let settled = match it.next()? {
        "SETTLED" => true,
        "MOVING" => false,
        _ => return None,
    };
    Some((p, y, t, settled))
}

impl<S: std::io::Read + Write> PlatformDriver for StagePlatform<S> {
    fn describe(&self) -> String {
        "motorised stage".into()
    }

    fn set(&mut self, planned: &PlannedSetting) -> Result<Reading> {
        if ![planned.pitch_deg, planned.yaw_deg, planned.tx_mm]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(Error::Platform(format!(
                "setting {:?} is not a finite position",
                planned.label()
            )));
        }
        let reply = self.command(&format!(
            "MOVE {} {} {}",
            planned.pitch_deg, planned.yaw_deg, planned.tx_mm
        ))?;
        if reply != "OK MOVING" {
            return Err(Error::Platform(format!("stage refused MOVE: {reply:?}")));
        }
        let deadline = Instant::now() + self.settle_timeout;
        loop {
            let reply = self.command("POS?")?;
            let (p, y, t, settled) = parse_pos(&reply).ok_or_else(|| {
                Error::Platform(format!(
                    "stage reply {reply:?} is not POS <pitch> <yaw> <tx> MOVING|SETTLED"
                ))
            })?;
            if settled {
                return Ok(Reading::Values(PlannedSetting {
                    pitch_deg: p,
                    yaw_deg: y,
                    tx_mm: t,
                    label: None,
                    ..planned.clone()
                }));
            }
            if Instant::now() > deadline {
                let _ = self.command("STOP");
                return Err(Error::Platform(format!(
                    "stage did not settle within {:?}",
                    self.settle_timeout
                )));
            }
            std::thread::sleep(self.poll);
        }
    }
}

/// The stage side of the protocol, as a pure state machine: a line in, a line out.
/// It moves at a fixed speed per `POS?` poll and reports scale readings with a fixed
/// reading offset, so tests can tell entered values from planned ones.
#[derive(Debug, Clone)]
pub struct SimulatedStage {
    position: [f64; 3],
    target: [f64; 3],
    /// axis travel per poll (deg, deg, mm)
    pub step: [f64; 3],
    /// what the scales add to the true position (a reading error)
    pub scale_offset: [f64; 3],
}

impl Default for SimulatedStage {
    fn default() -> Self {
        Self {
            position: [0.0; 3],
            target: [0.0; 3],
            step: [5.0, 5.0, 5.0],
            scale_offset: [0.0; 3],
        }
    }
}

impl SimulatedStage {
    /// A stage at the origin whose scales read `offset` more than the truth.
    #[must_use]
    pub fn with_scale_offset(offset: [f64; 3]) -> Self {
        Self {
            scale_offset: offset,
            ..Self::default()
        }
    }

    /// Answers one command line.
    pub fn answer(&mut self, line: &str) -> String {
        let line = line.trim();
        let mut it = line.split_whitespace();
        match it.next() {
            Some("ID?") => "ID kneebench-sim-stage 1.0".into(),
            Some("STOP") => {
                self.target = self.position;
                "OK STOPPED".into()
            }
            Some("POS?") => {
                for i in 0..3 {
                    let d = self.target[i] - self.position[i];
                    self.position[i] += d.clamp(-self.step[i], self.step[i]);
                }
                let settled = (0..3).all(|i| (self.position[i] - self.target[i]).abs() < 1e-12);
                let r: Vec<String> = (0..3)
                    .map(|i| crate::report::num(self.position[i] + self.scale_offset[i]))
                    .collect();
                format!(
                    "POS {} {} {} {}",
                    r[0],
                    r[1],
                    r[2],
                    if settled { "SETTLED" } else { "MOVING" }
                )
            }
            Some("MOVE") => {
                let v: Vec<f64> = it.filter_map(|s| s.parse().ok()).collect();
                if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
                    return format!("ERR MOVE takes pitch yaw tx, got {line:?}");
                }
                self.target = [v[0], v[1], v[2]];
                "OK MOVING".into()
            }
            _ => format!("ERR unknown command {line:?}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planned(p: f64, y: f64, t: f64) -> PlannedSetting {
        PlannedSetting::at(p, y, t)
    }

    #[test]
    fn manual_entry_validates_and_retries() {
        let input = b"30 -5\nabc 1 2\n30.2 -5 10.1 40 35\n".as_slice();
        let mut prompt = Vec::new();
        let mut m = ManualPlatform::new(input, &mut prompt);
        let r = m.set(&planned(30.0, -5.0, 10.0)).unwrap();
        let Reading::Values(v) = r else {
            panic!("{r:?}")
        };
        assert_eq!((v.pitch_deg, v.tx_mm, v.medial_n), (30.2, 10.1, Some(40.0)));
        let text = String::from_utf8(prompt).unwrap();
        assert!(text.contains("expected pitch yaw tx"), "{text}");
        assert!(text.contains("\"abc\" is not a number"), "{text}");
        assert_eq!(
            parse_entry("", &planned(1.0, 2.0, 3.0)),
            Ok(Reading::Values(planned(1.0, 2.0, 3.0)))
        );
        assert_eq!(
            parse_entry("skip", &planned(1.0, 2.0, 3.0)),
            Ok(Reading::Skip)
        );
        assert!(parse_entry("400 0 0", &planned(1.0, 2.0, 3.0)).is_err());
    }

    #[test]
    fn simulated_stage_moves_then_settles() {
        let mut s = SimulatedStage {
            scale_offset: [0.1, 0.0, -0.05],
            ..SimulatedStage::default()
        };
        assert_eq!(s.answer("MOVE 12 -5 10"), "OK MOVING");
        assert_eq!(s.answer("POS?"), "POS 5.1 -5 4.95 MOVING");
        assert_eq!(s.answer("POS?"), "POS 10.1 -5 9.95 MOVING");
        assert_eq!(s.answer("POS?"), "POS 12.1 -5 9.95 SETTLED");
        assert!(s.answer("JUMP").starts_with("ERR unknown command"));
        assert!(s.answer("MOVE 1").starts_with("ERR"));
    }
}
