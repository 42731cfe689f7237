//! Bench sweeps: the plan of platform settings, its order, and resuming it.
//!
//! A plan is the profile's grid (`reference-device.md` §5) or a plan file — CSV with
//! the columns `pitch_deg,yaw_deg,tx_mm` (and optionally `medial_n,lateral_n,label`),
//! or TOML with `[[setting]]` tables of the same keys. The grid is ordered as a
//! serpentine (pitch outermost, yaw, then translation, each inner axis reversing at
//! every step of the outer ones), so the platform only ever moves one axis by one step
//! between settings. A sweep resumes by skipping the settings `by_setting.csv`
//! already holds.

pub mod sim_platform;
pub mod stage;

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::profile::Profile;
use crate::protocol::Setting;

/// Why a plan could not be read.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file could not be read.
    #[error("plan {path:?}: {source}")]
    Io {
        /// the file
        path: PathBuf,
        /// what the OS said
        source: std::io::Error,
    },
    /// A row or table is malformed.
    #[error("plan {path:?}, {place}: {message}")]
    Parse {
        /// the file
        path: PathBuf,
        /// `row 3` or `line 4, column 2`
        place: String,
        /// what was wrong
        message: String,
    },
    /// A platform driver failed.
    #[error("platform: {0}")]
    Platform(String),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// One planned setting.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannedSetting {
    /// θ, degrees
    pub pitch_deg: f64,
    /// ψ, degrees
    pub yaw_deg: f64,
    /// mediolateral translation, mm
    pub tx_mm: f64,
    /// known medial load, N
    #[serde(default)]
    pub medial_n: Option<f64>,
    /// known lateral load, N
    #[serde(default)]
    pub lateral_n: Option<f64>,
    /// label; made from the values when absent
    #[serde(default)]
    pub label: Option<String>,
}

impl PlannedSetting {
    /// The setting `(θ, ψ, t_x)` with no known loads and the label made from them.
    #[must_use]
    pub fn at(pitch_deg: f64, yaw_deg: f64, tx_mm: f64) -> Self {
        Self {
            pitch_deg,
            yaw_deg,
            tx_mm,
            medial_n: None,
            lateral_n: None,
            label: None,
        }
    }

    /// `p30 y-5 t10`-style label, unless one was given.
    #[must_use]
    pub fn label(&self) -> String {
        self.label
            .clone()
            .unwrap_or_else(|| format!("p{} y{} t{}", self.pitch_deg, self.yaw_deg, self.tx_mm))
    }

    /// The annotation's setting for these values (as entered, not as planned).
    #[must_use]
    pub fn to_setting(&self) -> Setting {
        Setting {
            pitch_deg: Some(self.pitch_deg),
            yaw_deg: Some(self.yaw_deg),
            tx_mm: Some(self.tx_mm),
            label: Some(self.label()),
            medial_n: self.medial_n,
            lateral_n: self.lateral_n,
            channel_n: None,
        }
    }
}

/// An ordered list of settings.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SweepPlan {
    /// in the order to take them
    pub settings: Vec<PlannedSetting>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TomlPlan {
    setting: Vec<PlannedSetting>,
}

impl SweepPlan {
    /// The profile's grid in serpentine order.
    #[must_use]
    pub fn grid(profile: &Profile) -> Self {
        let pitches = profile.sweep.pitch_deg.values();
        let yaws = profile.sweep.yaw_deg.values();
        let txs = profile.sweep.tx_mm.values();
        let mut settings = Vec::with_capacity(pitches.len() * yaws.len() * txs.len());
        let mut flip_yaw = false;
        let mut flip_tx = false;
        for &p in &pitches {
            let ys: Vec<f64> = if flip_yaw {
                yaws.iter().rev().copied().collect()
            } else {
                yaws.clone()
            };
            for y in ys {
                let ts: Vec<f64> = if flip_tx {
                    txs.iter().rev().copied().collect()
                } else {
                    txs.clone()
                };
                for t in ts {
                    settings.push(PlannedSetting::at(p, y, t));
                }
                flip_tx = !flip_tx;
            }
            flip_yaw = !flip_yaw;
        }
        Self { settings }
    }

