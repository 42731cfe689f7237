//! Verification of an identification by footprint template fits (`template.rs`).
//!
//! The blob stage and the coarse identification give a pose. Here that pose is
//! refined on the template-fit centres, and then the one ambiguity the layout
//! leaves — the *pair shift*, the same image relabelled by whole pairs, an exact
//! symmetry of five pairs 30° apart at equal `x` — is decided on the image itself.
//! At the refined pose every *place* on the arc where a pair of the layout could
//! sit (the five pairs and two more beyond each end) is fitted with every marker
//! kind of the layout (triangle, round, square). A shift `k` says place `j` holds
//! pair `j + k`; its cost sums, over the places seen whole:
//! - the kind that pair must have fitting worse than the best kind there (in units
//!   of that place's residual variance): a triangle where a round marker is;
//! - a marker the shift puts there that is not found (seen broad enough to be sure);
//! - a marker found where the shift puts none (beyond the layout's ends).
//!
//! The shift with the least cost wins when every other costs more by
//! [`DetectConfig::min_margin`](super::DetectConfig); otherwise nothing is reported
//! (an ambiguous marker is left out, never given a wrong identity).

use nalgebra::{Rotation3, Vector2, Vector3};

use super::identify::Identifier;
use super::model::{Footprint, Visibility, contains, fit_pose, footprint};
use super::template::{self, FitScratch, TemplateFit};
use super::{GrayImage, IdentifiedPoint};
use crate::geometry::Pose;
use crate::profile::ControlPointId;

/// Pairs beyond each end of the layout probed for markers that must not be there.
const BEYOND: i32 = 2;

/// Cost cap of one place's shape evidence (a χ²-like difference).
const SHAPE_CAP: f64 = 30.0;

/// Largest standard error (the fit's own, px at 240²) of a reported centre when
/// the frame has enough centres without it: four or more at most this loose.
const MAX_SIGMA_PX: f64 = 0.25;

/// Largest standard error of a centre a frame may need: with fewer than four
/// centres within [`MAX_SIGMA_PX`], those up to this one are reported too.
///
/// Measured on the simulated harsh sweep at 240² (every second setting): of the
/// fits accepted at the place of a marker and refused for their σ alone, the
/// median σ was 0.37 px, the quartiles 0.29 and 0.46 px (noise σ 6/255 on a dim
/// condyle). With the one limit of 0.25 px, 106 of 245 frames had no pose; with
/// 0.5 px, 38, and no false identity (nor on the bench sweep at 240²). Reported
/// always, the looser centres raised the bench sweep's centre RMS at 240² from
/// 0.130 to 0.178 px (the 220 centres they added were 0.42 px RMS off, 1–1.7 of
/// their σ), which a frame with four sharper centres does not need.
const MAX_SIGMA_PX_NEEDED: f64 = 0.5;

/// Narrowest footprint width (px at 240²) whose surroundings are flattened before
/// its centre is taken ([`template::refit_flattened`]): a sliver leaves the
/// quadratic too little metal to tell its own edges from a bend.
const FLATTEN_WIDTH: f64 = 5.0;

/// How much the notch must favour a labelling of one condyle's markers over the
/// same markers given the other condyle, per marker, in the log ratio of
/// [`Identifier::notch_evidence`]. Measured on the simulated harsh sweep at
/// 240² (117 verifications of one condyle's markers): the mean per marker was
/// −1.44 and −1.10 for the two labellings with the sides swapped and 0.69 to
/// 1.51 (median 1.28) for the rest, and no false identity came of either.
const NOTCH_MARGIN: f64 = 0.3;

/// How many times the frame's median blur a marker's fit may have (see the
/// blur check in [`Identifier::verify`]).
const BLUR_SPREAD: f64 = 1.8;

/// The centres' error the fits' σ does not hold, px at 240², times the square
/// root of the resolution's scale (see [`Identifier::centre`]).
///
/// Measured on the simulated bench sweep, markers below 50° incidence (the fit's
/// own σ 0.01–0.02 px there): errors of 0.04–0.065 px at 240² and 0.024–0.046 px
/// at 480² (in 240² pixels), neither fixed in pixels nor in angle; the square root
/// sits between. The refined pose's RMS of (error / reported σ) for pitch, yaw
/// and t_x at 480²: 0.82, 0.64, 0.70 with the floor fixed in 240² pixels, 1.21,
/// 0.80, 1.03 fixed in 480² pixels, 1.01, 0.72, 0.88 with the square root. How
/// much the pose leans on the sharpest centres is the pose's own choice
/// ([`crate::pose::WEIGHT_FLOOR_PX_AT_240`]); at 240² the floor alone weighed
/// them before, and floors of 0, 0.03, 0.045 and 0.06 px gave a max pitch error
/// of 0.567°, 0.513°, 0.464° and 0.412° then.
const SIGMA_FLOOR_PX: f64 = 0.045;

/// Narrowest footprint width (px at 240²) whose bend gets cubic terms too.
const CUBIC_BEND_WIDTH: f64 = 9.0;

/// How far (px at 240²) a marker's projection may move between the pose its
/// footprint was drawn at and the pose the centres give before it is fitted again
/// from the new footprint ([`Identifier::recentre`]).
const RECENTRE_PX: f64 = 0.1;
/// How far (px at 240²) the refit of [`Identifier::recentre`] may move a
/// centre before the seated pose of the other centres judges the move.
const RECENTRE_AGREE_PX: f64 = 1.0;
/// How much a centre must add to its frame's χ² (over the pose of the others)
/// to be left out by [`Identifier::off_the_others`]: a five-σ centre.
const OFF_THE_OTHERS_CHI2: f64 = 25.0;
/// How far (px at 240²) from the seated pose of the others a centre must sit
/// to be left out by [`Identifier::off_the_seated`]: over the bench sweep's
/// largest centre error (1.06 px at 240², 1.56 px at 480²) and under the
/// 3.0–4.7 px of the centres it was written for.
const SEATED_OFF_PX: f64 = 2.0;
/// How far off that centre must also be, squared in units of its spread (its
/// own σ and the spread of the others' seated pose there,
/// [`Identifier::seated_z2`]): five σ. Measured on the harsh streams at 240²:
/// seed 1 frame 1043 (p30 y15 t5), a sound 3R 2.0 px off the seated pose of
/// 2L, 3L and 4L, at 24; left out without it, the frame's pitch error went from
/// 0.04° to 0.58°. The centres left out with it: 36 (seed 1 frame 259), 41
/// (seed 2 frame 70), 399 (seed 1 frame 969).
const SEATED_OFF_Z2: f64 = 25.0;
/// Largest internal-external rotation (yaw) and varus-valgus tilt (roll) of
/// an identified pose, degrees: far beyond a knee's (and the bench's ±15°), so
/// only the component turned round or on its side is refused.
const MAX_YAW_DEG: f64 = 45.0;
const MAX_ROLL_DEG: f64 = 30.0;
/// The flexion (pitch) an identified pose may have, degrees: far beyond a
/// knee's hyperextension (rarely past 10°) and its flexion with an implant
/// (about 140°), and the bench's 0–90°. Measured on the harsh stream at 240²
/// (seed 1, frame 52, p0 y−10 t15, 46 rows lost): a seated pose put 2L on the
/// one clean blob, the round 3L, at pitch −37°; the round 2L, cut by six lost
/// rows, fitted there as the triangle 1L with residuals 15× the noise variance,
/// and the verification reported 1L and 2L a pair off, margin 27.
const PITCH_RANGE_DEG: (f64, f64) = (-20.0, 150.0);

