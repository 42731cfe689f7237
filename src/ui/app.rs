//! The console's state: the latest snapshot, short histories, the sweep and the entry
//! form, and what the keys do. Pure: no terminal, no I/O; what must happen outside
//! comes back as [`Effect`]s for the event loop to carry out.

use std::collections::VecDeque;
use std::sync::Arc;

use ratatui::crossterm::event::{Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use crate::live::Snapshot;
use crate::profile::Profile;
use crate::protocol::{Annotation, Setting};

use super::camera::CameraView;
use super::form::Form;
use super::replay::ReplayControl;

/// Frames kept per axis in the pose history.
pub const POSE_HISTORY: usize = 64;
/// Points of P kept for the trajectory views.
pub const TRAJECTORY_POINTS: usize = 600;
/// RSSI values kept for the sparkline.
pub const RSSI_HISTORY: usize = 64;

/// Why the sweep keys do nothing while the source annotates its own stream.
pub const SOURCE_OWNS_TRUTH: &str =
    "the source annotates its own stream: its settings are the ground truth";

/// What the event loop must do for the state.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// send this annotation into the stream
    Annotate(Annotation),
    /// start recording to a new capture
    StartRecording,
    /// stop recording
    StopRecording,
    /// leave the console
    Quit,
}

/// Which overlay or input has the keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// the dashboard
    Normal,
    /// the key help
    Help,
    /// "really quit?" while recording or sweeping
    ConfirmQuit,
    /// the scale readings form
    Form,
}

/// What the lower-right panel of the compact layout shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CompactView {
    /// the test platform
    Platform,
    /// the camera frame
    Camera,
    /// the trajectory of P
    Trajectory,
    /// the contact map on the spacer
    Contact,
}

/// Where one setting of the plan stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SettingState {
    /// not yet taken
    Pending,
    /// frames captured under it
    Done,
    /// passed over
    Skipped,
}

/// The setting being captured.
#[derive(Debug, Clone, PartialEq)]
pub struct ActiveSetting {
    /// index in the plan, when it came from the plan
    pub index: Option<usize>,
    /// what was annotated
    pub setting: Setting,
    /// frames captured under it so far
    pub frames: u64,
}

/// The sweep over the profile's grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// (pitch °, yaw °, tx mm), pitch-major
    pub plan: Vec<(f64, f64, f64)>,
    /// per setting of the plan
    pub state: Vec<SettingState>,
    /// the setting to dial next
    pub next: Option<usize>,
    /// being captured now
    pub active: Option<ActiveSetting>,
    /// frames to capture per setting
    pub frames_per_setting: u64,
    /// the settings taken or skipped, in order (for redo)
    pub taken: Vec<usize>,
}

impl Sweep {
    /// A sweep over `plan`, nothing taken.
    #[must_use]
    pub fn new(plan: Vec<(f64, f64, f64)>, frames_per_setting: u64) -> Self {
        let n = plan.len();
        Self {
            plan,
            state: vec![SettingState::Pending; n],
            next: (n > 0).then_some(0),
            active: None,
            frames_per_setting: frames_per_setting.max(1),
            taken: Vec::new(),
        }
    }

    /// Settings done, skipped.
    #[must_use]
    pub fn counts(&self) -> (usize, usize) {
        let done = self
            .state
            .iter()
            .filter(|s| **s == SettingState::Done)
            .count();
        let skipped = self
            .state
            .iter()
            .filter(|s| **s == SettingState::Skipped)
            .count();
        (done, skipped)
    }

    /// Whether a sweep is under way (something taken and settings left, or capturing).
    #[must_use]
    pub fn running(&self) -> bool {
        self.active.is_some() || (!self.taken.is_empty() && self.next.is_some())
    }

    fn first_pending_from(&self, from: usize) -> Option<usize> {
        let n = self.plan.len();
        (0..n)
            .map(|k| (from + k) % n)
            .find(|&i| self.state[i] == SettingState::Pending)
    }