    /// Reads a CSV or TOML plan file (by extension).
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_owned(),
            source,
        })?;
        if path.extension().is_some_and(|e| e == "toml") {
            let plan: TomlPlan = toml::from_str(&text).map_err(|e| {
                let (line, col) = e.span().map_or((1, 1), |s| {
                    let before = &text[..s.start.min(text.len())];
                    (
                        before.matches('\n').count() + 1,
                        before.rsplit('\n').next().map_or(0, str::len) + 1,
                    )
                });
                Error::Parse {
                    path: path.to_owned(),
                    place: format!("line {line}, column {col}"),
                    message: e.message().trim().replace('\n', " "),
                }
            })?;
            return Ok(Self {
                settings: plan.setting,
            });
        }
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut settings = Vec::new();
        for (i, rec) in rdr.deserialize::<PlannedSetting>().enumerate() {
            let s = rec.map_err(|e| Error::Parse {
                path: path.to_owned(),
                place: format!("row {}", i + 1),
                message: e.to_string(),
            })?;
            settings.push(s);
        }
        Ok(Self { settings })
    }

    /// Total platform travel of the plan: the sum over consecutive settings of the
    /// largest axis move, in steps of (10°, 5°, 5 mm).
    #[must_use]
    pub fn travel(&self) -> f64 {
        self.settings
            .windows(2)
            .map(|w| {
                let (a, b) = (&w[0], &w[1]);
                ((a.pitch_deg - b.pitch_deg).abs() / 10.0)
                    .max((a.yaw_deg - b.yaw_deg).abs() / 5.0)
                    .max((a.tx_mm - b.tx_mm).abs() / 5.0)
            })
            .sum()
    }

    /// The settings still to take when those labelled in `done` are finished.
    #[must_use]
    pub fn remaining(&self, done: &std::collections::HashSet<String>) -> Vec<PlannedSetting> {
        self.settings
            .iter()
            .filter(|s| !done.contains(&s.label()))
            .cloned()
            .collect()
    }
}

/// The labels of the settings a `by_setting.csv` already holds (empty if it does not
/// exist), for resuming.
pub fn finished_labels(by_setting_csv: &Path) -> Result<std::collections::HashSet<String>> {
    let mut out = std::collections::HashSet::new();
    if !by_setting_csv.exists() {
        return Ok(out);
    }
    let mut rdr = csv::Reader::from_path(by_setting_csv).map_err(|e| Error::Io {
        path: by_setting_csv.to_owned(),
        source: std::io::Error::other(e),
    })?;
    for rec in rdr.records() {
        // a torn last line (a crash mid-write) is not a finished setting
        let Ok(rec) = rec else { break };
        if let Some(label) = rec.get(1) {
            out.insert(label.to_owned());
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_is_490_settings_one_step_apart() {
        let plan = SweepPlan::grid(&Profile::reference());
        assert_eq!(plan.settings.len(), 490);
        let mut seen = std::collections::HashSet::new();
        for s in &plan.settings {
            assert!(seen.insert(s.label()), "{} twice", s.label());
        }
        // every move is one step of one axis
        assert!((plan.travel() - 489.0).abs() < 1e-9, "{}", plan.travel());
        assert_eq!(plan.settings[0].label(), "p0 y-15 t-15");
        assert_eq!(plan.settings[7].label(), "p0 y-10 t15");
    }

    #[test]
    fn plan_files_and_their_errors() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("plan.csv");
        std::fs::write(
            &csv,
            "pitch_deg,yaw_deg,tx_mm,medial_n,lateral_n,label\n30,-5,10,40,35,a\n60, 0, 0,,,\n",
        )
        .unwrap();
        let p = SweepPlan::load(&csv).unwrap();
        assert_eq!(p.settings.len(), 2);
        assert_eq!(
            (p.settings[0].medial_n, p.settings[0].label()),
            (Some(40.0), "a".to_owned())
        );
        assert_eq!(p.settings[1].label(), "p60 y0 t0");
        let toml = dir.path().join("plan.toml");
        std::fs::write(
            &toml,
            "[[setting]]\npitch_deg = 10\nyaw_deg = 0\ntx_mm = 5\n",
        )
        .unwrap();
        assert_eq!(SweepPlan::load(&toml).unwrap().settings.len(), 1);
        std::fs::write(&toml, "[[setting]]\npitch_deg = 10\nyaw = 0\ntx_mm = 5\n").unwrap();
        let e = SweepPlan::load(&toml).unwrap_err().to_string();
        assert!(
            e.contains("line 3") && e.contains("unknown field `yaw`"),
            "{e}"
        );
        std::fs::write(&csv, "pitch_deg,yaw_deg,tx_mm\n30,x,10\n").unwrap();
        let e = SweepPlan::load(&csv).unwrap_err().to_string();
        assert!(e.contains("row 1"), "{e}");
    }

    #[test]
    fn resume_skips_finished_settings() {
        let plan = SweepPlan::grid(&Profile::reference());
        let done: std::collections::HashSet<String> = plan.settings[..100]
            .iter()
            .map(PlannedSetting::label)
            .collect();
        let rest = plan.remaining(&done);
        assert_eq!(rest.len(), 390);
        assert_eq!(rest[0], plan.settings[100]);
    }
}
