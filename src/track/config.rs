//! Every threshold of the tracker in one place, with its unit and why.
//!
//! Lengths are in pixels at 240² and scale with the image width (a 480² frame
//! sees everything twice as large and twice as blurred).

use super::edges::Kernel;

/// The tracker's tuning.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackConfig {
    /// half-angle of the usable field, degrees off the optical axis: the lens's
    /// image circle (87.5°–88° on the reference camera) less room for the edge
    /// searches, which must not reach the circle's own edge
    pub field_deg: f64,
    /// runs of at most this many rows the radio lost are read as filled from the
    /// rows either side: a harsh link loses single rows often, and every search
    /// or profile across one would be lost
    pub max_filled_rows: usize,
    /// contour samples are this far apart along every contour, px: edges a
    /// sample apart share few pixels (the search reads three along the contour)
    pub sample_spacing_px: f64,
    /// markers and ends are sampled where the surface faces the lens by at least
    /// this cosine (78° incidence): beyond it a marker is a sliver whose two
    /// edges a search cannot tell apart
    pub min_facing: f64,
    /// reads per profile step along the contour, one pixel apart
    pub kernel_reads: usize,
    /// the profile's derivative spans this many steps each side
    pub kernel_span: usize,
    /// above this image noise σ (intensity units: 4/255), the derivative spans
    /// [`Self::noisy_kernel_span`] steps instead: a wider slope halves its noise
    /// for a blurred edge, at the price of a little bias on a sharp one
    pub noisy_sigma: f64,
    /// the derivative's span on a noisy image
    pub noisy_kernel_span: usize,
    /// an edge must be this many σ of the derivative's noise strong: weaker
    /// ones are found in noise alone too often
    pub edge_sigmas: f64,
    /// and at least this strong, intensity per px, on a noise-free image
    pub min_edge_strength: f64,
    /// the residuals' robust scale never falls below this, px: an edge is not
    /// placed better than a fifth of a pixel, whatever the residuals say
    pub scale_floor_px: f64,
    /// a sample supports a fit when its edge lies this close at the end, px
    pub support_px: f64,
    /// search reaches, px, round by round, of the full fit of a tracked frame:
    /// the outline fit and the pitch sharpening before it have taken up the
    /// frame's motion the prediction misses (an 8 fps frame of a knee flexing
    /// at 30°/s moves a marker about 7 px; the prediction takes most), and the
    /// photometric refinement after it places the contours finer than a
    /// second, shorter round would (the kinetic plans' RMS errors are the same
    /// with one)
    pub track_reaches: Vec<usize>,
    /// of the outline's fit that starts a tracked frame (pitch held)
    pub track_outline_reaches: Vec<usize>,
    /// a tracked fit must keep at least this share of the last frame's supporting
    /// edges, outline and markers each: one that keeps fewer has slipped
    pub min_kept_edges: f64,
    /// of a fit from a coarse pose of the global search
    pub acquire_reaches: Vec<usize>,
    /// of the full fit after the pitch scan
    pub refine_reaches: Vec<usize>,
    /// of the refit under the bench prior ([`super::Tracker::refit`]): it starts
    /// from the frame's free pose, on its edges already, and the prior moves it
    /// by the seat's spread, hundredths of a millimetre
    pub held_reaches: Vec<usize>,
    /// Gauss-Newton steps per round
    pub steps_per_round: usize,
    /// a fit passes its own test with at least this many outline samples whose
    /// edge it puts within [`Self::support_px`] (the samples are spaced by the
    /// resolution, so the count is the same at 240² and 480²): one notch seen
    /// well is about 60
    pub min_outline_edges: usize,
    /// and this many marker samples: one marker seen face-on is about 20
    pub min_marker_edges: usize,
    /// and a robust residual scale of at most this, px
    pub max_scale_px: f64,
    /// the identity check's footprint blur σ, px
    pub identity_blur_px: f64,
    /// pixels round the footprints the identity check reads, px
    pub identity_margin_px: f64,
    /// a place is classified where all its footprint faces the lens by this cosine
    pub identity_min_facing: f64,
    /// and reads only pixels whose line of sight meets a condyle facing the lens
    /// by this cosine
    pub identity_surface_facing: f64,
    /// a labelling is clear when it beats every other by this much (χ², the sum
    /// over the places of the kinds' misfits in units of their residual
    /// variance): measured margins of the right labelling are in the hundreds
    pub identity_margin: f64,
    /// the chosen labelling may cost at most this (χ², see
    /// [`Self::identity_margin`], over a 240² footprint's pixels; larger frames
    /// are read on a lattice that gives about as many): more, and the places do not show the markers the pose puts there —
    /// the pose itself is wrong, whatever the labelling. A right pose costs up to
    /// 50 on the harsh preset, where an oblique triangle is nearly a round
    pub max_identity_cost: f64,
    /// a marker counts as seen when its darkening is this many σ
    pub marker_significance: f64,
    /// a pose needs this many markers seen (pitch rests on them)
    pub min_markers: usize,
    /// the outline search's grid: `t_x` from, to, step, mm
    pub grid_tx_mm: (f64, f64, f64),
    /// and yaw, degrees
    pub grid_yaw_deg: (f64, f64, f64),
    /// and the `t_z` of its poses, mm: between the seat (37) and a lift-off of 2
    pub grid_tz_mm: f64,
    /// the outline search's contours are sampled this far apart, px
    pub grid_spacing_px: f64,
    /// and read this far each side of a contour, px
    pub grid_offset_px: f64,
    /// grid poses refined by the outline
    pub grid_keep: usize,
    /// the pitch scan: from, to, step, degrees
    pub pitch_scan_deg: (f64, f64, f64),
    /// peaks of the pitch scan refined in full
    pub pitch_keep: usize,
    /// each peak is first sharpened by the markers' edge contrast within this
    /// many degrees, in steps of the second, degrees: the darkness scan's peaks
    /// are broad (a marker's inside stays dark over much of its width), and a
    /// fit's edge searches reach only a few pixels
    pub pitch_sharpen_deg: (f64, f64),
    /// a tracked frame's pitch is first sharpened within this many degrees of the
    /// prediction, in steps of the second
    pub track_sharpen_deg: (f64, f64),
    /// pitches a knee takes, degrees: a pose outside is refused
    pub pitch_range_deg: (f64, f64),
    /// a frame this much later than the last pose is predicted without velocity, s
    pub max_velocity_gap_s: f64,
    /// a frame this much later than the last pose is not tracked from it but
    /// found by the global search, s: a knee flexing at 30°/s turns half a pair
    /// spacing in that time, and a start further off may lie nearer a
    /// relabelled pose than the true one
    pub max_start_age_s: f64,
    /// a run of frames that do not tell the pairs apart alone adds their
    /// labelling costs over at most this many frames (half a second at 8 fps):
    /// the evidence grows with the run, and so would a bias of the footprint
    /// model common to its frames
    pub max_unclear_run: usize,
    /// the pose's reported σ are those of the fit's information times this: the
    /// samples' profiles overlap and share what the model leaves (the shading, a
    /// limb's shape), so their errors are not independent (measured on the
    /// simulated kinetic plans, `bench` and `harsh` presets, with this factor:
    /// RMS error / σ 0.8–1.05 in pitch, 0.55–1.05 in the rest)
    pub sigma_inflation: f64,
    /// and at least these, in quadrature (°, °, °, mm, mm, mm): what the contour
    /// model leaves in the pose whatever the noise (`t_z` is read off the
    /// silhouette's size and the markers' spacing, and the limbs' profile shifts
    /// with the blur; measured bias 0.03–0.04 mm)
    pub sigma_floor: [f64; 6],
    /// whether the edge fit's pose is refined on the pixels ([`super::photo`])
    pub photometric: bool,
    /// its profiles' half-width, px: the blurred step and some background
    pub photo_half_px: f64,
    /// its reads per profile step along the contour
    pub photo_reads: usize,
    /// the blur σ it starts from, px (fitted)
    pub photo_blur_px: f64,
    /// its Gauss-Newton steps. The fit converges linearly, not quadratically:
    /// the limbs' and outer ends' offsets creep on with roll (a limb's profile
    /// is no step, its misfit is no noise, and Gauss-Newton on a fit with
    /// systematic residuals converges at a rate). On the harsh kinetic plans
    /// four steps leave single frames' roll 0.1° from where six end, five
    /// change no RMS error
    pub photo_steps: usize,
}