    fn mark(&mut self, i: usize, s: SettingState) {
        self.state[i] = s;
        self.taken.push(i);
        self.next = self.first_pending_from(i + 1);
    }
}

/// The label of a setting, e.g. `p30 y-5 t10`.
#[must_use]
pub fn setting_label(pitch: f64, yaw: f64, tx: f64) -> String {
    format!("p{pitch} y{yaw} t{tx}")
}

/// Everything the screen shows.
pub struct App {
    /// the device
    pub profile: Profile,
    /// the terminal's graphics protocol for the pictures, when it has one
    /// (kitty, sixel, iTerm2); `None` draws it in half-blocks
    pub picker: Option<ratatui_image::picker::Picker>,
    /// the latest snapshot of the live path
    pub snap: Arc<Snapshot>,
    /// how the console came to this source, e.g. "no receiver found: replaying …"
    pub source_note: Option<String>,
    /// the replay's controls, when the source is a capture
    pub replay: Option<Arc<ReplayControl>>,
    /// per axis (pitch, yaw, roll, tx, ty, tz), oldest first
    pub pose_history: [VecDeque<f64>; 6],
    /// P in C, mm, oldest first
    pub trajectory: VecDeque<[f64; 3]>,
    /// RSSI of recent frames, dBm
    pub rssi_history: VecDeque<i8>,
    /// snapshots' frames the screen never showed (it was slower than the link)
    pub frames_skipped: u64,
    /// frames under the ground truth in force now (the source's or the operator's)
    pub frames_under_truth: u64,
    /// the overlay or input in charge
    pub mode: Mode,
    /// the compact layout's switchable panel
    pub compact_view: CompactView,
    /// which picture the camera panel shows
    pub camera_view: CameraView,
    /// the sweep
    pub sweep: Sweep,
    /// the scale readings form
    pub form: Form,
    /// the last thing worth saying (an action's result, a refused input)
    pub message: Option<String>,
}

impl std::fmt::Debug for App {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("App")
            .field("mode", &self.mode)
            .field("frames", &self.snap.frames)
            .finish_non_exhaustive()
    }
}

impl App {
    /// A console for `profile` showing `snap`, with the sweep over the profile's grid.
    #[must_use]
    pub fn new(profile: Profile, snap: Arc<Snapshot>, frames_per_setting: u64) -> Self {
        let plan = profile.sweep_grid();
        let frames_under_truth = u64::from(snap.last_frame.is_some());
        Self {
            picker: None,
            profile,
            snap,
            source_note: None,
            replay: None,
            pose_history: Default::default(),
            trajectory: VecDeque::new(),
            rssi_history: VecDeque::new(),
            frames_skipped: 0,
            frames_under_truth,
            mode: Mode::Normal,
            compact_view: CompactView::Platform,
            camera_view: CameraView::default(),
            sweep: Sweep::new(plan, frames_per_setting),
            form: Form::default(),
            message: None,
        }
    }

    /// Whether a recording is being written.
    #[must_use]
    pub fn recording(&self) -> bool {
        self.snap.recording.is_some()
    }

