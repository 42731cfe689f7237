//! Deliberate damage to the USB byte stream, for test captures: garbage between
//! packets, packets with a bad CRC-32, and a capture cut short in a packet.
//!
//! This is damage on the USB side (what a flaky cable or a crashed host does), not
//! radio loss, which the receiver model reports in-band (lost rows, STATUS).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What to damage.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Damage {
    /// probability per packet of 1–64 garbage bytes before it
    pub garbage_rate: f64,
    /// probability per packet of one flipped byte (its CRC then fails)
    pub bad_crc_rate: f64,
    /// end the stream in the middle of one more packet
    pub truncate: bool,
}

impl Damage {
    /// Whether anything is damaged at all.
    #[must_use]
    pub fn any(&self) -> bool {
        self.garbage_rate > 0.0 || self.bad_crc_rate > 0.0 || self.truncate
    }
}

/// Applies a [`Damage`] to packets one at a time, deterministically by seed.
#[derive(Debug, Clone)]
pub struct Damager {
    damage: Damage,
    rng: ChaCha8Rng,
    /// garbage runs inserted
    pub garbage_runs: u64,
    /// packets corrupted
    pub corrupted: u64,
}

impl Damager {
    /// A damager with its own random stream.
    #[must_use]
    pub fn new(damage: Damage, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(11);
        Self {
            damage,
            rng,
            garbage_runs: 0,
            corrupted: 0,
        }
    }

    /// Damages one whole packet in place (may prepend garbage).
    pub fn packet(&mut self, bytes: &mut Vec<u8>) {
        if self.damage.bad_crc_rate > 0.0
            && bytes.len() > 12
            && self.rng.random::<f64>() < self.damage.bad_crc_rate
        {
            // a byte of the payload or the CRC, never the sync or header, so the parser
            // sees a whole packet with a bad CRC rather than a different length
            let at = self.rng.random_range(8..bytes.len());
            bytes[at] ^= 1 << self.rng.random_range(0..8);
            self.corrupted += 1;
        }
        if self.damage.garbage_rate > 0.0 && self.rng.random::<f64>() < self.damage.garbage_rate {
            let n = self.rng.random_range(1..=64);
            // garbage never holds the sync pair, so it is counted as garbage only
            let garbage: Vec<u8> = (0..n).map(|_| self.rng.random_range(0u8..0xA5)).collect();
            bytes.splice(0..0, garbage);
            self.garbage_runs += 1;
        }
    }

    /// The cut-off tail to end the stream with: the first part of `last_packet`.
    #[must_use]
    pub fn tail(&mut self, last_packet: &[u8]) -> Option<Vec<u8>> {
        (self.damage.truncate && last_packet.len() > 16).then(|| {
            let cut = self.rng.random_range(12..last_packet.len() - 1);
            last_packet[..cut].to_vec()
        })
    }
}
