//! The receiver firmware (`receiver-protocol.md` §2): radio in, USB byte stream out.
//!
//! The sensing device sends each image row as one radio packet (so a frame has
//! `radio_expected = height` packets). A packet is lost with a probability set by the
//! RSSI ([`Radio::loss_probability`]); of the lost ones a share arrived with a bad
//! CRC (counted in STATUS `radio_crc_fail`), the rest never arrived. A lost row is
//! forwarded as zero bytes with its line-valid bit cleared. A frame that lost more
//! than half its rows is not forwarded (`frames_dropped`).
//!
//! Host commands: START_STREAM starts forwarding frames and is answered by INFO;
//! STOP_STREAM stops forwarding frames (STATUS continues); GET_INFO is answered by
//! INFO at any time. Before START_STREAM only STATUS is sent, unless the firmware is
//! the older kind that streams from power-up.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::appearance::Radio;
use crate::protocol::frame::{self, FrameHeader, PIXEL_FORMAT_RGB565};
use crate::protocol::{Info, PacketType, Status, StreamParser};

/// What the receiver says about itself.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReceiverConfig {
    /// serial number, ASCII, at most 16 bytes
    pub serial: String,
    /// firmware major, minor, patch
    pub firmware: [u8; 3],
    /// the paired sensing device
    pub device_id: u32,
    /// older firmware: frames from power-up, without START_STREAM
    pub streams_from_power_up: bool,
    /// radio carrier, kHz
    pub carrier_khz: u32,
    /// battery at power-up, %
    pub battery_pct: u8,
}

impl ReceiverConfig {
    /// The simulated receiver, current firmware (or the older kind).
    #[must_use]
    pub fn simulated(old_firmware: bool) -> Self {
        Self {
            serial: "KBRX-SIM-0001".into(),
            firmware: if old_firmware { [0, 9, 4] } else { [1, 2, 0] },
            device_id: 0x0005_1A7E,
            streams_from_power_up: old_firmware,
            carrier_khz: 416_000,
            battery_pct: 100,
        }
    }
}

/// What became of a device frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameFate {
    /// sent to the host, with this many rows lost
    Forwarded {
        /// rows lost on the radio
        lost_rows: u16,
    },
    /// too much lost to forward
    Dropped,
    /// not streaming: received but not forwarded
    NotStreaming,
}

/// The receiver's state and counters.
#[derive(Debug)]
pub struct Receiver {
    config: ReceiverConfig,
    radio: Radio,
    streaming: bool,
    rssi_walk: f64,
    rssi_sum: f64,
    rssi_count: u32,
    radio_ok: u32,
    radio_crc_fail: u32,
    frames_forwarded: u32,
    frames_dropped: u32,
    rng: ChaCha8Rng,
    host: StreamParser,
}

impl Receiver {
    /// A receiver at power-up; `seed` drives the radio.
    #[must_use]
    pub fn new(config: ReceiverConfig, radio: Radio, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(3);
        Self {
            streaming: config.streams_from_power_up,
            config,
            radio,
            rssi_walk: 0.0,
            rssi_sum: 0.0,
            rssi_count: 0,
            radio_ok: 0,
            radio_crc_fail: 0,
            frames_forwarded: 0,
            frames_dropped: 0,
            rng,
            host: StreamParser::new(),
        }
    }

    /// Whether frames are being forwarded.
    #[must_use]
    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// The INFO this receiver sends.
    #[must_use]
    pub fn info(&self) -> Info {
        Info {
            serial: self.config.serial.clone(),
            firmware: self.config.firmware,
            device_id: self.config.device_id,
        }
    }

    /// Bytes from the host (in any pieces); answers go to `out` as whole packets.
    pub fn host_bytes(&mut self, data: &[u8], out: &mut Vec<Vec<u8>>) {
        let mut commands = Vec::new();
        self.host.feed(data, |p| commands.push(p.packet_type));
        for c in commands {
            self.command(c, out);
        }
    }

    /// Acts on one host command.
    pub fn command(&mut self, command: PacketType, out: &mut Vec<Vec<u8>>) {
        match command {
            PacketType::StartStream => {
                self.streaming = true;
                out.push(self.info_packet());
            }
            PacketType::StopStream => self.streaming = false,
            PacketType::GetInfo => out.push(self.info_packet()),
            _ => {} // not a command: a receiver ignores it
        }
    }

    fn info_packet(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(36);
        self.info().encode(&mut b);
        b
    }