    /// Takes a new snapshot: histories and sweep progress move on by the frames it adds.
    pub fn on_snapshot(&mut self, snap: Arc<Snapshot>) -> Vec<Effect> {
        let new_frames = snap.frames.saturating_sub(self.snap.frames);
        let new_frame = match (&snap.last_frame, &self.snap.last_frame) {
            (Some(a), Some(b)) => !Arc::ptr_eq(a, b),
            (Some(_), None) => true,
            (None, _) => false,
        };
        let mut effects = Vec::new();
        if new_frame {
            self.frames_skipped += new_frames.saturating_sub(1);
            let same_truth = match (&snap.last_frame, &self.snap.last_frame) {
                (Some(a), Some(b)) => a.truth == b.truth,
                _ => false,
            };
            self.frames_under_truth = if same_truth {
                self.frames_under_truth + new_frames.max(1)
            } else {
                // frames skipped across a change are not known to be under it: one
                1
            };
            if let Some(f) = &snap.last_frame {
                push(&mut self.rssi_history, f.header.rssi_dbm, RSSI_HISTORY);
                if let Some(p) = f.pose() {
                    for (h, x) in self.pose_history.iter_mut().zip(p.components()) {
                        push(h, x, POSE_HISTORY);
                    }
                    push(&mut self.trajectory, p.p_mm, TRAJECTORY_POINTS);
                }
                if let Some(active) = self.sweep.active.as_mut() {
                    if f.truth.setting() == Some(&active.setting) {
                        active.frames += new_frames.max(1);
                    }
                    if active.frames >= self.sweep.frames_per_setting {
                        let label = active.setting.label.clone();
                        if let Some(i) = active.index {
                            self.sweep.mark(i, SettingState::Done);
                        }
                        self.sweep.active = None;
                        self.message = Some(format!(
                            "setting {} captured: move the platform",
                            label.as_deref().unwrap_or("(unlabelled)")
                        ));
                        effects.push(Effect::Annotate(Annotation::Moving {
                            label: Some(crate::analysis::kinetic::PLATFORM_MOVING.into()),
                        }));
                    }
                }
            }
        }
        self.snap = snap;
        effects
    }

    /// Handles one terminal event.
    pub fn on_event(&mut self, event: &Event) -> Vec<Effect> {
        match event {
            Event::Key(k) if k.kind != KeyEventKind::Release => self.on_key(*k, event),
            _ => Vec::new(),
        }
    }

    fn on_key(&mut self, key: KeyEvent, event: &Event) -> Vec<Effect> {
        if key.modifiers.contains(KeyModifiers::CONTROL) && key.code == KeyCode::Char('c') {
            return vec![Effect::Quit];
        }
        match self.mode {
            Mode::Help => {
                self.mode = Mode::Normal;
                Vec::new()
            }
            Mode::ConfirmQuit => {
                if let KeyCode::Char('y' | 'Y' | 'q') = key.code {
                    return vec![Effect::Quit];
                }
                self.mode = Mode::Normal;
                self.message = Some("quit cancelled".into());
                Vec::new()
            }
            Mode::Form => self.on_form_key(key, event),
            Mode::Normal => self.on_normal_key(key),
        }
    }

