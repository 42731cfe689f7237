//! Identification of the control points 1L…5R among the kept blobs, by fitting the
//! model of the femoral component (see the module docs of [`super`]).
//!
//! The layout repeats every 30° of arc: a rotation by 30° about `X_F` carries pair
//! `i` exactly onto pair `i + 1`, so assignments shifted by whole pairs fit the
//! centres equally well and differ only in the markers' shapes (footprint areas:
//! triangle 15.6 mm², round 19.6 mm², square 25 mm²) and in which markers must be
//! visible beyond the ends. Every assignment is therefore tried together with its
//! shifts, and scored on the footprints; a winner without a clear margin is not
//! reported.

use nalgebra::{Rotation3, Vector2, Vector3};

use super::DetectConfig;
use super::blobs::{Blob, BlobStage, Rejection};
use super::model::{Footprint, MarkerModel, Visibility, fit_pose, footprint, footprint_of_outline};
use crate::camera::Camera;
use crate::geometry::Pose;
use crate::profile::Profile;

/// A blob more than this fraction of whose predicted footprint lies where the
/// metal is as dark as the marker has a centre and shape that cannot be trusted.
const MAX_UNMEASURABLE: f64 = 0.12;

/// Pixels of the blob's half-level region and of the footprint that are not in
/// both (over the pixels where the marker can be told from the metal), per pixel of
/// the footprint's outline: a fraction of a pixel when the shape is right, the area
/// difference when it is not.
fn shape_error(fp: &Footprint, b: &Blob) -> f64 {
    let (hit, pred_all) = fp.overlap(&b.half_level);
    let (hit_unmeasurable, _) = fp.overlap(&b.unmeasurable);
    let pred = pred_all.saturating_sub(hit_unmeasurable);
    let xor = (pred + b.half_level.len()).saturating_sub(2 * hit) as f64;
    xor / fp.perimeter().max(1.0)
}

/// σ of a footprint's own shape error, absolute: loose, because blur and shading
/// make even the right kind miss by a pixel or so at grazing views; the relative
/// term (against the other kinds) carries the identity.
const ABSOLUTE_SHAPE_SIGMA: f64 = 1.5;

/// The fraction of a footprint's pixels that are unmeasurable round a blob.
fn unmeasurable_fraction(fp: &Footprint, b: &Blob) -> f64 {
    if b.unmeasurable.is_empty() {
        return 0.0;
    }
    let (hit, pred) = fp.overlap(&b.unmeasurable);
    hit as f64 / pred.max(1) as f64
}

/// A coarse pose with its control points' projections (`None`: not facing).
#[derive(Debug, Clone)]
struct GridPose {
    pose: Pose,
    points: Vec<Option<Vector2<f64>>>,
}

/// The identification stage for one camera.
#[derive(Debug, Clone)]
pub(crate) struct Identifier {
    pub(super) camera: Camera,
    pub(super) models: Vec<MarkerModel>,
    pub(super) radius: f64,
    grid: Vec<GridPose>,
    pub(super) cfg: DetectConfig,
    pub(super) scale: f64,
    /// the condyles span `inner ≤ |x| ≤ outer`, mm
    pub(super) condyle_x: (f64, f64),
    /// each pixel's line of sight in C, unit (zero where the lens model has
    /// none): the surface mask of the centre fits casts them on the condyles
    pub(super) rays: Vec<[f32; 3]>,
}

/// A candidate assignment, `(blob index, model index)`, with its pose.
#[derive(Debug, Clone)]
struct Hypothesis {
    pose: Pose,
    assign: Vec<(usize, usize)>,
    score: f64,
}

/// The chosen assignment.
#[derive(Debug, Clone)]
pub(crate) struct Outcome {
    /// every assignment tried, best first
    pub(crate) alternatives: Vec<super::Alternative>,
    /// coarse poses for the template verification to start from, best first
    pub(crate) coarse: Vec<Pose>,
}

/// The candidate blobs for the seated fallback's coarse poses: with fewer than
/// two kept, the blobs refused for an irregular spread join them.
///
/// Why: a marker next to the silhouette, where the metal darkens into the
/// shell, leaves its blob's background fit too little metal, and its spread
/// comes out non-positive; refused, it left a frame one blob, and no
/// identification. Measured on the simulated harsh sweep at 240²: at p90 y−5
/// t15 the square 4L (231 px, 60° incidence) was such a blob, its centroid
/// 3 px off, beside the face-on 5L. With them, frames without points went from
/// 13 to 4 of 490 at 240² (eight of the nine at p90, the component 10–15 mm to
/// one side) and from 13 to 3 at 480², with no false identity. The blob's
/// centroid only seeds a coarse pose: the template fits verify it (their reach
/// is 5 px in the first round) and measure the centres.
fn with_irregular(blobs: &[Blob], cands: &[usize]) -> Vec<usize> {
    let mut out = cands.to_vec();
    if cands.len() < 2 {
        out.extend((0..blobs.len()).filter(|&i| blobs[i].rejected == Some(Rejection::Irregular)));
    }
    out
}

