//! From packets to per-frame records and link statistics: the state every view reads.
//!
//! [`Analyzer`] takes the parser's packets in stream order (from the live link or a
//! capture: one path for both) and produces a [`FrameRecord`] per accepted FRAME —
//! the row of `frames.csv`, and what the screen shows for that frame — while
//! keeping [`LinkStats`] and the [`SweepSummary`] up to date.

pub mod agreement;
mod by_setting;
pub mod kinetic;
mod link;
pub mod registration;
mod summary;

pub use by_setting::{BySetting, SettingRow};
pub use kinetic::{KineticOutcome, KineticVerdict, KineticWindow, SegmentLog, SegmentVerdict};
pub use link::{LinkStats, WindowStats};
pub use summary::{Quantity, SweepSummary};

use crate::contact::{ContactModel, FrameContact};
use crate::geometry::{Pose, rotation_from_euler};
use crate::pose::seat::RigEstimate;
use crate::profile::Profile;
use crate::protocol::{
    Annotation, ForceBlock, ForceBlockError, ForceSampleTracker, FrameHeader, FrameView, Info,
    PacketType, RawPacket, Setting, Status, packet,
};

/// What the pose stage made of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameStatus {
    /// a pose was solved
    Ok,
    /// too few control points
    NoPose,
    /// the frame is unusable (unsupported size or format, too much of it lost)
    BadFrame,
}

impl FrameStatus {
    /// The `status` column's word.
    #[must_use]
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::NoPose => "no_pose",
            Self::BadFrame => "bad_frame",
        }
    }
}

/// A solved femoral pose as the records carry it.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct PoseRecord {
    /// the control-point pairs used, ascending
    pub pairs: Vec<u8>,
    /// θ, degrees
    pub pitch_deg: f64,
    /// ψ, degrees
    pub yaw_deg: f64,
    /// φ, degrees
    pub roll_deg: f64,
    /// `t_CF`, mm
    pub t_mm: [f64; 3],
    /// trajectory point P in C, mm
    pub p_mm: [f64; 3],
    /// ±1σ of (θ, ψ, φ) in degrees and t in mm, when the solver gives them
    pub sigma: Option<[f64; 6]>,
    /// RMS reprojection error, px
    pub rms_px: Option<f64>,
    /// the identified control points the pose used: id and raw (distorted) pixel centre
    #[serde(skip)]
    pub points: Vec<(crate::profile::ControlPointId, f64, f64)>,
    /// under a setting, the frame's free pose's `φ` (degrees), `t_y`, `t_z` (mm):
    /// its measure of the rig's seat ([`crate::pose::seat`])
    pub seat: Option<[f64; 3]>,
}

impl PoseRecord {
    /// `(θ, ψ, φ, t_x, t_y, t_z)`, degrees and mm, the order of [`Self::sigma`].
    #[must_use]
    pub fn components(&self) -> [f64; 6] {
        [
            self.pitch_deg,
            self.yaw_deg,
            self.roll_deg,
            self.t_mm[0],
            self.t_mm[1],
            self.t_mm[2],
        ]
    }
}

/// The outcome of the vision and pose stages for one frame.
#[derive(Debug, Clone, PartialEq)]
pub enum PoseOutcome {
    /// solved
    Pose(PoseRecord),
    /// no pose, with why
    NoPose(String),
    /// unusable frame, with why
    BadFrame(String),
}

/// What the stage may know about a frame besides its pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SolveContext {
    /// a platform `setting` is in force (the bench rig holds φ, t_y, t_z), as opposed
    /// to kinetic motion or a moving platform
    pub under_setting: bool,
    /// the frame is of the bench platform: under a setting or moving between
    /// settings ([`GroundTruth::of_the_platform`])
    pub on_platform: bool,
    /// how many annotations came before: a stage that carries state from frame to
    /// frame restarts it when this changes, so a stretch under one annotation is
    /// processed the same whether the stream starts there (a resumed sweep) or not
    pub segment: u64,
}

/// The vision + pose stage, plugged into the analyzer. Without one every usable frame
/// is `no_pose`.
pub trait FrameSolver: Send {
    /// Solves one supported frame (240² or 480² RGB565).
    fn solve(
        &mut self,
        frame: &FrameView<'_>,
        profile: &Profile,
        context: &SolveContext,
    ) -> PoseOutcome;
}