impl Default for TrackConfig {
    fn default() -> Self {
        Self {
            field_deg: 84.0,
            max_filled_rows: 3,
            sample_spacing_px: 2.0,
            min_facing: 0.2,
            kernel_reads: 3,
            kernel_span: 1,
            noisy_sigma: 4.0 / 255.0,
            noisy_kernel_span: 2,
            edge_sigmas: 4.0,
            min_edge_strength: 0.004,
            scale_floor_px: 0.2,
            support_px: 1.0,
            track_reaches: vec![3],
            track_outline_reaches: vec![8, 4],
            min_kept_edges: 0.6,
            acquire_reaches: vec![8, 5, 3, 2],
            refine_reaches: vec![6, 4, 3, 2],
            held_reaches: vec![3, 2],
            steps_per_round: 4,
            min_outline_edges: 30,
            min_marker_edges: 16,
            max_scale_px: 0.8,
            identity_blur_px: 1.0,
            identity_margin_px: 2.0,
            identity_min_facing: 0.2,
            identity_surface_facing: 0.15,
            identity_margin: 25.0,
            max_identity_cost: 100.0,
            marker_significance: 5.0,
            min_markers: 2,
            grid_tx_mm: (-22.0, 22.0, 2.0),
            grid_yaw_deg: (-30.0, 30.0, 3.0),
            grid_tz_mm: 38.0,
            grid_spacing_px: 5.0,
            grid_offset_px: 2.0,
            grid_keep: 4,
            pitch_scan_deg: (-30.0, 150.0, 2.0),
            pitch_keep: 3,
            pitch_sharpen_deg: (8.0, 0.5),
            track_sharpen_deg: (4.0, 0.5),
            pitch_range_deg: (-20.0, 150.0),
            max_velocity_gap_s: 0.5,
            max_start_age_s: 0.5,
            max_unclear_run: 4,
            sigma_inflation: 2.0,
            sigma_floor: [0.01, 0.005, 0.005, 0.003, 0.005, 0.03],
            photometric: true,
            photo_half_px: 4.0,
            photo_reads: 3,
            photo_blur_px: 1.0,
            photo_steps: 5,
        }
    }
}

impl TrackConfig {
    pub(crate) fn kernel(&self) -> Kernel {
        Kernel {
            reads: self.kernel_reads,
            span: self.kernel_span,
        }
    }
}