/// From `(distance, blob, model)` candidates, nearest first, each blob and each
/// model used once; the `(blob, model)` pairs sorted.
fn greedy_assignment(mut pairs: Vec<(f64, usize, usize)>) -> Vec<(usize, usize)> {
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut assign: Vec<(usize, usize)> = Vec::new();
    for &(_, c, m) in &pairs {
        if !assign.iter().any(|&(c2, m2)| c2 == c || m2 == m) {
            assign.push((c, m));
        }
    }
    assign.sort_unstable();
    assign
}

impl Identifier {
    pub(crate) fn new(profile: &Profile, camera: &Camera, cfg: &DetectConfig) -> Self {
        let models = MarkerModel::from_profile(profile);
        let radius = profile.femoral.condyle_radius_mm;
        let seated = profile.platform.seated_height_mm;
        let mut grid = Vec::new();
        // the component seated on the spacer, pitch over more than the platform's
        // range so the ends of the range have neighbours
        for pitch in (-4..=13).map(|k| f64::from(k) * 10.0) {
            for yaw in (-2..=2).map(|k| f64::from(k) * 10.0) {
                for tx in (-4..=4).map(|k| f64::from(k) * 5.0) {
                    let pose = Pose::from_setting(pitch, yaw, tx, seated);
                    let vis = Visibility::new(&pose, radius);
                    let points = models
                        .iter()
                        .map(|m| {
                            if !vis.faces(m.alpha, 0.0) {
                                return None;
                            }
                            let p = camera.project(&pose.femoral_to_spacer(&m.position_f))?;
                            (p.x >= 0.0
                                && p.y >= 0.0
                                && p.x < f64::from(camera.width)
                                && p.y < f64::from(camera.height))
                            .then_some(p)
                        })
                        .collect();
                    grid.push(GridPose { pose, points });
                }
            }
        }
        Self {
            camera: *camera,
            models,
            radius,
            grid,
            cfg: *cfg,
            scale: f64::from(camera.width) / 240.0,
            condyle_x: (
                profile.femoral.condyle_inner_x_mm,
                profile.femoral.condyle_outer_x_mm,
            ),
            rays: (0..camera.height)
                .flat_map(|v| (0..camera.width).map(move |u| (u, v)))
                .map(|(u, v)| {
                    camera
                        .unproject(f64::from(u), f64::from(v))
                        .map_or([0.0; 3], |d| [d.x as f32, d.y as f32, d.z as f32])
                })
                .collect(),
        }
    }

