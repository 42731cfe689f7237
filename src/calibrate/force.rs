//! Force calibration: tare offsets and gains from known weights on each sensor.
//!
//! The data are *stretches*: runs of force samples under one known set of per-channel
//! loads (a `setting` ANNOTATION with `channel_n`, spec §5). Per channel, with
//! `F = gain · (code − offset)` (spec §4):
//!
//! - the tare offset is the mean code over the stretches with no load on any sensor;
//! - the gain is the least-squares line through the tare point,
//!   `gain = Σ F·d / Σ d²` with `d = code − offset`, over the stretches that load it;
//! - linearity is the largest deviation of a stretch's mean from that line, in N and in
//!   % of the sensors' range (every stretch counts, loaded or not, so crosstalk from a
//!   weight on another sensor shows here too);
//! - hysteresis is the largest difference between the loading and unloading stretches
//!   at the same load (a load is *loading* when it is above that channel's previous
//!   load in the sequence, *unloading* when below), in N and in % of range.
//!
//! The first samples after each annotation (the weight settling, `settle_samples`) are
//! left out.

use super::{Error, Result};
use crate::protocol::annotation::Annotation;
use crate::protocol::force::{CHANNELS, ForceBlock};
use crate::protocol::frame::{FORCE_ROWS, FrameView};
use crate::protocol::{PacketType, RawPacket};

/// Samples under one set of known loads.
#[derive(Debug, Clone, PartialEq)]
pub struct Stretch {
    /// the known load on each sensor, N
    pub loads_n: [f64; CHANNELS],
    /// its label, if the annotation had one
    pub label: Option<String>,
    /// the raw codes of its samples (after settling)
    pub codes: Vec<[i32; CHANNELS]>,
}

impl Stretch {
    /// Mean code of a channel.
    #[must_use]
    pub fn mean_code(&self, channel: usize) -> f64 {
        self.codes
            .iter()
            .map(|c| f64::from(c[channel]))
            .sum::<f64>()
            / self.codes.len().max(1) as f64
    }

    /// Whether no sensor carries a load.
    #[must_use]
    pub fn is_unloaded(&self) -> bool {
        self.loads_n.iter().all(|&f| f == 0.0)
    }
}

/// Gathers stretches from a capture's packets (or a live link's).
#[derive(Debug, Clone)]
pub struct Collector {
    settle_samples: usize,
    current: Option<Stretch>,
    skipped: usize,
    last_seq: Option<u16>,
    stretches: Vec<Stretch>,
    /// frames whose force block was rejected
    pub bad_blocks: u64,
}

impl Collector {
    /// Leaves the first `settle_samples` of each stretch out.
    #[must_use]
    pub fn new(settle_samples: usize) -> Self {
        Self {
            settle_samples,
            current: None,
            skipped: 0,
            last_seq: None,
            stretches: Vec::new(),
            bad_blocks: 0,
        }
    }

    /// Starts a stretch of known loads (`None`: loads unknown, samples ignored).
    pub fn known_loads(&mut self, loads_n: Option<[f64; CHANNELS]>, label: Option<String>) {
        if let Some(s) = self.current.take()
            && !s.codes.is_empty()
        {
            self.stretches.push(s);
        }
        self.current = loads_n.map(|loads_n| Stretch {
            loads_n,
            label,
            codes: Vec::new(),
        });
        self.skipped = 0;
    }

    /// One force sample (repeats of the last `sample_seq` are dropped).
    pub fn sample(&mut self, sample_seq: u16, codes: [i32; CHANNELS]) {
        if self.last_seq == Some(sample_seq) {
            return;
        }
        self.last_seq = Some(sample_seq);
        if let Some(s) = &mut self.current {
            if self.skipped < self.settle_samples {
                self.skipped += 1;
            } else {
                s.codes.push(codes);
            }
        }
    }

    /// One packet: a `setting` ANNOTATION with `channel_n` starts a stretch, any other
    /// annotation ends it; a FRAME's force samples go to the stretch in force.
    pub fn packet(&mut self, p: &RawPacket<'_>) {
        match p.packet_type {
            PacketType::Annotation => match Annotation::decode(p.payload) {
                Ok(Annotation::Setting(s)) => self.known_loads(s.channel_n, s.label),
                _ => self.known_loads(None, None),
            },
            PacketType::Frame => {
                let Ok(view) = FrameView::parse(p.payload) else {
                    return;
                };
                let row_bytes = view.width() * 2;
                let rows = &view.pixels[..(FORCE_ROWS * row_bytes).min(view.pixels.len())];
                match ForceBlock::decode(rows, row_bytes, |r| view.row_valid(r)) {
                    Ok(block) => {
                        for s in block.samples {
                            self.sample(s.sample_seq, s.codes);
                        }
                    }
                    Err(_) => self.bad_blocks += 1,
                }
            }
            _ => {}
        }
    }