    /// Receives one device frame over the radio (`pixels`: `width · height · 2`
    /// bytes, force block in rows 0–3) and, if streaming, returns its FRAME packet.
    /// Lost rows are zeroed in `pixels`.
    ///
    /// # Panics
    /// If `pixels` is not `width · height · 2` bytes (a programming error).
    pub fn receive_frame(
        &mut self,
        frame_seq: u32,
        device_time_us: u64,
        width: u16,
        pixels: &mut [u8],
    ) -> (FrameFate, Option<Vec<u8>>) {
        let (w, h) = (usize::from(width), usize::from(width));
        assert_eq!(pixels.len(), w * h * 2, "frame pixel buffer");
        // RSSI: a slow random walk about the mean, pulled back towards it
        let step: f64 = self.rng.sample(StandardNormal);
        self.rssi_walk = 0.9 * self.rssi_walk + self.radio.rssi_jitter_db * step;
        let rssi = (self.radio.rssi_dbm + self.rssi_walk).clamp(-127.0, 0.0);
        self.rssi_sum += rssi;
        self.rssi_count += 1;
        let p_loss = self.radio.loss_probability(rssi);
        let mut lost = Vec::new();
        if p_loss > 0.0 {
            for r in 0..h {
                if self.rng.random::<f64>() < p_loss {
                    lost.push(r);
                    if self.rng.random::<f64>() < self.radio.crc_fail_share {
                        self.radio_crc_fail = self.radio_crc_fail.wrapping_add(1);
                    }
                }
            }
        }
        let received = h - lost.len();
        self.radio_ok = self.radio_ok.wrapping_add(received as u32);
        if !self.streaming {
            return (FrameFate::NotStreaming, None);
        }
        if lost.len() * 2 > h {
            self.frames_dropped = self.frames_dropped.wrapping_add(1);
            return (FrameFate::Dropped, None);
        }
        for &r in &lost {
            pixels[r * w * 2..(r + 1) * w * 2].fill(0);
        }
        let header = FrameHeader {
            frame_seq,
            device_time_us,
            width,
            height: width,
            pixel_format: PIXEL_FORMAT_RGB565,
            rssi_dbm: rssi.round() as i8,
            radio_expected: h as u16,
            radio_received: received as u16,
        };
        let bitmap = frame::bitmap_with_lost(h, lost.iter().copied());
        let mut out = Vec::with_capacity(frame::payload_len(w, h) + 12);
        frame::encode(&header, &bitmap, pixels, &mut out)
            .expect("a frame of a supported size fits");
        self.frames_forwarded = self.frames_forwarded.wrapping_add(1);
        (
            FrameFate::Forwarded {
                lost_rows: lost.len() as u16,
            },
            Some(out),
        )
    }

    /// The STATUS packet for the second ending at `receiver_time_us`.
    pub fn status(&mut self, receiver_time_us: u64) -> Vec<u8> {
        let rssi = if self.rssi_count > 0 {
            self.rssi_sum / f64::from(self.rssi_count)
        } else {
            self.radio.rssi_dbm
        };
        self.rssi_sum = 0.0;
        self.rssi_count = 0;
        // the receiver's own battery: 1 % per five minutes
        let used = (receiver_time_us / 300_000_000).min(u64::from(self.config.battery_pct)) as u8;
        let s = Status {
            receiver_time_us,
            rssi_dbm: rssi.round().clamp(-128.0, 127.0) as i8,
            battery_pct: self.config.battery_pct - used,
            radio_ok: self.radio_ok,
            radio_crc_fail: self.radio_crc_fail,
            frames_forwarded: self.frames_forwarded,
            frames_dropped: self.frames_dropped,
            carrier_khz: self.config.carrier_khz,
        };
        let mut b = Vec::with_capacity(44);
        s.encode(&mut b);
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::packet;
    use crate::protocol::parser::parse_all;
    use crate::sim::Preset;

    #[test]
    fn commands_are_answered_per_the_spec() {
        let mut r = Receiver::new(ReceiverConfig::simulated(false), Preset::Bench.radio(), 1);
        let mut px = vec![0u8; 240 * 240 * 2];
        assert_eq!(
            r.receive_frame(0, 0, 240, &mut px).0,
            FrameFate::NotStreaming
        );
        let mut cmds = Vec::new();
        packet::encode_command(PacketType::GetInfo, &mut cmds);
        packet::encode_command(PacketType::StartStream, &mut cmds);
        let mut out = Vec::new();
        r.host_bytes(&cmds[..5], &mut out);
        r.host_bytes(&cmds[5..], &mut out);
        assert_eq!(
            out.len(),
            2,
            "GET_INFO and START_STREAM are each answered by INFO"
        );
        assert!(r.is_streaming());
        let (fate, bytes) = r.receive_frame(1, 10, 240, &mut px);
        assert!(matches!(fate, FrameFate::Forwarded { .. }) && bytes.is_some());
        out.clear();
        packet::encode_command(PacketType::StopStream, &mut cmds);
        r.host_bytes(&cmds[cmds.len() - 12..], &mut out);
        assert!(out.is_empty() && !r.is_streaming());
        let st = r.status(1_000_000);
        let mut kinds = Vec::new();
        let stats = parse_all(&st, |p| {
            kinds.push((p.packet_type, Status::decode(p.payload).unwrap()));
        });
        assert_eq!(stats.damage_events(), 0);
        assert_eq!(kinds[0].1.frames_forwarded, 1);
        assert!(kinds[0].1.radio_ok + kinds[0].1.radio_crc_fail <= 2 * 240);
        let old = Receiver::new(ReceiverConfig::simulated(true), Preset::Bench.radio(), 1);
        assert!(old.is_streaming(), "older firmware streams from power-up");
    }
}