    /// Picks the identities of the kept blobs, or `None` when nothing is clear.
    pub(crate) fn identify(
        &self,
        stage: &BlobStage,
        valid: &dyn Fn(f64, f64) -> bool,
    ) -> Option<Outcome> {
        let cands: Vec<usize> = (0..stage.blobs.len())
            .filter(|&i| stage.blobs[i].rejected.is_none())
            .collect();
        if cands.is_empty() {
            return None;
        }
        let blobs = &stage.blobs;
        // 1. coarse grid: a capped chamfer distance both ways
        let gate2 = (15.0 * self.scale).powi(2);
        let mut scored: Vec<(f64, usize)> = self
            .grid
            .iter()
            .enumerate()
            .map(|(k, g)| {
                let mut s = 0.0;
                for &c in &cands {
                    let b = blobs[c].centroid;
                    let d = g
                        .points
                        .iter()
                        .flatten()
                        .map(|p| (p - b).norm_squared())
                        .fold(gate2, f64::min);
                    s += d;
                }
                for p in g.points.iter().flatten() {
                    let d = cands
                        .iter()
                        .map(|&c| (blobs[c].centroid - p).norm_squared())
                        .fold(gate2, f64::min);
                    s += d;
                }
                (s, k)
            })
            .collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        // best per pitch row, then the best few rows
        let mut seeds: Vec<usize> = Vec::new();
        let mut pitches: Vec<i64> = Vec::new();
        for &(_, k) in &scored {
            let p = (self.grid[k].pose.euler().pitch / 10.0).round() as i64;
            if !pitches.contains(&p) {
                pitches.push(p);
                seeds.push(k);
                if seeds.len() == 4 {
                    break;
                }
            }
        }
        // and the best two rows of the straight-on yaw: four blobs in a
        // rectangle (two pairs alike) also fit a skewed labelling, L of one pair
        // with R of the next, at the grid's largest yaw, which can take every
        // row above
        let mut straight: Vec<i64> = Vec::new();
        for &(_, k) in &scored {
            let e = self.grid[k].pose.euler();
            let p = (e.pitch / 10.0).round() as i64;
            if e.yaw.abs() < 1.0 && !straight.contains(&p) && !seeds.contains(&k) {
                straight.push(p);
                seeds.push(k);
                if straight.len() == 2 {
                    break;
                }
            }
        }
        // 2. ICP from each seed, then the ±30°/±60° shifts of each result
        let mut hyps: Vec<Hypothesis> = Vec::new();
        let push = |h: Option<(Pose, Vec<(usize, usize)>)>, hyps: &mut Vec<Hypothesis>| {
            if let Some((pose, assign)) = h {
                if !hyps.iter().any(|x| x.assign == assign) {
                    hyps.push(Hypothesis {
                        pose,
                        assign,
                        score: f64::INFINITY,
                    });
                }
            }
        };
        for &k in &seeds {
            let h = self.icp(self.grid[k].pose, blobs, &cands);
            push(h, &mut hyps);
        }
        let base: Vec<(Pose, Vec<(usize, usize)>)> =
            hyps.iter().map(|h| (h.pose, h.assign.clone())).collect();
        for (pose, assign) in base {
            for shift in [-2i32, -1, 1, 2] {
                // the same blobs relabelled `shift` pairs along the arc: an exact
                // symmetry of the layout, so the pose is the old one turned by 30°
                // per pair about X_F (whichever sense fits)
                let relabelled: Vec<(usize, usize)> = assign
                    .iter()
                    .filter_map(|&(c, m)| {
                        let id = self.models[m].id;
                        let pair = i32::from(id.pair) + shift;
                        self.models
                            .iter()
                            .position(|x| i32::from(x.id.pair) == pair && x.id.right == id.right)
                            .map(|m2| (c, m2))
                    })
                    .collect();
                if relabelled.len() >= 4 {
                    let pts: Vec<_> = relabelled
                        .iter()
                        .map(|&(_, m)| self.models[m].position_f)
                        .collect();
                    let obs: Vec<_> = relabelled.iter().map(|&(c, _)| blobs[c].centroid).collect();
                    let w = vec![1.0; pts.len()];
                    let best = [1.0, -1.0]
                        .iter()
                        .filter_map(|sense| {
                            let rx = Rotation3::from_axis_angle(
                                &Vector3::x_axis(),
                                (30.0 * f64::from(shift) * sense).to_radians(),
                            );
                            let start = Pose {
                                rotation: rx.matrix() * pose.rotation,
                                translation: pose.translation,
                            };
                            fit_pose(&self.camera, &start, &pts, &obs, &w, 10)
                        })
                        .min_by(|a, b| a.1.total_cmp(&b.1));
                    if let Some((p, rms)) = best {
                        if rms < 3.0 * self.scale {
                            let mut relabelled = relabelled;
                            relabelled.sort_unstable();
                            push(Some((p, relabelled)), &mut hyps);
                        }
                    }
                }
                // and what an ICP from the turned pose settles on (it may take in
                // blobs the relabelled set leaves out)
                let rx = Rotation3::from_axis_angle(
                    &Vector3::x_axis(),
                    (30.0 * f64::from(shift)).to_radians(),
                );
                let shifted = Pose {
                    rotation: rx.matrix() * pose.rotation,
                    translation: pose.translation,
                };
                let h = self.icp(shifted, blobs, &cands);
                push(h, &mut hyps);
            }
        }
        if hyps.is_empty() {
            // too few blobs for the six-parameter ICP (a condyle too dim, markers
            // merged with the notch): the seated pose (three parameters) fitted to
            // the blobs nearest each of the best coarse poses, for the template
            // fits to verify
            let coarse = self.seated_fallback(&scored, blobs, &with_irregular(blobs, &cands));
            return (!coarse.is_empty()).then(|| Outcome {
                alternatives: Vec::new(),
                coarse,
            });
        }
        // 3. refit each with bias-corrected centres, then score on footprints
        for h in &mut hyps {
            h.pose = self.corrected_fit(&h.pose, &h.assign, blobs, 1);
            h.score = self.score(&h.pose, &h.assign, blobs, &cands, valid);
        }
        // leave-one-out: a stray blob taken for a marker drags the pose and sinks
        // the right assignment, so each assignment is also tried without its
        // worst-fitting blob
        let mut more: Vec<Hypothesis> = Vec::new();
        for h in &hyps {
            if h.assign.len() <= 4 {
                continue;
            }
            let fps = self.footprints(&h.pose);
            let worst = h
                .assign
                .iter()
                .enumerate()
                .filter_map(|(k, &(c, m))| {
                    fps[m]
                        .as_ref()
                        .map(|fp| (k, (blobs[c].centroid - fp.centroid).norm()))
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((k, _)) = worst {
                let mut assign = h.assign.clone();
                assign.remove(k);
                if hyps.iter().chain(&more).any(|x| x.assign == assign) {
                    continue;
                }
                let pose = self.corrected_fit(&h.pose, &assign, blobs, 2);
                let score = self.score(&pose, &assign, blobs, &cands, valid);
                more.push(Hypothesis {
                    pose,
                    assign,
                    score,
                });
            }
        }
        hyps.extend(more);
        hyps.sort_by(|a, b| a.score.total_cmp(&b.score));
        let best = &hyps[0];
        if !best.score.is_finite() {
            return None;
        }
        let alternatives = hyps
            .iter()
            .map(|h| super::Alternative {
                score: h.score,
                assignment: h
                    .assign
                    .iter()
                    .map(|&(b, m)| (b, self.models[m].id))
                    .collect(),
            })
            .collect();
        // the verification decides the pair shift itself: the best pose, and the
        // next that differs by more than a shift of pairs, to fall back on
        // and the next few that differ from those before them by more than a
        // shift of pairs (a frame that shows two pairs alike, e.g. the two round
        // ones half way between them, can rank a skewed labelling first)
        let mut coarse = vec![best.pose];
        for h in &hyps[1..] {
            if coarse.len() >= 4 {
                break;
            }
            let distinct = coarse.iter().all(|c| {
                (h.pose.translation - c.translation).norm() > 2.0
                    || (h.pose.euler().yaw - c.euler().yaw).abs() > 5.0
            });
            if distinct && h.score.is_finite() {
                coarse.push(h.pose);
            }
        }
        Some(Outcome {
            alternatives,
            coarse,
        })
    }

    /// Seated poses `(pitch, yaw, tx)` fitted to the blobs nearest the projections
    /// of the best coarse grid poses (at least two matched), best residual first.
    fn seated_fallback(
        &self,
        scored: &[(f64, usize)],
        blobs: &[Blob],
        cands: &[usize],
    ) -> Vec<Pose> {
        let gate = 12.0 * self.scale;
        // With so few blobs the two-way chamfer favours grid poses that predict
        // few markers; rank instead by how well each grid pose explains the
        // blobs (the markers it predicts beyond them cost little, the two-way
        // score breaks ties). What matters is the labelling each grid pose
        // gives the blobs: one seated fit per distinct labelling, in rank
        // order, and with it the same blobs given the other condyle (the one
        // confusion a seated fit of two or three blobs cannot settle, and the
        // verification's pair-shift rerun does not reach).
        let gate2 = gate * gate;
        let mut explaining: Vec<(f64, usize)> = scored
            .iter()
            .map(|&(two_way, k)| {
                let explained: f64 = cands
                    .iter()
                    .map(|&c| {
                        self.grid[k]
                            .points
                            .iter()
                            .flatten()
                            .map(|p| (p - blobs[c].centroid).norm_squared())
                            .fold(gate2, f64::min)
                    })
                    .sum();
                (explained + 0.01 * two_way, k)
            })
            .collect();
        explaining.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut seen: Vec<Vec<(usize, usize)>> = Vec::new();
        let mut out: Vec<Pose> = Vec::new();
        for &(_, k) in explaining.iter().take(40) {
            let Some(assign) = self.nearest_assignment(k, blobs, cands, gate) else {
                continue;
            };
            if seen.contains(&assign) {
                continue;
            }
            let g = &self.grid[k];
            let other_side: Vec<(usize, usize)> = assign
                .iter()
                .filter_map(|&(c, m)| {
                    let id = self.models[m].id;
                    self.models
                        .iter()
                        .position(|x| x.id.pair == id.pair && x.id.right != id.right)
                        .map(|m2| (c, m2))
                })
                .collect();
            // the other condyle is the condyles' spacing away along X
            let dx = 2.0 * self.models[assign[0].1].position_f.x;
            let moved = Pose::from_setting(
                g.pose.euler().pitch,
                g.pose.euler().yaw,
                g.pose.translation.x + dx,
                g.pose.translation.z,
            );
            for (a, start) in [(assign, g.pose), (other_side, moved)] {
                let mut sorted = a.clone();
                sorted.sort_unstable();
                if a.len() < 2 || seen.contains(&sorted) {
                    continue;
                }
                seen.push(sorted);
                let pts: Vec<_> = a.iter().map(|&(_, m)| self.models[m].position_f).collect();
                let obs: Vec<_> = a.iter().map(|&(c, _)| blobs[c].centroid).collect();
                if let Some((pose, rms)) = self.fit_seated(&start, &pts, &obs) {
                    if rms < 3.0 * self.scale && super::verify::plausible(&pose) {
                        out.push(pose);
                    }
                }
            }
            if out.len() >= 6 {
                break;
            }
        }
        // one clean blob: the pairs above are with blobs refused as irregular
        // (see `with_irregular`), which may be no marker at all
        if cands
            .iter()
            .filter(|&&c| blobs[c].rejected.is_none())
            .count()
            == 1
        {
            out.extend(self.one_blob_poses(&explaining, blobs, cands, gate));
        }
        out
    }

    /// Seated poses that put one control point on one blob, for the template
    /// fits to verify, when no two blobs fit together.
    ///
    /// Why: at p90 and a large yaw and offset under the harsh preset, the
    /// face-on square 5L is the frame's only clean blob: the other condyle lies
    /// in the dim crescent at the shell's edge (its markers a few levels darker
    /// than metal at noise σ ≈ 8/255), and a lost row runs through 4L. Verified
    /// from the true pose, the template fits find 4L and 5L (5R too at 480²),
    /// but no coarse pose reached it. Each blob's nearest control point at each
    /// of the best grid poses labels it; one seated fit per label (one point
    /// leaves a line of poses: the fit moves least from the grid pose), the
    /// label's poses ranked by how well the marker's footprint there covers the
    /// blob, and the labels by their best pose's footprint.
    fn one_blob_poses(
        &self,
        explaining: &[(f64, usize)],
        blobs: &[Blob],
        cands: &[usize],
        gate: f64,
    ) -> Vec<Pose> {
        let mut best: Vec<((usize, usize), f64, Pose)> = Vec::new();
        for &(_, k) in explaining {
            let g = &self.grid[k];
            for &c in cands {
                if blobs[c].rejected.is_some() {
                    continue;
                }
                let nearest = g
                    .points
                    .iter()
                    .enumerate()
                    .filter_map(|(m, p)| p.map(|p| ((p - blobs[c].centroid).norm(), m)))
                    .filter(|&(d, _)| d < gate)
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                let Some((_, m)) = nearest else { continue };
                let Some((pose, rms)) =
                    self.fit_seated(&g.pose, &[self.models[m].position_f], &[blobs[c].centroid])
                else {
                    continue;
                };
                if rms > self.scale || !super::verify::plausible(&pose) {
                    continue;
                }
                let vis = Visibility::new(&pose, self.radius);
                let Some(fp) = footprint(&self.camera, &pose, &vis, &self.models[m]) else {
                    continue;
                };
                let err = shape_error(&fp, &blobs[c]);
                match best.iter_mut().find(|x| x.0 == (c, m)) {
                    Some(x) if x.1 <= err => {}
                    Some(x) => *x = ((c, m), err, pose),
                    None => best.push(((c, m), err, pose)),
                }
            }
        }
        best.sort_by(|a, b| a.1.total_cmp(&b.1));
        best.into_iter().take(4).map(|x| x.2).collect()
    }

    /// The blobs nearest grid pose `k`'s projections (each blob and marker used
    /// once, at least two matched), as `(blob, model)` sorted.
    fn nearest_assignment(
        &self,
        k: usize,
        blobs: &[Blob],
        cands: &[usize],
        gate: f64,
    ) -> Option<Vec<(usize, usize)>> {
        let g = &self.grid[k];
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (m, p) in g.points.iter().enumerate() {
            let Some(p) = p else { continue };
            for &c in cands {
                let d = (blobs[c].centroid - p).norm();
                if d < gate {
                    pairs.push((d, c, m));
                }
            }
        }
        let assign = greedy_assignment(pairs);
        (assign.len() >= 2).then_some(assign)
    }

    /// The seated pose (`φ = 0`, `t_y = 0`, `t_z` the seated height; pitch, yaw and
    /// `t_x` free) that best projects `points_f` onto `observed`, from `start`:
    /// Gauss-Newton with a numeric Jacobian (three parameters, a few points).
    /// Returns it with the RMS residual, px.
    pub(super) fn fit_seated(
        &self,
        start: &Pose,
        points_f: &[Vector3<f64>],
        observed: &[Vector2<f64>],
    ) -> Option<(Pose, f64)> {
        let seated = self.grid.first().map_or(37.0, |g| g.pose.translation.z);
        let e = start.euler();
        let mut x = [e.pitch, e.yaw, start.translation.x];
        for _ in 0..10 {
            let (r0, cols) = self.seated_jacobian(&x, seated, points_f, observed)?;
            let mut jtj = nalgebra::Matrix3::<f64>::zeros();
            let mut jtr = Vector3::zeros();
            for i in 0..3 {
                for j in 0..3 {
                    jtj[(i, j)] = cols[i].iter().zip(&cols[j]).map(|(a, b)| a * b).sum();
                }
                jtr[i] = cols[i].iter().zip(&r0).map(|(a, b)| a * b).sum();
            }
            for d in 0..3 {
                jtj[(d, d)] = jtj[(d, d)] * (1.0 + 1e-3) + 1e-9;
            }
            let step = jtj.lu().solve(&jtr)?;
            for i in 0..3 {
                x[i] -= step[i];
            }
            if step.norm() < 1e-4 {
                break;
            }
        }
        let r = self.seated_residuals(&x, seated, points_f, observed)?;
        let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len().max(1) as f64).sqrt();
        Some((Pose::from_setting(x[0], x[1], x[2], seated), rms))
    }

    /// The residuals (px; u and v of each point in turn) of the seated pose
    /// `x` = (pitch°, yaw°, t_x mm) at height `seated` projecting `points_f`
    /// onto `observed`.
    fn seated_residuals(
        &self,
        x: &[f64; 3],
        seated: f64,
        points_f: &[Vector3<f64>],
        observed: &[Vector2<f64>],
    ) -> Option<Vec<f64>> {
        let pose = Pose::from_setting(x[0], x[1], x[2], seated);
        let mut r = Vec::with_capacity(2 * points_f.len());
        for (pf, o) in points_f.iter().zip(observed) {
            let d = self.camera.project(&pose.femoral_to_spacer(pf))? - o;
            r.push(d.x);
            r.push(d.y);
        }
        Some(r)
    }

    /// [`Self::seated_residuals`] at `x`, and their forward differences in
    /// each of the three parameters: the seated fit's numeric Jacobian.
    fn seated_jacobian(
        &self,
        x: &[f64; 3],
        seated: f64,
        points_f: &[Vector3<f64>],
        observed: &[Vector2<f64>],
    ) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
        let r0 = self.seated_residuals(x, seated, points_f, observed)?;
        let steps = [0.05, 0.05, 0.02];
        let mut cols = Vec::with_capacity(3);
        for (i, h) in steps.iter().enumerate() {
            let mut xh = *x;
            xh[i] += h;
            let rh = self.seated_residuals(&xh, seated, points_f, observed)?;
            cols.push(
                rh.iter()
                    .zip(&r0)
                    .map(|(a, b)| (a - b) / h)
                    .collect::<Vec<_>>(),
            );
        }
        Some((r0, cols))
    }