    /// The stretches gathered, in stream order.
    #[must_use]
    pub fn finish(mut self) -> Vec<Stretch> {
        self.known_loads(None, None);
        self.stretches
    }
}

/// One channel's calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelFit {
    /// tare: the zero-load code
    pub offset: f64,
    /// N per code
    pub gain_n_per_code: f64,
    /// loaded stretches used for the gain
    pub loaded_stretches: usize,
    /// samples in the tare
    pub tare_samples: usize,
    /// σ of the tare samples, N (the sensor's noise)
    pub noise_n: f64,
    /// largest deviation of a stretch's mean from the line, N
    pub linearity_n: f64,
    /// largest loading − unloading difference at an equal load, N (`None`: no load was
    /// visited both ways)
    pub hysteresis_n: Option<f64>,
    /// the largest load applied, N
    pub max_load_n: f64,
}

/// The six channels' calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceFit {
    /// per channel
    pub channels: [ChannelFit; CHANNELS],
    /// the sensors' range, N (the 100 % of the percentages)
    pub range_n: f64,
}

impl ForceFit {
    /// Linearity of a channel, % of range.
    #[must_use]
    pub fn linearity_percent(&self, channel: usize) -> f64 {
        100.0 * self.channels[channel].linearity_n / self.range_n
    }

    /// Hysteresis of a channel, % of range.
    #[must_use]
    pub fn hysteresis_percent(&self, channel: usize) -> Option<f64> {
        self.channels[channel]
            .hysteresis_n
            .map(|h| 100.0 * h / self.range_n)
    }
}

/// Fits every channel from the stretches (see the module docs).
pub fn fit(stretches: &[Stretch], range_n: f64) -> Result<ForceFit> {
    let stretches: Vec<&Stretch> = stretches.iter().filter(|s| !s.codes.is_empty()).collect();
    for s in &stretches {
        if let Some(f) = s.loads_n.iter().find(|f| !(f.is_finite() && **f >= 0.0)) {
            return Err(Error::Force(format!(
                "known load '{f}' N is not a weight (stretch {:?})",
                s.label.as_deref().unwrap_or("")
            )));
        }
    }
    let tare: Vec<&Stretch> = stretches
        .iter()
        .copied()
        .filter(|s| s.is_unloaded())
        .collect();
    if tare.is_empty() {
        return Err(Error::Force(
            "no unloaded stretch to tare from (a setting annotation with channel_n all 0)".into(),
        ));
    }
    let mut channels = Vec::with_capacity(CHANNELS);
    for c in 0..CHANNELS {
        let tare_codes: Vec<f64> = tare
            .iter()
            .flat_map(|s| s.codes.iter().map(move |x| f64::from(x[c])))
            .collect();
        let offset = tare_codes.iter().sum::<f64>() / tare_codes.len() as f64;
        let loaded: Vec<&Stretch> = stretches
            .iter()
            .copied()
            .filter(|s| s.loads_n[c] > 0.0)
            .collect();
        if loaded.is_empty() {
            return Err(Error::Force(format!(
                "channel {c}: no stretch loads it (channel_n[{c}] > 0)"
            )));
        }
        let (mut sfd, mut sdd) = (0.0, 0.0);
        for s in &loaded {
            let d = s.mean_code(c) - offset;
            sfd += s.loads_n[c] * d;
            sdd += d * d;
        }
        if !(sdd > 0.0) {
            return Err(Error::Force(format!(
                "channel {c}: its codes do not change under load (stuck at {offset:.0})"
            )));
        }
        let gain = sfd / sdd;
        let line = |s: &Stretch| gain * (s.mean_code(c) - offset);
        let linearity_n = stretches
            .iter()
            .map(|s| (line(s) - s.loads_n[c]).abs())
            .fold(0.0, f64::max);
        // loading or unloading, by the channel's previous load in the sequence
        let mut up: Vec<(f64, f64)> = Vec::new();
        let mut down: Vec<(f64, f64)> = Vec::new();
        let mut prev: Option<f64> = None;
        for s in &stretches {
            let f = s.loads_n[c];
            match prev {
                None => up.push((f, line(s))),
                Some(p) if f > p => up.push((f, line(s))),
                Some(p) if f < p => down.push((f, line(s))),
                Some(_) => {} // the same load again: neither
            }
            prev = Some(f);
        }
        let hysteresis_n = up
            .iter()
            .flat_map(|&(f, m)| {
                down.iter()
                    .filter(move |(g, _)| (g - f).abs() < 1e-6 && f > 0.0)
                    .map(move |&(_, n)| (m - n).abs())
            })
            .reduce(f64::max);
        let mean_n =
            tare_codes.iter().map(|x| gain * (x - offset)).sum::<f64>() / tare_codes.len() as f64;
        let noise_n = (tare_codes
            .iter()
            .map(|x| (gain * (x - offset) - mean_n).powi(2))
            .sum::<f64>()
            / tare_codes.len() as f64)
            .sqrt();
        channels.push(ChannelFit {
            offset,
            gain_n_per_code: gain,
            loaded_stretches: loaded.len(),
            tare_samples: tare_codes.len(),
            noise_n,
            linearity_n,
            hysteresis_n,
            max_load_n: loaded.iter().map(|s| s.loads_n[c]).fold(0.0, f64::max),
        });
    }
    Ok(ForceFit {
        channels: channels.try_into().expect("six channels"),
        range_n,
    })
}

