//! Per-setting statistics (`by_setting.csv`): for each stretch of frames under one
//! `setting` annotation, the count and the mean and standard deviation of each error.
//! A row is complete when the next annotation arrives (or the stream ends), so the log
//! can be appended and flushed a setting at a time.

use crate::protocol::Setting;
use crate::stats::ErrorStats;

use super::{FrameRecord, GroundTruth, Quantity};

/// One finished setting.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SettingRow {
    /// 0-based index of the setting in the stream
    pub index: u64,
    /// the setting as entered
    pub setting: Setting,
    /// frames under it
    pub frames: u64,
    /// frames without a pose
    pub no_pose: u64,
    /// per quantity, in [`Quantity::ALL`] order
    pub errors: [ErrorStats; super::summary::QUANTITIES],
}

/// Accumulates the setting in force; hands back the finished row when it changes.
#[derive(Debug, Clone, Default)]
pub struct BySetting {
    current: Option<SettingRow>,
    next_index: u64,
}

impl BySetting {
    /// Numbers the next setting `index` (a resumed sweep continues its numbering).
    pub fn continue_from(&mut self, index: u64) {
        self.next_index = index;
    }

    /// A new annotation: finishes the setting in force, if any.
    pub fn on_truth(&mut self, truth: &GroundTruth) -> Option<SettingRow> {
        let done = self.current.take();
        if let GroundTruth::Setting(s) = truth {
            self.current = Some(SettingRow {
                index: self.next_index,
                setting: s.clone(),
                frames: 0,
                no_pose: 0,
                errors: Default::default(),
            });
            self.next_index += 1;
        }
        done
    }

    /// Adds a frame taken under the setting in force.
    pub fn on_frame(&mut self, r: &FrameRecord, seated_height_mm: f64) {
        let Some(row) = self.current.as_mut() else {
            return;
        };
        row.frames += 1;
        let errs = super::summary::frame_errors(r, &row.setting, seated_height_mm);
        if r.pose().is_none() {
            row.no_pose += 1;
        }
        for (q, e) in errs {
            row.errors[q as usize].push(e);
        }
    }

    /// The end of the stream: the setting in force, finished.
    pub fn finish(&mut self) -> Option<SettingRow> {
        self.current.take()
    }
}

impl SettingRow {
    /// Mean and standard deviation of one quantity's error.
    #[must_use]
    pub fn mean_std(&self, q: Quantity) -> (Option<f64>, Option<f64>) {
        self.errors[q as usize]
            .summary()
            .map_or((None, None), |s| (Some(s.mean), s.std))
    }
}