    /// The covariance (px²) of where the seated pose `pose`, fitted to
    /// `points_f` weighed by `weights` (1/σ², px⁻²), projects `target`: the
    /// fit's parameter covariance `(JᵀWJ)⁻¹` carried through the projection's
    /// Jacobian. Three points of one condyle fix the seated pose loosely
    /// across the arc; this says how loosely, where a centre is judged by it.
    pub(super) fn seated_spread(
        &self,
        pose: &Pose,
        points_f: &[Vector3<f64>],
        weights: &[f64],
        target: &Vector3<f64>,
    ) -> Option<nalgebra::Matrix2<f64>> {
        let seated = pose.translation.z;
        let e = pose.euler();
        let x = [e.pitch, e.yaw, pose.translation.x];
        // against zero observations the residuals' derivatives are the
        // projections'
        let zeros = vec![Vector2::zeros(); points_f.len()];
        let (_, cols) = self.seated_jacobian(&x, seated, points_f, &zeros)?;
        let (_, at) = self.seated_jacobian(&x, seated, &[*target], &[Vector2::zeros()])?;
        let mut jtj = nalgebra::Matrix3::<f64>::zeros();
        let mut g = nalgebra::Matrix2x3::<f64>::zeros();
        for a in 0..3 {
            g[(0, a)] = at[a][0];
            g[(1, a)] = at[a][1];
            for b in 0..3 {
                jtj[(a, b)] = weights
                    .iter()
                    .enumerate()
                    .map(|(k, w)| {
                        let (u, v) = (2 * k, 2 * k + 1);
                        w * (cols[a][u] * cols[b][u] + cols[a][v] * cols[b][v])
                    })
                    .sum();
            }
        }
        let cov = jtj.try_inverse()?;
        Some(g * cov * g.transpose())
    }