    fn on_normal_key(&mut self, key: KeyEvent) -> Vec<Effect> {
        match key.code {
            KeyCode::Char('q') | KeyCode::Esc => {
                if self.recording() || self.sweep.running() {
                    self.mode = Mode::ConfirmQuit;
                    Vec::new()
                } else {
                    vec![Effect::Quit]
                }
            }
            KeyCode::Char('?' | 'h') => {
                self.mode = Mode::Help;
                Vec::new()
            }
            KeyCode::Char('r') => {
                if self.recording() {
                    vec![Effect::StopRecording]
                } else {
                    vec![Effect::StartRecording]
                }
            }
            KeyCode::Tab => {
                self.compact_view = match self.compact_view {
                    CompactView::Platform => CompactView::Camera,
                    CompactView::Camera => CompactView::Trajectory,
                    CompactView::Trajectory => CompactView::Contact,
                    CompactView::Contact => CompactView::Platform,
                };
                Vec::new()
            }
            KeyCode::Char('v') => {
                self.camera_view = self.camera_view.next();
                self.message = Some(format!("camera view: {}", self.camera_view.name().trim()));
                Vec::new()
            }
            KeyCode::Char(' ' | 'p') => {
                self.with_replay(|r| {
                    r.set_paused(!r.paused());
                    if r.paused() { "paused" } else { "playing" }.to_owned()
                });
                Vec::new()
            }
            KeyCode::Char('.') => {
                self.with_replay(|r| {
                    r.set_paused(true);
                    r.step();
                    "one frame".to_owned()
                });
                Vec::new()
            }
            KeyCode::Char('+' | '=') => {
                self.with_replay(|r| {
                    r.set_speed(r.speed() * 2.0);
                    format!("speed ×{}", r.speed())
                });
                Vec::new()
            }
            KeyCode::Char('-') => {
                self.with_replay(|r| {
                    r.set_speed(r.speed() / 2.0);
                    format!("speed ×{}", r.speed())
                });
                Vec::new()
            }
            KeyCode::Char('s' | 'a' | 'k' | 'u' | 'm') if self.snap.source_annotates => {
                self.message = Some(SOURCE_OWNS_TRUTH.into());
                Vec::new()
            }
            KeyCode::Char('s') => {
                match self.sweep.next {
                    Some(i) => {
                        let (p, y, t) = self.sweep.plan[i];
                        self.form = Form::for_setting(Some(i), p, y, t);
                        self.mode = Mode::Form;
                        self.message =
                            Some("dial the setting, type the scales' readings, Enter".into());
                    }
                    None => self.message = Some("every setting of the plan is taken".into()),
                }
                Vec::new()
            }
            KeyCode::Char('a') => {
                self.form = Form::free();
                self.mode = Mode::Form;
                Vec::new()
            }
            KeyCode::Char('k') => {
                if let Some(i) = self.sweep.active.as_ref().and_then(|a| a.index) {
                    self.sweep.active = None;
                    self.sweep.mark(i, SettingState::Skipped);
                    self.message = Some(format!("setting {} skipped", i + 1));
                    return vec![moving()];
                }
                if let Some(i) = self.sweep.next {
                    self.sweep.mark(i, SettingState::Skipped);
                    self.message = Some(format!("setting {} skipped", i + 1));
                }
                Vec::new()
            }
            KeyCode::Char('u') => {
                let effects = if self.sweep.active.take().is_some() {
                    vec![moving()]
                } else {
                    Vec::new()
                };
                if let Some(i) = self.sweep.taken.pop() {
                    self.sweep.state[i] = SettingState::Pending;
                    self.sweep.next = Some(i);
                    self.message = Some(format!("setting {} to redo", i + 1));
                }
                effects
            }
            KeyCode::Char('m') => {
                self.sweep.active = None;
                self.message = Some("annotated: platform moving".into());
                vec![moving()]
            }
            _ => Vec::new(),
        }
    }

    fn on_form_key(&mut self, key: KeyEvent, event: &Event) -> Vec<Effect> {
        match key.code {
            KeyCode::Esc => {
                self.mode = Mode::Normal;
                self.message = Some("entry cancelled".into());
                Vec::new()
            }
            KeyCode::Enter if self.snap.source_annotates => {
                self.mode = Mode::Normal;
                self.message = Some(SOURCE_OWNS_TRUTH.into());
                Vec::new()
            }
            KeyCode::Enter => match self.form.validate(&self.profile) {
                Ok(setting) => {
                    self.mode = Mode::Normal;
                    let index = self.form.plan_index;
                    self.message = Some(format!(
                        "capturing {}",
                        setting.label.as_deref().unwrap_or("setting")
                    ));
                    self.sweep.active = Some(ActiveSetting {
                        index,
                        setting: setting.clone(),
                        frames: 0,
                    });
                    vec![Effect::Annotate(Annotation::Setting(setting))]
                }
                Err(e) => {
                    self.form.error = Some(e);
                    Vec::new()
                }
            },
            _ => {
                self.form.on_event(key, event);
                Vec::new()
            }
        }
    }

    fn with_replay(&mut self, f: impl FnOnce(&ReplayControl) -> String) {
        self.message = Some(match &self.replay {
            Some(r) => format!("replay: {}", f(r)),
            None => "pause, step and speed work on a replay only".into(),
        });
    }
}

fn moving() -> Effect {
    Effect::Annotate(Annotation::Moving {
        label: Some(crate::analysis::kinetic::PLATFORM_MOVING.into()),
    })
}

fn push<T>(q: &mut VecDeque<T>, v: T, cap: usize) {
    if q.len() == cap {
        q.pop_front();
    }
    q.push_back(v);
}