/// The ground truth in force, from the last ANNOTATION.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum GroundTruth {
    /// no annotation yet, or one of a kind this version does not know
    #[default]
    None,
    /// a platform setting
    Setting(Setting),
    /// the platform is moving
    Moving(Option<String>),
}

impl GroundTruth {
    /// Whether it is of the bench platform (a setting, or the platform moving
    /// between settings, [`kinetic::PLATFORM_MOVING`]) rather than of kinetic
    /// motion.
    #[must_use]
    pub fn of_the_platform(&self) -> bool {
        match self {
            Self::Setting(_) => true,
            Self::Moving(label) => label.as_deref() == Some(kinetic::PLATFORM_MOVING),
            Self::None => false,
        }
    }

    /// The setting, when one is in force.
    #[must_use]
    pub fn setting(&self) -> Option<&Setting> {
        match self {
            Self::Setting(s) => Some(s),
            _ => None,
        }
    }

    /// The label to log, if any.
    #[must_use]
    pub fn label(&self) -> Option<&str> {
        match self {
            Self::Setting(s) => s.label.as_deref(),
            Self::Moving(l) => l.as_deref(),
            Self::None => None,
        }
    }
}

/// Forces of one frame, from the mean of its samples.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Forces {
    /// per channel, N
    pub channel_n: [f64; 6],
    /// sum of the medial channels, N
    pub medial_n: f64,
    /// sum of the lateral channels, N
    pub lateral_n: f64,
    /// samples averaged
    pub samples: usize,
}

impl Forces {
    /// `ΣF_medial − ΣF_lateral`.
    #[must_use]
    pub fn imbalance_n(&self) -> f64 {
        self.medial_n - self.lateral_n
    }
}

/// Everything known about one accepted FRAME: a row of `frames.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// the fixed header fields
    pub header: FrameHeader,
    /// host clock when the frame arrived, µs since the epoch (HOST_TIME or live clock)
    pub host_time_us: Option<u64>,
    /// stream offset of the packet
    pub offset: u64,
    /// status and pose
    pub outcome: PoseOutcome,
    /// forces, when the block held samples
    pub forces: Option<Forces>,
    /// why the force block was rejected, if it was
    pub force_block_error: Option<ForceBlockError>,
    /// samples found missing before this frame's
    pub missing_samples: u64,
    /// rows lost on the radio
    pub lost_rows: usize,
    /// the ground truth in force
    pub truth: GroundTruth,
    /// contact, centres of pressure and the cross-check (`contact.md`)
    pub contact: FrameContact,
}

impl FrameRecord {
    /// The status column.
    #[must_use]
    pub fn status(&self) -> FrameStatus {
        match self.outcome {
            PoseOutcome::Pose(_) => FrameStatus::Ok,
            PoseOutcome::NoPose(_) => FrameStatus::NoPose,
            PoseOutcome::BadFrame(_) => FrameStatus::BadFrame,
        }
    }

    /// The pose, when solved.
    #[must_use]
    pub fn pose(&self) -> Option<&PoseRecord> {
        match &self.outcome {
            PoseOutcome::Pose(p) => Some(p),
            _ => None,
        }
    }

    /// The pose as a [`Pose`], when solved.
    #[must_use]
    pub fn solved_pose(&self) -> Option<Pose> {
        self.pose().map(PoseRecord::pose)
    }
}

impl PoseRecord {
    /// The rotation and translation it records.
    #[must_use]
    pub fn pose(&self) -> Pose {
        Pose {
            rotation: rotation_from_euler(
                self.pitch_deg.to_radians(),
                self.yaw_deg.to_radians(),
                self.roll_deg.to_radians(),
            ),
            translation: self.t_mm.into(),
        }
    }
}

/// Something the analyzer noticed that is not a frame, for the log and the screen.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    /// an INFO packet
    Info(Info),
    /// an ANNOTATION that could not be understood, with why
    BadAnnotation(String),
    /// a HOST_TIME or STATUS payload that could not be decoded
    BadPayload(String),
}

/// What one packet produced.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// an accepted FRAME
    Frame(Box<FrameRecord>),
    /// a STATUS
    Status(Status),
    /// a new ground truth from an ANNOTATION
    Annotation(GroundTruth),
    /// anything else worth saying
    Notice(Notice),
    /// nothing to report (host commands, HOST_TIME)
    Quiet,
}