    /// Nearest-blob assignment and pose fit, alternated until the assignment settles.
    fn icp(
        &self,
        start: Pose,
        blobs: &[Blob],
        cands: &[usize],
    ) -> Option<(Pose, Vec<(usize, usize)>)> {
        let mut pose = start;
        let mut prev: Vec<(usize, usize)> = Vec::new();
        for it in 0..8 {
            let gate = if it == 0 { 20.0 } else { 8.0 } * self.scale;
            let vis = Visibility::new(&pose, self.radius);
            let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
            for (mi, m) in self.models.iter().enumerate() {
                if !vis.faces(m.alpha, 0.0) {
                    continue;
                }
                let Some(p) = self.camera.project(&pose.femoral_to_spacer(&m.position_f)) else {
                    continue;
                };
                for &c in cands {
                    let d = (blobs[c].centroid - p).norm();
                    if d < gate {
                        pairs.push((d, c, mi));
                    }
                }
            }
            let assign = greedy_assignment(pairs);
            if assign.len() < 4 {
                return None;
            }
            let pts: Vec<_> = assign
                .iter()
                .map(|&(_, m)| self.models[m].position_f)
                .collect();
            let obs: Vec<_> = assign.iter().map(|&(c, _)| blobs[c].centroid).collect();
            let w = vec![1.0; pts.len()];
            let (p, _) = fit_pose(&self.camera, &pose, &pts, &obs, &w, 8)?;
            pose = p;
            if assign == prev {
                break;
            }
            prev = assign;
        }
        // trimmed: a match far off the fitted pose (a stray blob, or a marker whose
        // centre is ruined) is dropped and the pose refitted, while four remain
        for _ in 0..3 {
            if prev.len() <= 4 {
                break;
            }
            let worst = prev
                .iter()
                .enumerate()
                .filter_map(|(k, &(c, m))| {
                    let p = self
                        .camera
                        .project(&pose.femoral_to_spacer(&self.models[m].position_f))?;
                    Some((k, (blobs[c].centroid - p).norm()))
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let Some((k, r)) = worst else { break };
            if r < 3.0 * self.scale {
                break;
            }
            prev.remove(k);
            let pts: Vec<_> = prev
                .iter()
                .map(|&(_, m)| self.models[m].position_f)
                .collect();
            let obs: Vec<_> = prev.iter().map(|&(c, _)| blobs[c].centroid).collect();
            let w = vec![1.0; pts.len()];
            pose = fit_pose(&self.camera, &pose, &pts, &obs, &w, 8)?.0;
        }
        // the lens must be outside the cylinder, the component in front of it
        let lens = pose.spacer_to_femoral(&Vector3::zeros());
        if lens.y.hypot(lens.z) < self.radius * 1.05 || pose.translation.z <= 0.0 {
            return None;
        }
        Some((pose, prev))
    }

    /// The pose refitted to centres corrected by the footprint offsets of the
    /// current pose, `rounds` times.
    fn corrected_fit(
        &self,
        start: &Pose,
        assign: &[(usize, usize)],
        blobs: &[Blob],
        rounds: usize,
    ) -> Pose {
        let pts: Vec<_> = assign
            .iter()
            .map(|&(_, m)| self.models[m].position_f)
            .collect();
        let w = vec![1.0; pts.len()];
        let mut pose = *start;
        for _ in 0..rounds {
            let fps = self.footprints(&pose);
            let obs: Vec<_> = assign
                .iter()
                .map(|&(b, m)| match &fps[m] {
                    Some(fp) => blobs[b].centroid - (fp.centroid - fp.point),
                    None => blobs[b].centroid,
                })
                .collect();
            if let Some((p, _)) = fit_pose(&self.camera, &pose, &pts, &obs, &w, 6) {
                pose = p;
            }
        }
        pose
    }

    fn footprints(&self, pose: &Pose) -> Vec<Option<Footprint>> {
        let vis = Visibility::new(pose, self.radius);
        self.models
            .iter()
            .map(|m| footprint(&self.camera, pose, &vis, m))
            .collect()
    }

    /// χ²-like score of an assignment at its pose: centres against the predicted
    /// footprint centroids, measured areas against predicted ones, markers predicted
    /// whole in the valid image but not found, blobs left over.
    fn score(
        &self,
        pose: &Pose,
        assign: &[(usize, usize)],
        blobs: &[Blob],
        cands: &[usize],
        valid: &dyn Fn(f64, f64) -> bool,
    ) -> f64 {
        let cfg = &self.cfg;
        let fps = self.footprints(pose);
        let vis = Visibility::new(pose, self.radius);
        let sp2 = (cfg.position_sigma * self.scale).powi(2);
        let mut s = 0.0;
        let big = |fp: &Footprint| fp.minor_width() >= cfg.min_width_for_area * self.scale;
        // a blob no better explained than by "a stray blob where a marker was
        // missed" costs no more than that, so one badly measured blob cannot sink
        // the right assignment
        let cap = cfg.extra_cost + cfg.missing_cost;
        for &(c, m) in assign {
            let Some(fp) = &fps[m] else {
                return f64::INFINITY;
            };
            let b = &blobs[c];
            let unreliable = unmeasurable_fraction(fp, b) > MAX_UNMEASURABLE;
            let spread = if unreliable { 16.0 } else { 1.0 };
            let mut cost = (b.centroid - fp.centroid).norm_squared() / (sp2 * spread);
            if big(fp) && !unreliable {
                // shape: the half-level region against the predicted footprint, over
                // the pixels where the marker can be told from the metal
                let e = shape_error(fp, b);
                // relative to the best-fitting other marker kind at the same
                // place: what blur and shading do to every kind alike cancels
                let e_other = self.models[m]
                    .other_outlines_f
                    .iter()
                    .filter_map(|o| {
                        footprint_of_outline(&self.camera, pose, &vis, &self.models[m], o)
                    })
                    .map(|f| shape_error(&f, b))
                    .fold(f64::INFINITY, f64::min);
                let rel = (e * e - (e_other * e_other).min(e * e)).max(0.0);
                cost += rel / (cfg.shape_sigma * cfg.shape_sigma)
                    + e * e / (ABSOLUTE_SHAPE_SIGMA * ABSOLUTE_SHAPE_SIGMA);
            }
            if !vis.faces(self.models[m].alpha, 0.0) {
                cost += cfg.missing_cost;
            }
            s += cost.min(cap);
        }
        let min_area = cfg.blobs.min_pixels * self.scale * self.scale * 2.0;
        for (m, fp) in fps.iter().enumerate() {
            if assign.iter().any(|&(_, m2)| m2 == m) {
                continue;
            }
            let Some(fp) = fp else { continue };
            if !fp.facing || fp.area < min_area || fp.minor_width() < 1.5 * self.scale {
                continue;
            }
            // the predicted footprint and a margin round it must be valid image
            let (du, dv) = (
                2.0 * fp.cov[(0, 0)].sqrt() + 3.0,
                2.0 * fp.cov[(1, 1)].sqrt() + 3.0,
            );
            let c = fp.centroid;
            let inside = [(0.0, 0.0), (du, 0.0), (-du, 0.0), (0.0, dv), (0.0, -dv)]
                .iter()
                .all(|&(a, b)| valid(c.x + a, c.y + b));
            if inside {
                // a sliver may well go undetected; a marker seen broad must not
                let w = fp.minor_width() / self.scale;
                s += cfg.missing_cost * ((w - 3.0) / 5.0).clamp(0.0, 1.0);
            }
        }
        let extra = cands.len() - assign.len();
        s + extra as f64 * cfg.extra_cost
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;

    /// The spread of a seated prediction is the scatter of the predictions that
    /// refits of noisy centres give: three centres of one condyle, σ 0.3 px,
    /// predicting the other condyle's marker of the middle pair, 400 noise draws.
    #[test]
    fn the_seated_spread_is_the_scatter_of_refitted_predictions() {
        let profile = Profile::reference();
        let camera = profile.camera(240, 240).unwrap();
        let id = Identifier::new(&profile, &camera, &DetectConfig::default());
        let pose = Pose::from_setting(30.0, 5.0, 2.0, profile.platform.seated_height_mm);
        let project = |p: &Pose, pf: &Vector3<f64>| camera.project(&p.femoral_to_spacer(pf));
        let seen = |pair: u8, right: bool| {
            id.models
                .iter()
                .find(|m| m.id.pair == pair && m.id.right == right)
                .map(|m| m.position_f)
                .filter(|pf| project(&pose, pf).is_some())
                .unwrap()
        };
        let points_f = [seen(1, false), seen(2, false), seen(3, false)];
        let target = seen(2, true);
        let sigma = 0.3;
        let truth: Vec<Vector2<f64>> = points_f
            .iter()
            .map(|pf| project(&pose, pf).unwrap())
            .collect();
        let spread = id
            .seated_spread(&pose, &points_f, &[1.0 / (sigma * sigma); 3], &target)
            .unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut predictions = Vec::new();
        for _ in 0..400 {
            let noisy: Vec<Vector2<f64>> = truth
                .iter()
                .map(|t| {
                    t + Vector2::new(
                        rng.sample::<f64, _>(StandardNormal),
                        rng.sample::<f64, _>(StandardNormal),
                    ) * sigma
                })
                .collect();
            let (fitted, _) = id.fit_seated(&pose, &points_f, &noisy).unwrap();
            predictions.push(project(&fitted, &target).unwrap());
        }
        let mean = predictions.iter().sum::<Vector2<f64>>() / predictions.len() as f64;
        let scatter = predictions
            .iter()
            .map(|p| (p - mean) * (p - mean).transpose())
            .sum::<nalgebra::Matrix2<f64>>()
            / (predictions.len() - 1) as f64;
        let ratio = spread.trace() / scatter.trace();
        assert!(
            (0.8..1.25).contains(&ratio),
            "spread {spread:?} against scatter {scatter:?} (ratio {ratio:.2})"
        );
        // and it is no small number next to the centres' own σ: three
        // centres of one condyle fix the far condyle loosely
        assert!(spread.trace().sqrt() > sigma, "{spread:?}");
    }
}
