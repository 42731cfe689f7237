//! Link statistics: cumulative counters and a one-second window, as one plain struct
//! the screen, `info` and the reports all read.

use std::collections::{BTreeMap, VecDeque};

use crate::protocol::{ParseStats, Status};

use super::FrameRecord;

/// One frame's contribution to the window.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FrameMark {
    device_time_us: u64,
    host_time_us: Option<u64>,
    radio_expected: u64,
    radio_received: u64,
    lost_rows: u64,
    missing_samples: u64,
    rssi_dbm: i8,
}

/// Numbers over the last second of device time.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct WindowStats {
    /// frames in the window
    pub frames: u64,
    /// frame rate from `device_time_us`, frames/s
    pub device_fps: Option<f64>,
    /// frame rate from the host clock, frames/s
    pub host_fps: Option<f64>,
    /// radio packets lost, % of expected
    pub radio_loss_pct: Option<f64>,
    /// mean per-frame RSSI, dBm
    pub rssi_dbm: Option<f64>,
    /// rows lost on the radio
    pub lost_rows: u64,
    /// force samples missing
    pub missing_samples: u64,
}

/// Cumulative link counters and the last second's numbers.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct LinkStats {
    /// the parser's counters (garbage, CRC failures, …), copied in by the reader
    pub parse: ParseStats,
    /// accepted frames
    pub frames: u64,
    /// accepted frames by `width×height`
    pub frames_by_size: BTreeMap<String, u64>,
    /// first and last `device_time_us` seen
    pub device_time_span_us: Option<(u64, u64)>,
    /// first and last host time seen
    pub host_time_span_us: Option<(u64, u64)>,
    /// radio packets expected over all frames
    pub radio_expected: u64,
    /// radio packets received over all frames
    pub radio_received: u64,
    /// rows lost over all frames
    pub lost_rows: u64,
    /// force samples missing (by `sample_seq`)
    pub missing_samples: u64,
    /// force blocks rejected
    pub force_blocks_rejected: u64,
    /// the last frame's RSSI, dBm
    pub last_rssi_dbm: Option<i8>,
    /// the last STATUS
    pub last_status: Option<Status>,
    /// STATUS packets
    pub status_packets: u64,
    /// the last second
    pub window: WindowStats,
    #[serde(skip)]
    marks: VecDeque<FrameMark>,
}

impl LinkStats {
    /// Radio packets lost over the whole run, % of expected.
    #[must_use]
    pub fn radio_loss_pct(&self) -> Option<f64> {
        (self.radio_expected > 0).then(|| {
            100.0 * (self.radio_expected - self.radio_received.min(self.radio_expected)) as f64
                / self.radio_expected as f64
        })
    }

    /// Mean frame rate over the whole run from the device clock.
    #[must_use]
    pub fn mean_device_fps(&self) -> Option<f64> {
        let (a, b) = self.device_time_span_us?;
        (b > a && self.frames > 1).then(|| (self.frames - 1) as f64 / ((b - a) as f64 * 1e-6))
    }

    pub(super) fn on_status(&mut self, s: &Status) {
        self.status_packets += 1;
        self.last_status = Some(*s);
    }

    pub(super) fn on_frame(&mut self, r: &FrameRecord) {
        let h = &r.header;
        self.frames += 1;
        *self
            .frames_by_size
            .entry(format!("{}x{}", h.width, h.height))
            .or_default() += 1;
        let t = h.device_time_us;
        self.device_time_span_us = Some(
            self.device_time_span_us
                .map_or((t, t), |(a, b)| (a.min(t), b.max(t))),
        );
        if let Some(ht) = r.host_time_us {
            self.host_time_span_us = Some(
                self.host_time_span_us
                    .map_or((ht, ht), |(a, b)| (a.min(ht), b.max(ht))),
            );
        }
        let expected = u64::from(h.radio_expected);
        let received = u64::from(h.radio_received.min(h.radio_expected));
        self.radio_expected += expected;
        self.radio_received += received;
        self.lost_rows += r.lost_rows as u64;
        self.missing_samples += r.missing_samples;
        if r.force_block_error.is_some() {
            self.force_blocks_rejected += 1;
        }
        self.last_rssi_dbm = Some(h.rssi_dbm);
        // A device clock that goes backwards (a restart) starts a new window.
        if self.marks.back().is_some_and(|m| m.device_time_us > t) {
            self.marks.clear();
        }
        self.marks.push_back(FrameMark {
            device_time_us: t,
            host_time_us: r.host_time_us,
            radio_expected: expected,
            radio_received: received,
            lost_rows: r.lost_rows as u64,
            missing_samples: r.missing_samples,
            rssi_dbm: h.rssi_dbm,
        });
        while self
            .marks
            .front()
            .is_some_and(|m| t - m.device_time_us > 1_000_000)
        {
            self.marks.pop_front();
        }
        self.window = self.compute_window();
    }

    fn compute_window(&self) -> WindowStats {
        let n = self.marks.len() as u64;
        let rate =
            |a: u64, b: u64| (b > a && n > 1).then(|| (n - 1) as f64 / ((b - a) as f64 * 1e-6));
        let first = self.marks.front();
        let last = self.marks.back();
        let device_fps = first
            .zip(last)
            .and_then(|(a, b)| rate(a.device_time_us, b.device_time_us));
        let host_fps = first
            .and_then(|a| a.host_time_us)
            .zip(last.and_then(|b| b.host_time_us))
            .and_then(|(a, b)| rate(a, b));
        let (exp, rec) = self.marks.iter().fold((0, 0), |(e, r), m| {
            (e + m.radio_expected, r + m.radio_received)
        });
        WindowStats {
            frames: n,
            device_fps,
            host_fps,
            radio_loss_pct: (exp > 0).then(|| 100.0 * (exp - rec) as f64 / exp as f64),
            rssi_dbm: (n > 0).then(|| {
                self.marks
                    .iter()
                    .map(|m| f64::from(m.rssi_dbm))
                    .sum::<f64>()
                    / n as f64
            }),
            lost_rows: self.marks.iter().map(|m| m.lost_rows).sum(),
            missing_samples: self.marks.iter().map(|m| m.missing_samples).sum(),
        }
    }
}