/// Two starts of a verification this close (0.5° of rotation, 0.3 mm) give the
/// same fits: measured on the simulated harsh sweep at 240², frames left without
/// points verified 10 times on average (six coarse poses, most of them shifted to
/// the same few labellings), 17 ms each.
fn same_start(a: &Pose, b: &Pose) -> bool {
    let turn = a.rotation.transpose() * b.rotation;
    let cos = ((turn.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    cos.acos() < 0.5f64.to_radians() && (a.translation - b.translation).norm() < 0.3
}

/// Two markers of one condyle, of neighbouring pairs.
fn lone_neighbours(points: &[IdentifiedPoint]) -> bool {
    match points {
        [a, b] => a.id.right == b.id.right && a.id.pair.abs_diff(b.id.pair) == 1,
        _ => false,
    }
}

/// A fit's residual per pixel.
fn mse(f: &TemplateFit) -> f64 {
    f.ssr / f.pixels as f64
}

/// Whether a knee can take `pose`.
pub(crate) fn plausible(pose: &Pose) -> bool {
    let e = pose.euler();
    e.yaw.abs() <= MAX_YAW_DEG
        && e.roll.abs() <= MAX_ROLL_DEG
        && (PITCH_RANGE_DEG.0..=PITCH_RANGE_DEG.1).contains(&e.pitch)
}

/// What verification decided.
#[derive(Debug, Clone)]
pub(crate) struct Verified {
    pub(crate) pose: Pose,
    pub(crate) points: Vec<IdentifiedPoint>,
    /// cost of the next-best pair shift minus the chosen one's
    pub(crate) margin: f64,
    /// the chosen shift's own cost: the shape evidence against it, and the
    /// markers it expects and does not find (0 when every place agrees)
    pub(crate) cost: f64,
}

/// The evidence against the kind fitted by `f` at a place where the best
/// kind's residual per pixel is `best_mse` (see [`Identifier::shift_costs`]).
///
/// Per-pixel residuals (a kind may drop a few more dark pixels than another),
/// over the best's variance. Where even the best kind leaves residuals far
/// above the noise, they are the model's misfit, alike over the window, not
/// independent errors: the difference is weighed by how much of the variance
/// is noise.
fn shape_evidence(f: &TemplateFit, best_mse: f64, noise: f64) -> f64 {
    let var = best_mse.max(noise * noise);
    let noise_share = (noise * noise / var).min(1.0);
    (mse(f) - best_mse) * f.pixels as f64 / var * noise_share
}

/// The pose of the labelling shifted by `k` pairs: the same image, the femoral
/// frame turned by `k` pairs about `X_F` (a point at α maps to α + kΔα).
fn shifted(pose: &Pose, spacing: f64, k: i32) -> Pose {
    let turn = Rotation3::from_axis_angle(&Vector3::x_axis(), spacing * f64::from(k));
    Pose {
        rotation: turn.matrix() * pose.rotation,
        translation: pose.translation,
    }
}

impl Verified {
    /// Whether it rests on two points (two markers of one condyle, the fewest
    /// a verification reports).
    pub(crate) fn two_points(&self) -> bool {
        self.points.len() < 3
    }
}

/// The fits of one place for each marker kind.
#[derive(Clone)]
struct Place {
    pair: i32,
    right: bool,
    /// the control point's projection, px
    point: Vector2<f64>,
    /// the footprint of each kind here, and the window they share
    polys: Vec<Option<Vec<Vector2<f64>>>>,
    /// the same footprints in full (what [`template::model_bias`] draws)
    outlines: Vec<Option<Vec<Vector2<f64>>>>,
    window: [f64; 4],
    /// the kind fitted in full (the coarse labelling's)
    own: Option<usize>,
    fits: Vec<Option<TemplateFit>>,
    /// narrowest width of the footprint, px
    width: f64,
}

/// A marker's measured centre.
struct Centre {
    uv: Vector2<f64>,
    /// RMS of the two axes' standard errors, px
    sigma_px: f64,
    /// `[c_uu, c_uv, c_vv]`, px²
    cov_px: [f64; 3],
    /// the fitted blur, px
    blur: f64,
    /// narrowest width of the footprint the centre was fitted with, px
    width: f64,
    /// within [`MAX_SIGMA_PX`] (the fit's own σ, before the floor)
    sharp: bool,
}

/// Keeps the elements of `v` whose flag in `keep` (one per element) is set.
fn keep_where<T>(v: &mut Vec<T>, keep: &[bool]) {
    let mut flags = keep.iter();
    v.retain(|_| flags.next().copied().unwrap_or(false));
}

/// `v` without its `i`-th element.
fn without<T: Copy>(v: &[T], i: usize) -> Vec<T> {
    v.iter()
        .enumerate()
        .filter(|&(j, _)| j != i)
        .map(|(_, x)| *x)
        .collect()
}

impl Identifier {
    /// Σ over the identified markers of how much brighter their condyle is than
    /// the notch beside it, as a log ratio: the condyle sampled in the markers'
    /// column half way to the next marker along the arc (either way), the notch
    /// at three places across it (`x` = 0 and a quarter of its width either
    /// side), the brightest of those taken. Negative when the labelling has the
    /// sides swapped.
    ///
    /// Why the brightest notch sample and a ratio: with the sides swapped, the
    /// notch the labelling predicts lies on the far part of the markers' own
    /// condyle, which the light leaves dimmer but not dark. Measured on the
    /// simulated harsh sweep at 240², p10 y−15 t−10 (one condyle lit, three of
    /// its markers found): the difference of the notch at `x` = 0 and the condyle
    /// at 15 mm gave 0.586 (full-scale intensity, summed) for the right sides
    /// and 0.580 for the swapped ones, too close to tell, so the frame had no
    /// points: the swapped notch fell on the lit condyle at 24 mm, a fifth as
    /// bright as at 9 mm. This evidence gives 5.52 and 2.93.
    fn notch_evidence(
        &self,
        image: &GrayImage,
        circle: &[bool],
        pose: &Pose,
        points: &[IdentifiedPoint],
        noise: f64,
        spacing: f64,
    ) -> f64 {
        let (inner, _) = self.condyle_x;
        let sample = |pf: Vector3<f64>| -> Option<f64> {
            let p = self.camera.project(&pose.femoral_to_spacer(&pf))?;
            let (u, v) = (p.x.round() as i64, p.y.round() as i64);
            let (w, h) = (image.width as i64, image.height as i64);
            let mut sum = 0.0;
            let mut n = 0;
            for dv in -1..=1 {
                for du in -1..=1 {
                    let (x, y) = (u + du, v + dv);
                    if x < 0 || y < 0 || x >= w || y >= h || !image.row_valid[y as usize] {
                        continue;
                    }
                    let i = y as usize * image.width + x as usize;
                    if circle[i] {
                        sum += f64::from(image.data[i]);
                        n += 1;
                    }
                }
            }
            (n >= 5).then(|| sum / f64::from(n))
        };
        let on_arc = |x: f64, alpha: f64| {
            Vector3::new(x, self.radius * alpha.sin(), -self.radius * alpha.cos())
        };
        // the ratio's floor: a notch at the noise level is as dark as any
        let floor = 2.0 * noise;
        let mut evidence = 0.0;
        for q in points {
            let Some(m) = self.models.iter().find(|m| m.id == q.id) else {
                continue;
            };
            let x = m.position_f.x;
            let condyle = [-0.5, 0.5]
                .into_iter()
                .filter_map(|da| sample(on_arc(x, m.alpha + da * spacing)))
                .reduce(f64::max);
            let notch = [-0.5 * inner, 0.0, 0.5 * inner]
                .into_iter()
                .filter_map(|xn| sample(on_arc(xn, m.alpha)))
                .reduce(f64::max);
            if let (Some(n), Some(c)) = (notch, condyle) {
                evidence += ((c.max(0.0) + floor) / (n.max(0.0) + floor)).ln();
            }
        }
        evidence
    }

    /// The points' positions in F, their centres and weights `1/σ²`, for a
    /// pose fit (a point the models do not know has no position).
    fn fit_inputs(
        &self,
        points: &[IdentifiedPoint],
    ) -> (Vec<Vector3<f64>>, Vec<Vector2<f64>>, Vec<f64>) {
        let pts = points
            .iter()
            .filter_map(|p| self.position_f(p.id))
            .collect();
        let obs = points.iter().map(|p| p.uv).collect();
        let w = points
            .iter()
            .map(|p| {
                let s = self.weighed_sigma(p);
                1.0 / (s * s)
            })
            .collect();
        (pts, obs, w)
    }

    /// The σ a centre is weighed by in the identification's pose fits: its own
    /// with the refinement's sliver weight in quadrature (see
    /// [`crate::pose::SLIVER_WEIGHT`]). Weighed by its own σ alone, a sliver
    /// fitted far off pulls the pose its way and the sharpest centre, not the
    /// sliver, is left out: at p20 y10 t15 (bench 480², a noise draw of the
    /// diagnosis) 4L at 76° fitted 2.6 px (at 240²) off with σ 0.22 px bent the
    /// pose until the face-on 3L (σ 0.034 px) was the worst in units of its σ;
    /// it went, 2L stayed 0.49 px off and yaw was 0.30° off. Weighed so, 4L goes
    /// and the yaw is within 0.01°.
    fn weighed_sigma(&self, p: &IdentifiedPoint) -> f64 {
        p.sigma_px.hypot(crate::pose::sliver_sigma_px(
            crate::pose::SLIVER_WEIGHT,
            p.footprint_width_px,
            self.scale,
        ))
    }

    fn position_f(&self, id: ControlPointId) -> Option<Vector3<f64>> {
        self.models
            .iter()
            .find(|m| m.id == id)
            .map(|m| m.position_f)
    }

    /// Whether a footprint can be measured: facing, whole in valid image, not a hair.
    fn usable(&self, fp: &Footprint, valid: &dyn Fn(f64, f64) -> bool) -> bool {
        let pad = 2.0 * self.scale;
        fp.facing
            && fp.minor_width() >= 1.0 * self.scale
            && fp.outline.iter().all(|q| {
                let d = q - fp.centroid;
                let n = d.norm().max(1e-9);
                let o = q + d / n * pad;
                valid(q.x, q.y) && valid(o.x, o.y)
            })
    }

    fn accepted(&self, f: &TemplateFit) -> bool {
        self.accepted_within(f, 2.0)
    }

    /// A fit that found a marker within `reach` px (at 240²) of its prediction.
    fn accepted_within(&self, f: &TemplateFit, reach: f64) -> bool {
        f.snr >= 8.0
            && f.relative >= 0.08
            && f.shift.norm() <= reach * self.scale
            && f.darkening > 0.0
    }

    #[allow(clippy::too_many_arguments)] // the frame's inputs, the pose and the rounds
    /// Refines `start` on the template-fit centres of its own labelling: returns
    /// the pose and the accepted `(model, centre, σ)`.
    fn template_rounds(
        &self,
        image: &GrayImage,
        circle: &[bool],
        valid: &dyn Fn(f64, f64) -> bool,
        noise: f64,
        start: &Pose,
        rounds: usize,
        scratch: &mut FitScratch,
    ) -> (Pose, Vec<(usize, Vector2<f64>, f64)>) {
        let mut pose = *start;
        let mut found = Vec::new();
        for round in 0..rounds {
            let vis = Visibility::new(&pose, self.radius);
            found.clear();
            for (m, model) in self.models.iter().enumerate() {
                let Some(fp) = footprint(&self.camera, &pose, &vis, model) else {
                    continue;
                };
                if !self.usable(&fp, valid) {
                    continue;
                }
                let poly = template::decimate(&fp.outline, 16);
                let Some(f) = template::fit(
                    image,
                    circle,
                    &poly,
                    template::bbox(&poly),
                    if round == 0 { 5.0 } else { 2.5 },
                    self.scale,
                    noise,
                    6,
                    None,
                    scratch,
                ) else {
                    continue;
                };
                if self.accepted_within(&f, if round == 0 { 5.0 } else { 2.0 }) {
                    found.push((m, fp.point + f.shift, f.sigma_px.max(0.01 * self.scale)));
                }
            }
            // six parameters need four points (three leave the fit too loose to
            // predict the other markers' places)
            if found.len() < 4 {
                break;
            }
            let pts: Vec<_> = found
                .iter()
                .map(|&(m, _, _)| self.models[m].position_f)
                .collect();
            let obs: Vec<_> = found.iter().map(|&(_, c, _)| c).collect();
            let w: Vec<_> = found.iter().map(|&(_, _, s)| 1.0 / (s * s)).collect();
            match fit_pose(&self.camera, &pose, &pts, &obs, &w, 10) {
                Some((p, _)) => pose = p,
                None => break,
            }
        }
        (pose, found)
    }

    /// The cost of each pair shift over the places (see the module doc): a fit
    /// counts as finding a marker when it lies within `found_reach` px (at
    /// 240²) of its prediction. Returns `(shift, cost, markers labelled)`.
    ///
    /// A kind's evidence at a place is its residual's excess over the best kind's,
    /// in units of the best kind's residual variance, times the noise's share of
    /// that variance: where the best kind fits badly, the residuals are the
    /// model's misfit, alike over the window. Measured on the simulated bench
    /// sweep at 480²: at p10 y10 t−15 (a lost row at 209) the round 3L at 61°
    /// fitted all three kinds with residuals 5× the noise variance and within
    /// 1.4 % of each other; over its 2000 pixels unweighed that counted 29.9
    /// against the right labelling, the margin fell to 14 (under 16) and the
    /// frame had no points (the only one of noise draw 0 once the blob stage
    /// handled lost rows); weighed, the margin is 36. Over four noise draws of
    /// that sweep, frames without points: 5, 2, 6 and 9 before this session's
    /// detection work, 0, 0, 1 and 0 with it, no false identity; bench and harsh
    /// 240² unchanged, harsh 480² (every second setting) 843 → 841 points.
    fn shift_costs(
        &self,
        places: &[Place],
        shifts: &[i32],
        kind_of: &dyn Fn(i32, bool) -> Option<usize>,
        noise: f64,
        found_reach: f64,
    ) -> Vec<(i32, f64, usize)> {
        // something dark of a marker's size is there; the kinds are compared
        // on their residuals (a fit pinned at the edge of its reach has latched
        // onto something else: no evidence of a kind)
        let found = |f: &TemplateFit| self.accepted_within(f, found_reach);
        // what a place says whatever the shift: the best found kind's residual,
        // how surely something is there (a find barely above the noise, a dim
        // condyle's sliver or a shading edge, is little evidence), how much its
        // shape says (a sliver's outline is not the flat polygon the model
        // draws: nothing under 3 px, all from 7 px) and what a marker that must
        // be here and is not seen costs (sure only when it would be seen broad)
        let evidence: Vec<(f64, f64, f64, f64)> = places
            .iter()
            .map(|pl| {
                let best_mse = pl
                    .fits
                    .iter()
                    .flatten()
                    .filter(|f| found(f))
                    .map(mse)
                    .fold(f64::INFINITY, f64::min);
                let clear = pl
                    .fits
                    .iter()
                    .flatten()
                    .filter(|f| found(f))
                    .map(|f| ((f.snr - 8.0) / 20.0).clamp(0.0, 1.0))
                    .fold(0.0, f64::max);
                let width = pl.width / self.scale;
                let w = ((width - 3.0) / 4.0).clamp(0.0, 1.0);
                let unseen = self.cfg.missing_cost * ((width - 3.0) / 5.0).clamp(0.0, 1.0);
                (best_mse, clear, w, unseen)
            })
            .collect();
        let mut costs: Vec<(i32, f64, usize)> = Vec::new();
        for &k in shifts {
            let mut cost = 0.0;
            let mut labelled = 0;
            for (pl, &(best_mse, clear, w, unseen)) in places.iter().zip(&evidence) {
                let any_found = best_mse.is_finite();
                // A kind that could not be measured here (its fit refused for
                // lost rows or the image circle, or diverged) is no evidence
                // against that kind, and a place where no kind was measured says
                // nothing. Before, the first counted as "another kind found here"
                // and the second as "a marker missing". Measured on the harsh
                // stream at 240² (`captures/harsh-cut-markers-240.kcap.zst`):
                // with the template fit's lost-row rules as they were, this alone
                // left frames 1794, 2606 and 3025 without points where they had
                // been given the pairs one off.
                if !pl.fits.iter().any(Option::is_some) {
                    continue;
                }
                if let Some(kind) = kind_of(pl.pair + k, pl.right) {
                    match pl.fits[kind] {
                        Some(f) if found(&f) => {
                            if self.accepted(&f) {
                                labelled += 1;
                            }
                            cost += shape_evidence(&f, best_mse, noise).clamp(0.0, SHAPE_CAP) * w;
                        }
                        // measured, and latched onto something else or
                        // nothing, where another kind fits: not this kind, as
                        // surely as the other find is clear, and never less
                        // than the marker unseen. Charged the full cap for a
                        // find barely above the noise, a dim condyle's slivers
                        // outweighed the clearest shape: at harsh p10 y−5 t10
                        // (240²) a triangle and a square at SNR 9–10 where the
                        // round 2R must be cost the right labelling as much as
                        // the pair-off one's triangle for the round 2L at SNR
                        // 114 (45.8 against 46.4), and the frame had no points.
                        Some(_) if any_found => {
                            cost += unseen + (SHAPE_CAP * w - unseen).max(0.0) * clear;
                        }
                        // not measured: no evidence of the kind
                        None if any_found => {}
                        _ => cost += unseen,
                    }
                } else if any_found {
                    // a marker where the layout has none: the clearer and
                    // broader it is, the surer
                    cost += self.cfg.missing_cost + SHAPE_CAP * w * clear;
                }
            }
            costs.push((k, cost, labelled));
        }
        costs
    }

    /// Whether shift `k` is still the best, by the margin, when the places it
    /// labelled whose centres are not among `points` are left out of the
    /// costs: two points then stand on their own evidence and not on a kind
    /// read where the labelling later found no sound centre.
    fn clear_without_left_out(
        &self,
        places: &[Place],
        shifts: &[i32],
        kind_of: &dyn Fn(i32, bool) -> Option<usize>,
        noise: f64,
        k: i32,
        points: &[IdentifiedPoint],
    ) -> bool {
        let kept: Vec<Place> = places
            .iter()
            .filter(|pl| {
                let labelled_here = kind_of(pl.pair + k, pl.right)
                    .and_then(|kind| pl.fits[kind])
                    .is_some_and(|f| self.accepted(&f));
                let reported = points
                    .iter()
                    .any(|q| i32::from(q.id.pair) == pl.pair + k && q.id.right == pl.right);
                !labelled_here || reported
            })
            .cloned()
            .collect();
        let mut costs = self.shift_costs(&kept, shifts, kind_of, noise, 2.25);
        costs.sort_by(|a, b| a.1.total_cmp(&b.1));
        costs.first().is_some_and(|c| c.0 == k)
            && costs
                .get(1)
                .is_none_or(|c| c.1 - costs[0].1 >= self.cfg.min_margin)
    }

    /// Whether at a broad place the chosen kind (under shift `k`, its fit within
    /// reach) is beaten by another kind's fit pinned at its reach, by the test
    /// `beats(pinned, chosen)`.
    fn pinned_beats(
        &self,
        places: &[Place],
        k: i32,
        kind_of: &dyn Fn(i32, bool) -> Option<usize>,
        beats: impl Fn(&TemplateFit, &TemplateFit) -> bool,
    ) -> bool {
        places.iter().any(|pl| {
            if pl.width < 7.0 * self.scale {
                return false;
            }
            let Some(kind) = kind_of(pl.pair + k, pl.right) else {
                return false;
            };
            let Some(chosen) = pl.fits[kind].filter(|f| self.accepted_within(f, 2.25)) else {
                return false;
            };
            pl.fits.iter().flatten().any(|f| {
                !self.accepted_within(f, 2.25)
                    && self.accepted_within(f, f64::INFINITY)
                    && beats(f, &chosen)
            })
        })
    }

    /// Whether a broad place's chosen kind (under shift `k`) is beaten by far by
    /// another kind's fit pinned at its reach.
    fn contradicted(
        &self,
        places: &[Place],
        k: i32,
        kind_of: &dyn Fn(i32, bool) -> Option<usize>,
    ) -> bool {
        self.pinned_beats(places, k, kind_of, |f, chosen| {
            f.snr >= 20.0 && mse(f) < 0.5 * mse(chosen)
        })
    }

    /// Whether a broad place's chosen kind (under shift `k`) fits worse than
    /// another kind's fit pinned at its reach, by more than the margin in the
    /// shape evidence of [`Identifier::shift_costs`].
    fn outfitted(
        &self,
        places: &[Place],
        k: i32,
        kind_of: &dyn Fn(i32, bool) -> Option<usize>,
        noise: f64,
    ) -> bool {
        self.pinned_beats(places, k, kind_of, |f, chosen| {
            shape_evidence(chosen, mse(f), noise) >= self.cfg.min_margin
        })
    }

    /// Decides the pair shift of the coarse pose on the image and gives the
    /// identified points with their template-fit centres.
    ///
    /// A coarse pose labelled a pair or more off is refined on the wrong labels,
    /// which bends it: at the shifted pose the places are then predicted off by
    /// more than a fit's reach and their evidence is lost. So when the shift is
    /// not zero the whole verification runs again from the shifted pose, whose
    /// labels are now the right ones; a decision is kept only when it confirms
    /// itself (shift zero from its own pose), else nothing is reported (also
    /// when the chain of shifts comes back to a labelling it left).
    ///
    /// `tried` holds the poses verified from before, in this frame: a chain that
    /// reaches one of them again (another coarse pose verified to the same
    /// labelling) would only repeat its fits, and stops.
    #[allow(clippy::too_many_arguments)] // the frame, its masks, and the work done
    pub(crate) fn verify(
        &self,
        image: &GrayImage,
        circle: &[bool],
        valid: &dyn Fn(f64, f64) -> bool,
        noise: f64,
        coarse: &Pose,
        scratch: &mut FitScratch,
        tried: &mut Vec<Pose>,
    ) -> Option<Verified> {
        let mut start = *coarse;
        // the labellings visited, as shifts from the coarse one: a chain that
        // comes back to one (A says B, B says A) cannot decide
        let mut visited = vec![0];
        for _ in 0..3 {
            if tried.iter().any(|t| same_start(t, &start)) {
                return None;
            }
            tried.push(start);
            let mut decided = None;
            let result =
                self.verify_inner(image, circle, valid, noise, &start, scratch, &mut decided);
            match decided {
                Some((_, 0)) => return result,
                Some((shifted, k)) => {
                    let total = visited.last().copied().unwrap_or(0) + k;
                    if visited.contains(&total) {
                        return None;
                    }
                    visited.push(total);
                    start = shifted;
                }
                None => return None,
            }
        }
        None
    }

    /// Clears in `mask`, over the fit region of `window` (as the template fit
    /// gathers it), the pixels outside the footprint `poly` that lie within
    /// `reach` px of where the condyles' surface ends in the image: the
    /// silhouette, beyond which the shell is, and the condyles' sides, beyond
    /// which the notch is, both darker than a marker (`reference-device.md` §3).
    /// Blurred, they reach into the metal round a marker near them, and an edge
    /// fit that sees them there moves the marker towards them. Measured on the
    /// simulator: markers past 70° incidence, next to the silhouette, were put
    /// 0.2–0.3 px (at 240²) towards it with 0.6 px of defocus. Returns the
    /// pixels cleared (to restore).
    fn mask_surface_edges(
        &self,
        pose: &Pose,
        window: [f64; 4],
        reach: f64,
        poly: &[Vector2<f64>],
        mask: &mut [bool],
    ) -> Vec<usize> {
        let (w, h) = (self.camera.width as i64, self.camera.height as i64);
        let pad = 3.0 * self.scale;
        let r = reach.ceil() as i64;
        let (u0, v0) = (
            (window[0] - pad).floor() as i64,
            (window[1] - pad).floor() as i64,
        );
        let (u1, v1) = (
            (window[2] + pad).ceil() as i64,
            (window[3] + pad).ceil() as i64,
        );
        let (eu0, ev0) = (u0 - r, v0 - r);
        let (ew, eh) = (
            (u1 - u0 + 1 + 2 * r) as usize,
            (v1 - v0 + 1 + 2 * r) as usize,
        );
        let origin = pose.spacer_to_femoral(&Vector3::zeros());
        let (inner, outer) = self.condyle_x;
        let radius = self.radius;
        // whether the line of sight through a pixel meets a condyle's front
        let on_surface = |u: i64, v: i64| -> bool {
            if u < 0 || v < 0 || u >= w || v >= h {
                return false;
            }
            let ray = self.rays[(v * w + u) as usize];
            let d_c = Vector3::new(f64::from(ray[0]), f64::from(ray[1]), f64::from(ray[2]));
            if d_c.z <= 0.0 {
                return false;
            }
            let d = pose.rotation * d_c;
            let a = d.y * d.y + d.z * d.z;
            let b = 2.0 * (origin.y * d.y + origin.z * d.z);
            let c = origin.y * origin.y + origin.z * origin.z - radius * radius;
            let disc = b * b - 4.0 * a * c;
            if a <= 0.0 || disc < 0.0 {
                return false;
            }
            let lambda = (-b - disc.sqrt()) / (2.0 * a);
            if lambda <= 0.0 {
                return false;
            }
            let x = (origin.x + lambda * d.x).abs();
            (inner..=outer).contains(&x)
        };
        let mut on = vec![false; ew * eh];
        for j in 0..eh {
            for i in 0..ew {
                on[j * ew + i] = on_surface(eu0 + i as i64, ev0 + j as i64);
            }
        }
        let mut crossings = Vec::with_capacity(8);
        let mut cleared = Vec::new();
        let r2 = reach * reach;
        for v in v0.max(0)..=v1.min(h - 1) {
            for u in u0.max(0)..=u1.min(w - 1) {
                let k = (v * w + u) as usize;
                if !mask[k] || contains(poly, Vector2::new(u as f64, v as f64), &mut crossings) {
                    continue;
                }
                let near_edge = (-r..=r).any(|dv| {
                    (-r..=r).any(|du| {
                        ((du * du + dv * dv) as f64) <= r2
                            && !on[((v + dv - ev0) as usize) * ew + (u + du - eu0) as usize]
                    })
                });
                if near_edge {
                    mask[k] = false;
                    cleared.push(k);
                }
            }
        }
        cleared
    }

    /// A place's centre and its σ, px, from its fit `f` of `kind` (`None` when the
    /// fit is not accepted): the fit again without the metal next to where the
    /// surface ends ([`Identifier::mask_surface_edges`]), again with the metal's
    /// curvature round it taken out ([`template::refit_flattened`], on wide
    /// footprints), and the model's own bias at the footprint taken off
    /// ([`template::model_bias`]). A refit that fails leaves the fit as it was;
    /// `mask` (the image circle, on entry) is left as it was found.
    #[allow(clippy::too_many_arguments)] // the fit's inputs
    fn centre(
        &self,
        image: &GrayImage,
        circle: &[bool],
        mask: &mut [bool],
        pose: &Pose,
        pl: &Place,
        kind: usize,
        mut f: TemplateFit,
        noise: f64,
        scratch: &mut FitScratch,
    ) -> Option<Centre> {
        let (Some(poly), Some(outline)) = (&pl.polys[kind], &pl.outlines[kind]) else {
            return None;
        };
        let shifted: Vec<Vector2<f64>> = poly.iter().map(|q| q + f.shift).collect();
        let reach = 2.5 * (f.blur * f.blur + 1.0 / 12.0).sqrt() + 0.5;
        let cleared = self.mask_surface_edges(pose, pl.window, reach, &shifted, mask);
        let mask_used: &[bool] = if cleared.is_empty() { circle } else { mask };
        let result = (|| {
            let keep_sigma = |f: &TemplateFit, g: TemplateFit| {
                let sigma_px = f.sigma_px.max(g.sigma_px);
                let k = if g.sigma_px > 0.0 {
                    (sigma_px / g.sigma_px).powi(2)
                } else {
                    1.0
                };
                TemplateFit {
                    sigma_px,
                    shift_cov: g.shift_cov.map(|c| c * k),
                    ..g
                }
            };
            let (window, scale) = (pl.window, self.scale);
            if !cleared.is_empty() {
                if let Some(g) = template::fit(
                    image,
                    mask_used,
                    poly,
                    window,
                    2.5,
                    scale,
                    noise,
                    template::REFIT_ITERATIONS,
                    Some(&f),
                    scratch,
                ) {
                    f = keep_sigma(&f, g);
                }
            }
            if !self.accepted(&f) || f.sigma_px.max(0.01 * scale) > MAX_SIGMA_PX_NEEDED * scale {
                return None;
            }
            if pl.width >= FLATTEN_WIDTH * scale {
                // the cubic terms where the marker is wide enough for the
                // metal round it to hold them without the noise
                let terms = if pl.width >= CUBIC_BEND_WIDTH * scale {
                    10
                } else {
                    6
                };
                if let Some(g) = template::refit_flattened(
                    image, mask_used, poly, window, 2.5, scale, noise, &f, terms, scratch,
                ) {
                    // a refit that moves far has fitted the bend to the marker
                    if (g.shift - f.shift).norm() <= 3.0 * f.sigma_px + 0.1 * scale {
                        f = keep_sigma(&f, g);
                    }
                }
            }
            let bias = template::model_bias(
                image, mask_used, outline, poly, window, 2.5, scale, noise, &f, scratch,
            )?;
            // The fit's σ is its noise alone; what the models leave (the
            // shading they do not follow, the edge's shape) adds an error of its
            // own, about the same on every marker. Measured on the simulated
            // bench sweep at 240²: below 50° incidence the errors were 2–4× the
            // fit's σ of 0.025–0.04 px, past 50° 1.3–1.6× its 0.09–0.17 px. The
            // floor ([`SIGMA_FLOOR_PX`]) goes in quadrature on each axis.
            let floor = SIGMA_FLOOR_PX * scale.sqrt();
            let sigma_px = f.sigma_px.hypot(floor).max(0.01 * scale);
            // the floor (and the least σ) on each axis, the fit's own shape kept
            let [cuu, cuv, cvv] = f.shift_cov;
            let add = sigma_px * sigma_px - f.sigma_px * f.sigma_px;
            Some(Centre {
                uv: pl.point + f.shift - bias,
                sigma_px,
                cov_px: [cuu + add, cuv, cvv + add],
                blur: f.blur,
                width: pl.width,
                sharp: f.sigma_px <= MAX_SIGMA_PX * scale,
            })
        })();
        for k in cleared {
            mask[k] = true;
        }
        result
    }

    /// The one centre whose leaving out explains its frame, when it does
    /// (five or more centres): the index of the centre that, left out, drops the
    /// χ² of the others' own pose the most, if by more than
    /// [`OFF_THE_OTHERS_CHI2`] and the others' pose puts it over a pixel (at
    /// 240²) off.
    ///
    /// One bad centre among few pulls the pose its way, and what it leaves as its
    /// own residual can pass the check against the pose of all. Measured on the
    /// simulated bench sweep at 480²: a sliver at 75° fitted 2.3 px off (its σ
    /// 0.19 px), the frame's other four centres about the pose it pulled (one
    /// 0.22 px off, 5σ); χ² was 36 with all five, 0.1 without the sliver and
    /// 4–33 without any other. Ranking by the others' prediction in units of the
    /// centre's own σ instead picked the sharpest good centre (σ 0.05 px, 4.8 px
    /// off the pose the sliver pulled): the pose of the others is loose in ways
    /// a centre's σ does not show, and χ² weighs that in.
    fn off_the_others(&self, pose: &Pose, points: &[IdentifiedPoint]) -> Option<usize> {
        if points.len() < 5 {
            return None;
        }
        let (i, drop, _, off) = self.most_off(pose, points, false)?;
        (drop > OFF_THE_OTHERS_CHI2 && off.norm() > self.scale).then_some(i)
    }

    /// The centre whose leaving out lowers the χ² most, as `(index, the fall,
    /// the others' pose, the centre's offset in px from where that pose puts
    /// it)`. The χ² of all
    /// is taken at `pose` (the rigid pose of all) or, when `seated`, at the
    /// seated pose of all; each rest at its own pose of the same kind.
    fn most_off(
        &self,
        pose: &Pose,
        points: &[IdentifiedPoint],
        seated: bool,
    ) -> Option<(usize, f64, Pose, Vector2<f64>)> {
        let (pts, obs, w) = self.fit_inputs(points);
        if pts.len() != points.len() {
            return None;
        }
        let chi2 = |p: &Pose, skip: Option<usize>| -> f64 {
            (0..pts.len())
                .filter(|&j| Some(j) != skip)
                .map(|j| {
                    self.camera
                        .project(&p.femoral_to_spacer(&pts[j]))
                        .map_or(f64::INFINITY, |pr| w[j] * (pr - obs[j]).norm_squared())
                })
                .sum()
        };
        let all = if seated {
            chi2(&self.fit_seated(pose, &pts, &obs)?.0, None)
        } else {
            chi2(pose, None)
        };
        let mut best: Option<(usize, f64, Pose, Vector2<f64>)> = None;
        for i in 0..points.len() {
            let Some(others) = self.pose_without(pose, &pts, &obs, &w, i, seated) else {
                continue;
            };
            let Some(pr) = self.camera.project(&others.femoral_to_spacer(&pts[i])) else {
                continue;
            };
            let rest = chi2(&others, Some(i));
            if best.is_none_or(|(_, c, _, _)| rest < c) {
                best = Some((i, rest, others, obs[i] - pr));
            }
        }
        best.map(|(i, rest, others, off)| (i, all - rest, others, off))
    }

    /// The pose of the centres other than `i`: the seated one when `seated` or
    /// fewer than four remain, the rigid one from `start` otherwise.
    fn pose_without(
        &self,
        start: &Pose,
        pts: &[Vector3<f64>],
        obs: &[Vector2<f64>],
        w: &[f64],
        i: usize,
        seated: bool,
    ) -> Option<Pose> {
        let (pts, obs, w) = (without(pts, i), without(obs, i), without(w, i));
        if seated || pts.len() < 4 {
            self.fit_seated(start, &pts, &obs).map(|(p, _)| p)
        } else {
            fit_pose(&self.camera, start, &pts, &obs, &w, 10).map(|(p, _)| p)
        }
    }

    /// The rigid pose (six parameters) bends to fit a centre far off when the
    /// frame has few others: with four it takes any one ([`Self::off_the_others`]
    /// needs five), and with six it spread a centre 3 px off over the rest. The
    /// bench seats the component (`reference-device.md` §5: three parameters),
    /// so each centre in turn is predicted by the seated pose of the others.
    /// The one whose leaving out lowers the χ² most goes when that is more than
    /// a five-σ centre's, and it sits over five σ ([`SEATED_OFF_Z2`], the
    /// prediction's spread weighed in) and [`SEATED_OFF_PX`] from where the
    /// others put it. Measured on the harsh streams at 240²: seed 1, frame 969
    /// (p20 y10 t−10), the round 2R fitted between lost rows 78 and 83, 4.7 px
    /// low with σ 0.27 px, and the rigid pose of the four took it with 5.5° of
    /// pitch; seed 2, frame 70 (p0 y−10 t0), 1R 3.1 px off among six, the rigid
    /// pose 2.8° off. With this and the refit's judge in `recentre`, the
    /// simulated sweeps at 480² lose one marker each on bench and harsh, and
    /// their largest centre errors (px at 240²) fall from 2.86 to 1.56 (bench)
    /// and from 2.83 to 1.94 (harsh).
    fn off_the_seated(&self, pose: &Pose, points: &[IdentifiedPoint]) -> Option<usize> {
        if points.len() < 4 {
            return None;
        }
        let (i, drop, others, off) = self.most_off(pose, points, true)?;
        let spread = self.others_spread(&others, points, i)?;
        let z2 = self.seated_z2(off, &spread, &points[i])?;
        (drop > OFF_THE_OTHERS_CHI2
            && z2 > SEATED_OFF_Z2
            && off.norm() > SEATED_OFF_PX * self.scale)
            .then_some(i)
    }

    /// The spread (px²) of where the seated pose `others` of the centres
    /// other than `i` puts `points[i]`'s control point
    /// ([`Identifier::seated_spread`]).
    fn others_spread(
        &self,
        others: &Pose,
        points: &[IdentifiedPoint],
        i: usize,
    ) -> Option<nalgebra::Matrix2<f64>> {
        let (pts, _, w) = self.fit_inputs(points);
        self.seated_spread(others, &without(&pts, i), &without(&w, i), &pts[i])
    }

    /// `off`, centre `q`'s offset from a prediction of spread `spread`,
    /// squared in units of `q`'s own σ and that spread together.
    fn seated_z2(
        &self,
        off: Vector2<f64>,
        spread: &nalgebra::Matrix2<f64>,
        q: &IdentifiedPoint,
    ) -> Option<f64> {
        let s = self.weighed_sigma(q);
        let cov = spread + nalgebra::Matrix2::identity() * (s * s);
        Some((off.transpose() * cov.try_inverse()? * off)[(0, 0)])
    }

    /// Where the seated pose of the centres other than `i` projects
    /// `points[i]`'s control point, with that pose.
    fn others_judge(
        &self,
        start: &Pose,
        points: &[IdentifiedPoint],
        i: usize,
    ) -> Option<(Vector2<f64>, Pose)> {
        let (pts, obs, w) = self.fit_inputs(points);
        if pts.len() != points.len() || points.len() < 3 {
            return None;
        }
        let others = self.pose_without(start, &pts, &obs, &w, i, true)?;
        Some((
            self.camera.project(&others.femoral_to_spacer(&pts[i]))?,
            others,
        ))
    }

    /// The centres again, each from its footprint at the pose the centres give.
    ///
    /// A footprint fit measures where the predicted outline sits best; drawn at a
    /// pose a pixel off, the outline's shape is off too, and the fit trades the
    /// shape's error for shift and blur. Measured on the simulated bench sweep at
    /// 480²: a square at 41° incidence, its footprint drawn at the first rounds'
    /// pose (0.9 px off there), fitted 0.2–0.3 px (at 240²) off on most noise
    /// draws, ten times its σ; the same fit from the footprint at the pose its
    /// frame's centres gave landed within 0.05 px. So once the centres have given
    /// a pose, a marker whose projection moved is fitted again from its
    /// footprint there, and the pose refitted (the seated pose when `seated`).
    #[allow(clippy::too_many_arguments)] // the frame's inputs and the centres' sources
    fn recentre(
        &self,
        image: &GrayImage,
        circle: &[bool],
        surface_mask: &mut [bool],
        places: &[Place],
        sources: &[(usize, usize, TemplateFit)],
        points: &mut [IdentifiedPoint],
        pose: Pose,
        seated: bool,
        noise: f64,
        scratch: &mut FitScratch,
    ) -> Pose {
        let vis = Visibility::new(&pose, self.radius);
        let mut moved = false;
        let mut refits = Vec::with_capacity(points.len());
        for (q, &(place, kind, f)) in points.iter().zip(sources) {
            refits.push(None);
            let pl = &places[place];
            let Some(model) = self.models.iter().find(|m| m.id == q.id) else {
                continue;
            };
            let Some(fp) = footprint(&self.camera, &pose, &vis, model) else {
                continue;
            };
            if (fp.point - pl.point).norm() < RECENTRE_PX * self.scale {
                continue;
            }
            let poly = template::decimate(&fp.outline, 16);
            let window = template::bbox(&poly);
            // from where the first fit put the marker
            let start = TemplateFit {
                shift: pl.point + f.shift - fp.point,
                ..f
            };
            let Some(g) = template::fit(
                image,
                circle,
                &poly,
                window,
                2.5,
                self.scale,
                noise,
                6,
                Some(&start),
                scratch,
            ) else {
                continue;
            };
            let mut polys = vec![None; pl.polys.len()];
            let mut outlines = vec![None; pl.polys.len()];
            polys[kind] = Some(poly);
            outlines[kind] = Some(fp.outline.clone());
            let here = Place {
                pair: pl.pair,
                right: pl.right,
                point: fp.point,
                polys,
                outlines,
                window,
                own: Some(kind),
                fits: Vec::new(),
                width: fp.minor_width(),
            };
            if let Some(c) = self.centre(
                image,
                circle,
                surface_mask,
                &pose,
                &here,
                kind,
                g,
                noise,
                scratch,
            ) {
                if let Some(last) = refits.last_mut() {
                    *last = Some(c);
                }
                moved = true;
            }
        }
        if !moved {
            return pose;
        }
        // A refit that lands more than a pixel from the first centre has found
        // another dark patch, or the first had: the seated pose of the other
        // centres says which is the marker, when it can. The refit is refused
        // when it lies over five σ off that pose (its own σ and the pose's
        // spread there, `seated_z2`) and the first fit is nearer. Measured on
        // the harsh stream at 240², seed 1: three of its five centres 3–4 px
        // off their control points were moved there by this refit (frame 119,
        // 3R moved 3.6 px, 3.8 px off, z² 59 against the first's 1.4; frames
        // 750 and 2703 alike). Refusing every refit the others' pose put
        // farther than the first, their spread not weighed, took good refits
        // of 1.3–2.6 px too (seed 2 frames 374 and 3110, z² 2–4 for both
        // fits), and those frames' yaw errors went from 0.07° and 0.16° to
        // 0.57° and 1.56°.
        let firsts: Vec<IdentifiedPoint> = points.to_vec();
        for (i, (q, refit)) in points.iter_mut().zip(refits).enumerate() {
            let Some(c) = refit else { continue };
            if (c.uv - q.uv).norm() > RECENTRE_AGREE_PX * self.scale {
                let refitted = IdentifiedPoint {
                    uv: c.uv,
                    sigma_px: c.sigma_px,
                    footprint_width_px: c.width,
                    ..firsts[i]
                };
                let judged = self
                    .others_judge(&pose, &firsts, i)
                    .and_then(|(at, others)| {
                        let spread = self.others_spread(&others, &firsts, i)?;
                        let z2 = |q: &IdentifiedPoint| self.seated_z2(q.uv - at, &spread, q);
                        Some((z2(&firsts[i])?, z2(&refitted)?))
                    });
                if judged.is_some_and(|(first, refit)| refit > SEATED_OFF_Z2 && first < refit) {
                    continue;
                }
            }
            q.uv = c.uv;
            q.sigma_px = c.sigma_px;
            q.cov_px = c.cov_px;
            q.footprint_width_px = c.width;
        }
        let (pts, obs, w) = self.fit_inputs(points);
        let refit = if seated {
            self.fit_seated(&pose, &pts, &obs).map(|(p, _)| p)
        } else {
            fit_pose(&self.camera, &pose, &pts, &obs, &w, 10).map(|(p, _)| p)
        };
        refit.unwrap_or(pose)
    }

    /// One verification from `coarse`. `decided` receives the shifted pose and
    /// its shift once the shift is decided (even when the points are refused
    /// later).
    #[allow(clippy::too_many_arguments)] // verify's inputs and its out-slot
    fn verify_inner(
        &self,
        image: &GrayImage,
        circle: &[bool],
        valid: &dyn Fn(f64, f64) -> bool,
        noise: f64,
        coarse: &Pose,
        scratch: &mut FitScratch,
        decided: &mut Option<(Pose, i32)>,
    ) -> Option<Verified> {
        let (pose, found) = self.template_rounds(image, circle, valid, noise, coarse, 1, scratch);
        if found.len() < 2 {
            return None;
        }
        // Too few markers for six parameters (one condyle too dim or too oblique):
        // the component seated on the spacer (three parameters) fitted to them.
        // The shapes and the notch still decide the identity below.
        let seated = found.len() < 4;
        let pose = if seated {
            let pts: Vec<_> = found
                .iter()
                .map(|&(m, _, _)| self.models[m].position_f)
                .collect();
            let obs: Vec<_> = found.iter().map(|&(_, c, _)| c).collect();
            match self.fit_seated(&pose, &pts, &obs) {
                Some((p, rms)) if rms <= self.cfg.max_residual * self.scale => p,
                _ => return None,
            }
        } else {
            pose
        };
        // the layout's spacing and the pair → kind table (per side)
        let alpha = |pair: u8| {
            self.models
                .iter()
                .find(|m| m.id.pair == pair)
                .map(|m| m.alpha)
        };
        let pairs: Vec<u8> = {
            let mut p: Vec<u8> = self.models.iter().map(|m| m.id.pair).collect();
            p.sort_unstable();
            p.dedup();
            p
        };
        let (first, last) = (*pairs.first()?, *pairs.last()?);
        let spacing = if pairs.len() >= 2 {
            (alpha(pairs[1])? - alpha(pairs[0])?) / f64::from(pairs[1] - pairs[0])
        } else {
            return None;
        };
        // the shift symmetry needs equal spacing
        let uniform = pairs.iter().all(|&p| {
            alpha(p).is_some_and(|a| {
                (a - alpha(first).unwrap_or(0.0) - spacing * f64::from(p - first)).abs() < 1e-9
            })
        });
        let n_kinds = self.models.iter().map(|m| m.kind).max()? + 1;
        let kind_of = |pair: i32, right: bool| -> Option<usize> {
            self.models
                .iter()
                .find(|m| i32::from(m.id.pair) == pair && m.id.right == right)
                .map(|m| m.kind)
        };
        // a model of each kind on each side, to carry its outline to any place
        let exemplar = |kind: usize, right: bool| {
            self.models
                .iter()
                .find(|m| m.kind == kind && m.id.right == right)
        };
        let vis = Visibility::new(&pose, self.radius);
        let beyond = if uniform { BEYOND } else { 0 };
        let mut places: Vec<Place> = Vec::new();
        for pair in (i32::from(first) - beyond)..=(i32::from(last) + beyond) {
            let a = alpha(first)? + spacing * f64::from(pair - i32::from(first));
            for right in [false, true] {
                let mut fits = vec![None; n_kinds];
                let mut width = f64::INFINITY;
                let mut point = None;
                let mut usable = true;
                let mut polys: Vec<Option<Vec<Vector2<f64>>>> = vec![None; n_kinds];
                let mut outlines: Vec<Option<Vec<Vector2<f64>>>> = vec![None; n_kinds];
                for (kind, (slot, full)) in polys.iter_mut().zip(&mut outlines).enumerate() {
                    let Some(ex) = exemplar(kind, right) else {
                        continue;
                    };
                    let turn = Rotation3::from_axis_angle(&Vector3::x_axis(), a - ex.alpha);
                    let mut model = ex.clone();
                    model.alpha = a;
                    model.position_f = turn * ex.position_f;
                    model.outline_f = ex.outline_f.iter().map(|p| turn * p).collect();
                    let Some(fp) = footprint(&self.camera, &pose, &vis, &model) else {
                        usable = false;
                        break;
                    };
                    if !self.usable(&fp, valid) {
                        usable = false;
                        break;
                    }
                    width = width.min(fp.minor_width());
                    point = Some(fp.point);
                    *slot = Some(template::decimate(&fp.outline, 16));
                    *full = Some(fp.outline);
                }
                // one window for every kind, so their residuals compare
                let all: Vec<Vector2<f64>> = polys.iter().flatten().flatten().copied().collect();
                let window = template::bbox(&all);
                let own = kind_of(pair, right);
                if usable {
                    // the place's own kind (under the coarse labelling) fitted in
                    // full; the others from its shift and blur, a few steps each
                    let order: Vec<usize> = own
                        .into_iter()
                        .chain((0..n_kinds).filter(|&k| Some(k) != own))
                        .collect();
                    let mut first: Option<TemplateFit> = None;
                    for kind in order {
                        let Some(poly) = &polys[kind] else { continue };
                        let (iterations, start) = match &first {
                            Some(f) => (3, Some(f)),
                            None => (6, None),
                        };
                        fits[kind] = template::fit(
                            image, circle, poly, window, 2.5, self.scale, noise, iterations, start,
                            scratch,
                        );
                        if first.is_none() {
                            first = fits[kind];
                        }
                    }
                }
                if let (true, Some(point)) = (usable, point) {
                    places.push(Place {
                        pair,
                        right,
                        point,
                        polys,
                        outlines,
                        window,
                        own,
                        fits,
                        width,
                    });
                }
            }
        }
        let shifts: Vec<i32> = if uniform {
            (-(i32::from(last) - i32::from(first))..=(i32::from(last) - i32::from(first))).collect()
        } else {
            vec![0]
        };
        let mut costs = self.shift_costs(&places, &shifts, &kind_of, noise, 2.25);
        costs.sort_by(|a, b| a.1.total_cmp(&b.1));
        // A fit pinned at its reach is no evidence of a kind (it may have latched
        // onto another dark patch), unless the pose is off: a broad marker whose
        // pinned fit of another kind explains it far better than the chosen
        // kind's says the labelling is wrong. The shifts are then weighed with
        // the pinned fits as evidence, and a different shift is handed back to
        // be verified from its own pose (see `verify`); the same shift again
        // cannot be trusted.
        //
        // The same, more mildly, when another kind fits a broad place better by
        // more than the margin, pinned at its reach: the coarse labelling's pose,
        // refined on its own kinds, can sit a few pixels off where the right
        // kinds would put it, and the right kind's fit is then just out of
        // reach. Measured on the harsh streams at 240², seeds 2 and 3: six frames
        // given the pairs one off (margins 21–66), each with the right kind
        // fitting a broad place better 2.3–2.5 px away (seed 2 frame 1095, p30
        // y10 t−5: at 4R, 22 px wide, the round's residual 0.00164 against the
        // square's 0.00321). The wide costs decide then too, but only for the
        // neighbouring labellings, the ones a few pixels off: from a coarse pose
        // two or three pairs off (p60 y5 t0 and p60 y10 t15 of the harsh sweep
        // at 240², coarse poses at −30° and 0°) they handed back shifts of 3 and
        // 2 pairs, whose verification settled on poses 2°–6° off, with centres
        // 3–5 px off; and only when they are clear by the margin: in the six
        // frames they were, by 25–60, while at clean 480² p10 y±10 t±15 a
        // square's fit pinned at its reach on the metal beside a round 3R made
        // them 30.0 against 32.9, and the chain that followed came back and left
        // the frames without points. A shift they keep is kept.
        if let Some(&(k, _, _)) = costs.first() {
            let strict = self.contradicted(&places, k, &kind_of);
            if strict || self.outfitted(&places, k, &kind_of, noise) {
                let mut wide = self.shift_costs(&places, &shifts, &kind_of, noise, f64::INFINITY);
                wide.sort_by(|a, b| a.1.total_cmp(&b.1));
                let k2 = wide.first()?.0;
                if k2 == k && strict {
                    return None;
                }
                let clear = wide
                    .get(1)
                    .is_none_or(|w| w.1 - wide[0].1 >= self.cfg.min_margin);
                if k2 != k && (strict || ((k2 - k).abs() == 1 && clear)) {
                    *decided = Some((shifted(&pose, spacing, k2), k2));
                    return None;
                }
            }
        }
        // the best shift must label enough to be checked; every other shift is a
        // competitor, even one that labels little (it pays for what it leaves out)
        let &(k, best, labelled) = costs.first()?;
        if labelled < 2 {
            return None;
        }
        // too few for the rigid check: the seated one, as if found so from the start
        let seated = seated || labelled < 4;
        let margin = costs.get(1).map_or(f64::INFINITY, |c| c.1 - best);
        let pose = shifted(&pose, spacing, k);
        *decided = Some((pose, k));
        let confidence = 1.0 - (-margin / 2.0).exp();
        // the centres: each place's fit of the kind the shift gives it (fitted in
        // full again when only a few steps were spent on it)
        let mut surface_mask = circle.to_vec();
        let mut points: Vec<IdentifiedPoint> = Vec::new();
        let mut blurs: Vec<f64> = Vec::new();
        let mut sharp: Vec<bool> = Vec::new();
        // per point: its place, its kind and the fit its centre started from
        let mut sources: Vec<(usize, usize, TemplateFit)> = Vec::new();
        for (place, pl) in places.iter().enumerate() {
            let Ok(pair) = u8::try_from(pl.pair + k) else {
                continue;
            };
            let Some(kind) = kind_of(pl.pair + k, pl.right) else {
                continue;
            };
            let Some(mut f) = pl.fits[kind] else { continue };
            if pl.own != Some(kind) {
                let Some(poly) = &pl.polys[kind] else {
                    continue;
                };
                match template::fit(
                    image,
                    circle,
                    poly,
                    pl.window,
                    2.5,
                    self.scale,
                    noise,
                    6,
                    Some(&f),
                    scratch,
                ) {
                    Some(g) => f = g,
                    None => continue,
                }
            }
            let Some(c) = self.centre(
                image,
                circle,
                &mut surface_mask,
                &pose,
                pl,
                kind,
                f,
                noise,
                scratch,
            ) else {
                continue;
            };
            points.push(IdentifiedPoint {
                id: ControlPointId {
                    pair,
                    right: pl.right,
                },
                uv: c.uv,
                sigma_px: c.sigma_px,
                cov_px: c.cov_px,
                confidence,
                footprint_width_px: c.width,
            });
            blurs.push(c.blur);
            sharp.push(c.sharp);
            sources.push((place, kind, f));
        }
        // the looser centres only where the frame needs them (see
        // [`MAX_SIGMA_PX_NEEDED`])
        if sharp.iter().filter(|&&s| s).count() >= 4 {
            keep_where(&mut points, &sharp);
            keep_where(&mut blurs, &sharp);
            keep_where(&mut sources, &sharp);
        }
        // One lens, one focus: the markers' fitted blurs agree. A fit far
        // blurrier than the others has fitted the marker blended with something
        // dark next to it (the shell past the silhouette, a marker beyond it),
        // and its centre is off with it. Measured: on bench 240² the one false
        // identity (a square at 65°, 3.9 px off) had a blur of 1.37 px against
        // 0.55–0.65 px for the frame's other markers.
        if points.len() >= 3 {
            let mut sorted = blurs.clone();
            sorted.sort_by(f64::total_cmp);
            let median = sorted[sorted.len() / 2];
            let limit = (BLUR_SPREAD * median).max(median + 0.4 * self.scale);
            let keep: Vec<bool> = blurs.iter().map(|&b| b <= limit).collect();
            keep_where(&mut points, &keep);
            keep_where(&mut sources, &keep);
        }
        // the identified centres must agree with one pose: refit, and leave out
        // any far off it (a fit that latched onto the wrong dark patch)
        let mut pose = pose;
        for _ in 0..3 {
            if points.len() < 4 {
                break;
            }
            let (pts, obs, w) = self.fit_inputs(&points);
            if pts.len() != obs.len() {
                break;
            }
            let Some((p, _)) = fit_pose(&self.camera, &pose, &pts, &obs, &w, 10) else {
                break;
            };
            pose = p;
            // the worst centre, in units of its own σ, goes if it is off by more
            // than five σ (and half a pixel), or by more than the residual limit
            let max_r = self.cfg.max_residual * self.scale;
            let worst = points
                .iter()
                .enumerate()
                .filter_map(|(i, q)| {
                    let pr = self
                        .position_f(q.id)
                        .and_then(|pf| self.camera.project(&pose.femoral_to_spacer(&pf)))?;
                    let r = (pr - q.uv).norm();
                    Some((i, r, r / q.sigma_px))
                })
                .max_by(|a, b| a.2.total_cmp(&b.2));
            let off = match worst {
                Some((i, r, z)) if r > max_r || (z > 5.0 && r > 0.5 * self.scale) => Some(i),
                _ => self
                    .off_the_others(&pose, &points)
                    .or_else(|| self.off_the_seated(&pose, &points)),
            };
            let Some(i) = off else { break };
            points.remove(i);
            sources.remove(i);
        }
        // fewer than four cannot be checked against a rigid pose: against the
        // seated one, then (three parameters, at least two points)
        let few = points.len() < 4;
        if few {
            // Two points only as two markers of one condyle, of neighbouring
            // pairs: their kinds in sequence (triangle-round, round-round,
            // round-square, square-square) say which pairs they are, the shift
            // costs above weigh exactly that, and the notch below says which
            // condyle. A whole pair alone says its kind but not which of two
            // pairs of that kind it is (2 and 3 are round, 4 and 5 square),
            // which only the neighbours found or missed decide (measured: with
            // twice the margin a lone pair was still mislabelled once in 1960
            // frames at 480², a 90° pose), and markers of different pairs on
            // the two condyles fit more than one seated pose exactly. Measured
            // on the simulated harsh sweep: the component 10–15 mm to one side
            // leaves the far condyle at the noise floor, and the near one shows
            // two broad markers; frames without points went from 75 to 13 of
            // 490 at 240² and from 16 to 13 at 480², with no false identity
            // there or on clean and bench, whose counts are unchanged once two
            // points do not settle a frame (see `Detector::detect`).
            if points.len() < 3 && !lone_neighbours(&points) {
                return None;
            }
            // Each of the two must be all the labelling found: a third
            // marker it labelled whose centre was then left out (a kind fitted
            // where another is, its centre off) asks twice the margin.
            // Measured on the harsh stream at 240², seed 2, frame 337 (p0 y15
            // t15, 50 rows lost): the triangle 1L was taken for a round at the
            // verification's pose, and with it 2L and 3L for 3L and 4L, margin
            // 18.7; the triangle's centre was left out and the two rounds were
            // reported a pair off (the seated pose of two points fits any
            // labelling a pair off as well, 31° of pitch away). Twice the
            // margin alone left 15 more frames of the harsh sweep at 240²
            // without points (471 of 490), none of them wrong before: a sliver
            // read as its own kind and then left out (p70 y0 t15, the round
            // 3L at 71°) cost as much as a kind misread. So the two may also
            // stand on their own evidence, the labelling clear by the margin
            // with the places left out out of the costs; in frame 337 it is
            // not. Measured: 486 of 490 harsh frames at 240² with points, no
            // false identity in the sweeps or the three harsh streams.
            if points.len() == 2
                && labelled > 2
                && margin < 2.0 * self.cfg.min_margin
                && !self.clear_without_left_out(&places, &shifts, &kind_of, noise, k, &points)
            {
                return None;
            }
            let (pts, obs, _) = self.fit_inputs(&points);
            pose = self.fit_seated(&pose, &pts, &obs)?.0;
        }
        pose = self.recentre(
            image,
            circle,
            &mut surface_mask,
            &places,
            &sources,
            &mut points,
            pose,
            few,
            noise,
            scratch,
        );
        if few {
            // two or three points and three parameters leave little
            // redundancy: each must sit on the seated pose within four of its
            // σ (and a pixel)
            let agree = points.iter().all(|q| {
                let max_r = (4.0 * q.sigma_px)
                    .max(self.scale)
                    .min(self.cfg.max_residual * self.scale);
                self.position_f(q.id)
                    .and_then(|pf| self.camera.project(&pose.femoral_to_spacer(&pf)))
                    .is_some_and(|pr| (pr - q.uv).norm() <= max_r)
            });
            if !agree {
                return None;
            }
        }
        // Left and right: a marker of one condyle, moved 24 mm along X_F, is the
        // other's, seen exactly alike; what tells them apart is the notch, dark,
        // on the inner side of each condyle. At each identified marker's arc
        // angle the notch must be darker than the condyle beside the markers.
        // The same centres are also labelled with the sides swapped and posed
        // again; the notch must say clearly which of the two it is.
        let evidence = self.notch_evidence(image, circle, &pose, &points, noise, spacing);
        let swapped: Vec<IdentifiedPoint> = points
            .iter()
            .map(|p| IdentifiedPoint {
                id: ControlPointId {
                    pair: p.id.pair,
                    right: !p.id.right,
                },
                ..*p
            })
            .collect();
        let (pts, obs, w) = self.fit_inputs(&swapped);
        // the swapped pose: the same pose moved by the condyles' spacing along
        // X_F, then refitted
        let dx = self
            .position_f(ControlPointId {
                pair: 1,
                right: true,
            })
            .map_or(24.0, |p| 2.0 * p.x);
        let sign = if points.iter().filter(|p| p.id.right).count() * 2 >= points.len() {
            1.0
        } else {
            -1.0
        };
        let start = Pose {
            rotation: pose.rotation,
            translation: pose.translation
                + pose.rotation.transpose() * Vector3::new(sign * dx, 0.0, 0.0),
        };
        let swapped_pose = if seated || pts.len() < 4 {
            self.fit_seated(&start, &pts, &obs).map(|(p, _)| p)
        } else {
            fit_pose(&self.camera, &start, &pts, &obs, &w, 10).map(|(p, _)| p)
        };
        let evidence_swapped = swapped_pose.map_or(f64::NEG_INFINITY, |sp| {
            self.notch_evidence(image, circle, &sp, &swapped, noise, spacing)
        });
        // markers of both condyles fix the sides by the geometry (the rigid fit
        // above); markers of one alone leave it to the notch
        let one_side = points.iter().all(|p| p.id.right) || points.iter().all(|p| !p.id.right);
        let threshold = NOTCH_MARGIN * points.len() as f64;
        if evidence < 0.0 || (one_side && evidence < evidence_swapped + threshold) {
            return None;
        }
        // a pose no knee takes (the component turned round, or on its side)
        // projects a few markers as well as the right one can
        if !plausible(&pose) {
            return None;
        }
        points.sort_by_key(|p| p.id);
        Some(Verified {
            pose,
            points,
            margin,
            cost: best,
        })
    }
}