/// The usual commissioning sequence: unloaded, then each sensor in turn loaded with
/// `weights_n` going up and coming back down, unloaded between sensors.
#[must_use]
pub fn standard_sequence(weights_n: &[f64]) -> Vec<[f64; CHANNELS]> {
    let mut out = vec![[0.0; CHANNELS]];
    for c in 0..CHANNELS {
        let mut levels: Vec<f64> = weights_n.iter().copied().filter(|&w| w > 0.0).collect();
        levels.sort_by(f64::total_cmp);
        let down: Vec<f64> = levels.iter().rev().skip(1).copied().collect();
        for &w in levels.iter().chain(&down) {
            let mut l = [0.0; CHANNELS];
            l[c] = w;
            out.push(l);
        }
        out.push([0.0; CHANNELS]);
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::float_cmp)] // codes and loads by hand compare exactly
    use super::*;

    fn stretch(loads: [f64; 6], codes: [i32; 6], n: usize) -> Stretch {
        Stretch {
            loads_n: loads,
            label: None,
            codes: vec![codes; n],
        }
    }

    #[test]
    fn fit_by_hand_with_hysteresis() {
        // channel 0: offset 1000, 0.001 N/code; the unloading 10 N reads 0.2 N high
        let mut s = vec![stretch([0.0; 6], [1000; 6], 10)];
        let mut up = [0.0; 6];
        up[0] = 10.0;
        let mut c = [1000; 6];
        c[0] = 11_000;
        s.push(stretch(up, c, 10));
        up[0] = 20.0;
        c[0] = 21_000;
        s.push(stretch(up, c, 10));
        up[0] = 10.0;
        c[0] = 11_200;
        s.push(stretch(up, c, 10));
        for ch in 1..6 {
            let mut l = [0.0; 6];
            l[ch] = 5.0;
            let mut k = [1000; 6];
            k[ch] = 6000;
            s.push(stretch(l, k, 5));
        }
        let f = fit(&s, 45.0).unwrap();
        let c0 = f.channels[0];
        assert_eq!(c0.offset, 1000.0);
        // Σ F d / Σ d² over (10, 10000), (20, 20000), (10, 10200)
        let g =
            (10.0 * 10_000.0 + 20.0 * 20_000.0 + 10.0 * 10_200.0) / (1e8 + 4e8 + 10_200f64.powi(2));
        assert!((c0.gain_n_per_code - g).abs() < 1e-15);
        let h = c0.hysteresis_n.unwrap();
        assert!((h - 200.0 * g).abs() < 1e-9, "{h}");
        assert!(c0.linearity_n > 0.05);
        assert!((f.channels[3].gain_n_per_code - 0.001).abs() < 1e-15);
        assert!(f.channels[3].hysteresis_n.is_none());
        // no tare: refused, naming what is missing
        let e = fit(&s[1..], 45.0).unwrap_err().to_string();
        assert!(e.contains("no unloaded stretch"), "{e}");
    }

    #[test]
    fn the_standard_sequence_goes_up_and_down_per_sensor() {
        let q = standard_sequence(&[10.0, 45.0, 20.0]);
        assert_eq!(q.len(), 1 + 6 * 6);
        let ch2: Vec<f64> = q.iter().map(|l| l[2]).filter(|&f| f > 0.0).collect();
        assert_eq!(ch2, [10.0, 20.0, 45.0, 20.0, 10.0]);
    }
}