/// Turns packets into records; see the module documentation.
pub struct Analyzer {
    profile: Profile,
    contact: Option<ContactModel>,
    solver: Option<Box<dyn FrameSolver>>,
    truth: GroundTruth,
    samples: ForceSampleTracker,
    /// HOST_TIME seen just before the next packet
    pending_host_time: Option<u64>,
    /// link statistics
    pub link: LinkStats,
    /// error statistics under settings
    pub summary: SweepSummary,
    /// the rig as registered by the frames under settings so far
    pub rig: RigEstimate,
    /// the receiver's identity, once seen
    pub info: Option<Info>,
    /// ANNOTATION packets that could not be understood
    pub bad_annotations: u64,
    annotations: u64,
    by_setting: BySetting,
    finished_settings: Vec<SettingRow>,
}

impl std::fmt::Debug for Analyzer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Analyzer")
            .field("profile", &self.profile.name)
            .field("truth", &self.truth)
            .finish_non_exhaustive()
    }
}

impl Analyzer {
    /// An analyzer for one device, without a pose stage.
    #[must_use]
    pub fn new(profile: Profile) -> Self {
        Self {
            // a profile that loaded has a valid insert (checked with the profile)
            contact: ContactModel::new(&profile).ok(),
            profile,
            solver: None,
            truth: GroundTruth::None,
            samples: ForceSampleTracker::default(),
            pending_host_time: None,
            link: LinkStats::default(),
            summary: SweepSummary::default(),
            rig: RigEstimate::default(),
            info: None,
            bad_annotations: 0,
            annotations: 0,
            by_setting: BySetting::default(),
            finished_settings: Vec::new(),
        }
    }

    /// Plugs in the vision + pose stage.
    #[must_use]
    pub fn with_solver(mut self, solver: Box<dyn FrameSolver>) -> Self {
        self.solver = Some(solver);
        self
    }

    /// The device profile.
    #[must_use]
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// The device's contact model, when its profile describes a valid insert.
    #[must_use]
    pub fn contact_model(&self) -> Option<&ContactModel> {
        self.contact.as_ref()
    }

    /// The ground truth in force.
    #[must_use]
    pub fn truth(&self) -> &GroundTruth {
        &self.truth
    }

    /// ANNOTATIONs seen so far (the stream's and those inserted by the host), read or not.
    #[must_use]
    pub fn annotations(&self) -> u64 {
        self.annotations
    }

    /// Missing and received force samples so far.
    #[must_use]
    pub fn force_samples(&self) -> ForceSampleTracker {
        self.samples
    }

    /// Processes one packet. `arrival_us` is the host clock when it arrived on a live
    /// link; in a capture it comes from the HOST_TIME packet before it.
    pub fn packet(&mut self, raw: &RawPacket<'_>, arrival_us: Option<u64>) -> Event {
        let host_time = arrival_us.or(self.pending_host_time.take());
        if raw.packet_type != PacketType::HostTime {
            self.pending_host_time = None;
        }
        match raw.packet_type {
            PacketType::Frame => match FrameView::parse(raw.payload) {
                Ok(view) => Event::Frame(Box::new(self.frame(&view, raw.offset, host_time))),
                // the parser checked the length already; kept for safety
                Err(e) => Event::Notice(Notice::BadPayload(e.to_string())),
            },
            PacketType::Status => match Status::decode(raw.payload) {
                Ok(s) => {
                    self.link.on_status(&s);
                    Event::Status(s)
                }
                Err(e) => Event::Notice(Notice::BadPayload(e.to_string())),
            },
            PacketType::Info => match Info::decode(raw.payload) {
                Ok(i) => {
                    self.info = Some(i.clone());
                    Event::Notice(Notice::Info(i))
                }
                Err(e) => Event::Notice(Notice::BadPayload(e.to_string())),
            },
            PacketType::HostTime => match packet::decode_host_time(raw.payload) {
                Ok(t) => {
                    self.pending_host_time = Some(t);
                    Event::Quiet
                }
                Err(e) => Event::Notice(Notice::BadPayload(e.to_string())),
            },
            PacketType::Annotation => match self.count_annotation(raw.payload) {
                Ok(a) => {
                    self.truth = match a {
                        Annotation::Setting(s) => GroundTruth::Setting(s),
                        Annotation::Moving { label } => GroundTruth::Moving(label),
                    };
                    self.finished_settings
                        .extend(self.by_setting.on_truth(&self.truth));
                    Event::Annotation(self.truth.clone())
                }
                Err(e) => {
                    // An annotation we cannot read leaves no trustworthy ground truth:
                    // the frames after it are logged but counted under no setting.
                    self.bad_annotations += 1;
                    self.truth = GroundTruth::None;
                    self.finished_settings
                        .extend(self.by_setting.on_truth(&self.truth));
                    Event::Notice(Notice::BadAnnotation(e.to_string()))
                }
            },
            PacketType::StartStream | PacketType::StopStream | PacketType::GetInfo => Event::Quiet,
        }
    }

