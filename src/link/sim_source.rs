//! The built-in simulator as a link: what the console opens when no receiver is found.
//!
//! The simulated receiver runs on the wall clock (or faster, with `speed`): each read
//! advances the simulation to the present and returns the bytes it produced. The
//! simulated test platform's ANNOTATIONs are put into the stream as the capturing host
//! would insert them, so the screen, the logs and a recording see the ground truth.
//! Host commands go to the simulated receiver, which answers as the firmware does.

use std::collections::VecDeque;
use std::io;
use std::time::{Duration, Instant};

use super::{Connector, LinkSource};
use crate::profile::Profile;
use crate::sim::{Emitted, SimConfig, Simulator};

/// Opens a fresh simulated receiver.
#[derive(Debug, Clone)]
pub struct SimConnector {
    /// the device
    pub profile: Profile,
    /// what to simulate (a live receiver waits for START_STREAM: `auto_start = false`)
    pub config: SimConfig,
    /// simulated seconds per wall-clock second
    pub speed: f64,
}

impl SimConnector {
    /// The reference sweep on a live-like simulated receiver, looping, in real time.
    #[must_use]
    pub fn live(profile: Profile) -> Self {
        let config = SimConfig {
            plan: crate::sim::platform::Plan::grid(&profile),
            auto_start: false,
            repeat: true,
            ..SimConfig::default()
        };
        Self {
            profile,
            config,
            speed: 1.0,
        }
    }
}

impl Connector for SimConnector {
    fn describe(&self) -> String {
        "built-in simulator".into()
    }

    fn connect(&mut self) -> io::Result<Box<dyn LinkSource>> {
        let sim = Simulator::new(&self.profile, &self.config).map_err(io::Error::other)?;
        Ok(Box::new(SimSource {
            sim,
            started: Instant::now(),
            sim_origin_us: None,
            speed: self.speed,
            pending: VecDeque::new(),
            events: Vec::new(),
        }))
    }
}

/// A running simulated receiver.
pub struct SimSource {
    sim: Simulator,
    started: Instant,
    sim_origin_us: Option<u64>,
    speed: f64,
    pending: VecDeque<u8>,
    events: Vec<Emitted>,
}

impl SimSource {
    fn drain_events(&mut self) {
        for e in self.events.drain(..) {
            match e {
                Emitted::Receiver(bytes) => self.pending.extend(bytes),
                Emitted::Annotation(a) => {
                    let mut b = Vec::new();
                    if a.encode(&mut b).is_ok() {
                        self.pending.extend(b);
                    }
                }
                // the live path stamps its own arrival times
                Emitted::HostTime(_) => {}
            }
        }
    }
}

impl LinkSource for SimSource {
    fn describe(&self) -> String {
        "built-in simulator".into()
    }

    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let origin = *self.sim_origin_us.get_or_insert(self.sim.now_us());
        let now_us = origin + (self.started.elapsed().as_secs_f64() * 1e6 * self.speed) as u64;
        while self.pending.len() < buf.len()
            && !self.sim.finished()
            && self.sim.next_event_us() <= now_us
        {
            self.sim.step(&mut self.events);
            self.drain_events();
        }
        if self.pending.is_empty() {
            if self.sim.finished() {
                return Err(io::Error::new(
                    io::ErrorKind::UnexpectedEof,
                    "the simulation ended",
                ));
            }
            let wait_us = self.sim.next_event_us().saturating_sub(now_us) as f64 / self.speed;
            std::thread::sleep(Duration::from_micros(wait_us.clamp(0.0, 100_000.0) as u64));
            return Ok(0);
        }
        let n = buf.len().min(self.pending.len());
        for (b, v) in buf.iter_mut().zip(self.pending.drain(..n)) {
            *b = v;
        }
        Ok(n)
    }

    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.sim.host_bytes(bytes, &mut self.events);
        self.drain_events();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{PacketType, packet, parser::StreamParser};

    #[test]
    fn answers_start_stream_and_streams_frames_with_annotations() {
        let mut c = SimConnector::live(Profile::reference());
        c.speed = 50.0;
        let mut src = c.connect().unwrap();
        let mut hello = Vec::new();
        packet::encode_command(PacketType::StartStream, &mut hello);
        src.send(&hello).unwrap();
        let mut parser = StreamParser::new();
        let mut seen = std::collections::HashMap::new();
        let mut buf = vec![0u8; 65536];
        let t = Instant::now();
        while seen.get(&PacketType::Frame).copied().unwrap_or(0) < 3
            && t.elapsed() < Duration::from_secs(20)
        {
            let n = src.read(&mut buf).unwrap();
            parser.feed(&buf[..n], |p| *seen.entry(p.packet_type).or_insert(0) += 1);
        }
        assert!(seen[&PacketType::Frame] >= 3, "{seen:?}");
        assert!(
            seen.contains_key(&PacketType::Info),
            "INFO answers START_STREAM: {seen:?}"
        );
        assert!(
            seen.contains_key(&PacketType::Annotation),
            "the platform's ground truth: {seen:?}"
        );
        assert_eq!(parser.stats().bad_crc, 0);
    }
}