    fn count_annotation(
        &mut self,
        payload: &[u8],
    ) -> Result<Annotation, crate::protocol::annotation::AnnotationError> {
        self.annotations += 1;
        Annotation::decode(payload)
    }

    /// Numbers the settings from `index` on (a resumed sweep continues its numbering).
    pub fn continue_settings_from(&mut self, index: u64) {
        self.by_setting.continue_from(index);
    }

    /// Settings finished since the last call (a new annotation ended them), in order.
    pub fn drain_finished_settings(&mut self) -> Vec<SettingRow> {
        std::mem::take(&mut self.finished_settings)
    }

    /// The end of the stream: the setting in force is finished too.
    pub fn finish(&mut self) -> Vec<SettingRow> {
        self.finished_settings.extend(self.by_setting.finish());
        self.drain_finished_settings()
    }

    fn frame(
        &mut self,
        view: &FrameView<'_>,
        offset: u64,
        host_time_us: Option<u64>,
    ) -> FrameRecord {
        let header = view.header;
        let lost_rows = view.lost_rows();
        let row_bytes = view.width() * 2;
        let (forces, force_block_error, missing) =
            match ForceBlock::decode(view.force_rows(), row_bytes, |r| view.row_valid(r)) {
                Ok(block) => {
                    let missing = self.samples.observe(&block.samples);
                    (self.forces(&block), None, missing)
                }
                Err(e) => (None, Some(e), 0),
            };
        let outcome = if header.is_supported() {
            match self.solver.as_mut() {
                Some(s) => s.solve(
                    view,
                    &self.profile,
                    &SolveContext {
                        under_setting: matches!(self.truth, GroundTruth::Setting(_)),
                        on_platform: self.truth.of_the_platform(),
                        segment: self.annotations,
                    },
                ),
                None => PoseOutcome::NoPose("no pose stage in this build".into()),
            }
        } else {
            PoseOutcome::BadFrame(format!(
                "unsupported frame {}x{} pixel format {}",
                header.width, header.height, header.pixel_format
            ))
        };
        let contact = self
            .contact
            .as_ref()
            .map_or_else(FrameContact::default, |m| {
                let pose = match &outcome {
                    PoseOutcome::Pose(p) => Some(p.pose()),
                    _ => None,
                };
                // the setting's pose is the truth of the contact (contact.md, summary.csv)
                let seated = self.profile.platform.seated_height_mm;
                let truth = self.truth.setting().and_then(|s| {
                    Some(Pose::from_setting(
                        s.pitch_deg?,
                        s.yaw_deg?,
                        s.tx_mm?,
                        seated,
                    ))
                });
                m.frame(
                    pose.as_ref(),
                    forces.as_ref().map(|f| &f.channel_n),
                    truth.filter(|_| pose.is_some()).as_ref(),
                )
            });
        let record = FrameRecord {
            header,
            host_time_us,
            offset,
            outcome,
            forces,
            force_block_error,
            missing_samples: missing,
            lost_rows,
            truth: self.truth.clone(),
            contact,
        };
        self.link.on_frame(&record);
        self.summary
            .on_frame(&record, self.profile.platform.seated_height_mm);
        registration::register(
            &mut self.rig,
            &record,
            self.profile.platform.seated_height_mm,
        );
        self.by_setting
            .on_frame(&record, self.profile.platform.seated_height_mm);
        record
    }

    fn forces(&self, block: &ForceBlock) -> Option<Forces> {
        let codes = block.mean_codes()?;
        let mut channel_n = [0.0; 6];
        let (mut medial_n, mut lateral_n) = (0.0, 0.0);
        for (i, f) in channel_n.iter_mut().enumerate() {
            *f = self.profile.force_n(i, codes[i]);
            if self.profile.is_medial(i) {
                medial_n += *f;
            } else {
                lateral_n += *f;
            }
        }
        Some(Forces {
            channel_n,
            medial_n,
            lateral_n,
            samples: block.samples.len(),
        })
    }
}

#[cfg(test)]
mod tests;
