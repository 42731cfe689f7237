//! Ground truth for a pose: where each control point projects, and which pairs are
//! shown whole (`reference-device.md` §3).
//!
//! A point at arc angle `α` faces the camera while `|α − α_c| < acos(R / d)`, where
//! the camera origin, seen from the femoral frame, is at arc angle `α_c` and distance
//! `d` from the condylar axis. For a platform setting (`φ = 0`, `t = [tx, 0, 37]`)
//! that is the spec's `|α − θ| < acos(R / 37 mm)`; for any other pose it is the same
//! geometry (a tangent from the lens to the cylinder). A pair is *shown whole* when
//! both its markers face the camera — the centre by that test, and every point of
//! the printed outline too, so no marker is cut by the horizon — and every point of
//! both outlines projects
//! inside the lens's image circle and inside the image proper (rows 4 and up, with
//! a margin of one pixel from the image edge).

//!
//! Where a marker's image lies: the projected control point ([`PointTruth::pixel`])
//! is the image of the marker's centre, but the image's *area centroid* drifts from
//! it when the marker is seen obliquely or far off the axis (perspective
//! foreshortening across the marker, the cylinder's curvature, the fisheye's
//! compression), mostly towards the image centre: measured over the whole reference
//! grid, up to 1.6 px at 240² (3.1 px at 480²), as `reference-device.md` §3 says
//! ("up to about 1.5 px"). So a detector is judged against the rendered coverage's
//! centroid ([`crate::sim::render::Renderer::marker_coverage`]), which matches the
//! forward projection of the marker's outline to better than 0.1 px, and a pose
//! against the setting.

use nalgebra::{Vector2, Vector3};

use super::appearance::DEFAULT_IMAGE_CIRCLE_DEG;
use super::render::Marker;
use crate::camera::Camera;
use crate::geometry::Pose;
use crate::profile::{ControlPointId, Profile};
use crate::protocol::frame::FORCE_ROWS;

/// One control point for one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointTruth {
    /// which point
    pub id: ControlPointId,
    /// its position in C, mm
    pub position_c: Vector3<f64>,
    /// its projection with the camera model, px (`None` behind the lens)
    pub pixel: Option<Vector2<f64>>,
    /// its centre faces the camera (`|α − α_c| < acos(R / d)`, the spec's test)
    pub facing: bool,
    /// every point of its marker faces the camera (none is over the horizon)
    pub fully_facing: bool,
    /// its whole marker outline lies inside the image circle and the image proper
    pub in_image: bool,
    /// angle between the surface normal and the line of sight, degrees
    pub obliquity_deg: f64,
}

/// Ground truth of one pose.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    /// the ten points, in profile order (1L, 1R, 2L, …)
    pub points: Vec<PointTruth>,
    /// pair numbers shown whole, ascending
    pub pairs_shown_whole: Vec<u8>,
}

impl GroundTruth {
    /// The truth of one point.
    #[must_use]
    pub fn point(&self, id: ControlPointId) -> Option<&PointTruth> {
        self.points.iter().find(|p| p.id == id)
    }

    /// Whether pair `n` is shown whole.
    #[must_use]
    pub fn shown_whole(&self, pair: u8) -> bool {
        self.pairs_shown_whole.contains(&pair)
    }
}

/// The ground truth of a pose, with the default image circle
/// ([`DEFAULT_IMAGE_CIRCLE_DEG`], the one the renderer's presets use).
#[must_use]
pub fn ground_truth(profile: &Profile, camera: &Camera, pose: &Pose) -> GroundTruth {
    ground_truth_with_circle(profile, camera, pose, DEFAULT_IMAGE_CIRCLE_DEG)
}

/// [`ground_truth`] for a given image circle, degrees off axis.
#[must_use]
pub fn ground_truth_with_circle(
    profile: &Profile,
    camera: &Camera,
    pose: &Pose,
    circle_deg: f64,
) -> GroundTruth {
    let r = profile.femoral.condyle_radius_mm;
    // the lens (O_C) in F: C_F = R_CF (0 − t_CF)
    let lens_f = pose.spacer_to_femoral(&Vector3::zeros());
    let alpha_c = lens_f.y.atan2(-lens_f.z);
    let d = lens_f.y.hypot(lens_f.z);
    let half_angle = if d > r { (r / d).acos() } else { 0.0 };
    let cos_circle = circle_deg.to_radians().cos();
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let margin = 1.0;
    let inside = |p_c: &Vector3<f64>| -> bool {
        if p_c.z <= 0.0 || p_c.z / p_c.norm() <= cos_circle {
            return false;
        }
        camera.project(p_c).is_some_and(|uv| {
            uv.x >= -0.5 + margin
                && uv.x <= w - 0.5 - margin
                && uv.y >= FORCE_ROWS as f64 - 0.5 + margin
                && uv.y <= h - 0.5 - margin
        })
    };
    let on_surface = |x: f64, s: f64| {
        let a = s / r;
        Vector3::new(x, r * a.sin(), -r * a.cos())
    };
    let markers = Marker::from_profile(profile);
    let points: Vec<PointTruth> = profile
        .control_points()
        .iter()
        .zip(&markers)
        .map(|(cp, m)| {
            let position_c = pose.femoral_to_spacer(&cp.position_f);
            let mut da = (cp.alpha - alpha_c).rem_euclid(std::f64::consts::TAU);
            if da > std::f64::consts::PI {
                da -= std::f64::consts::TAU;
            }
            let facing = da.abs() < half_angle;
            let outline: Vec<Vector3<f64>> = m
                .outline(12)
                .iter()
                .map(|&(x, s)| on_surface(x, s))
                .collect();
            let in_image =
                inside(&position_c) && outline.iter().all(|p| inside(&pose.femoral_to_spacer(p)));
            let fully_facing = facing
                && outline
                    .iter()
                    .all(|p| Vector3::new(0.0, p.y, p.z).dot(&(lens_f - p)) > 0.0);
            let normal_f = Vector3::new(0.0, cp.position_f.y, cp.position_f.z) / r;
            let to_lens = (lens_f - cp.position_f).normalize();
            let obliquity_deg = normal_f.dot(&to_lens).clamp(-1.0, 1.0).acos().to_degrees();
            PointTruth {
                id: cp.id,
                position_c,
                pixel: camera.project(&position_c),
                facing,
                fully_facing,
                in_image,
                obliquity_deg,
            }
        })
        .collect();
    let mut pairs: Vec<u8> = profile.femoral.pair.iter().map(|p| p.number).collect();
    pairs.sort_unstable();
    pairs.retain(|&n| {
        let mut both = points.iter().filter(|p| p.id.pair == n);
        both.clone().count() == 2 && both.all(|p| p.fully_facing && p.in_image)
    });
    GroundTruth {
        points,
        pairs_shown_whole: pairs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn facing_matches_the_spec_formula_for_settings() {
        let p = Profile::reference();
        let cam = p.camera(240, 240).unwrap();
        let limit = (20.0f64 / 37.0).acos().to_degrees();
        for pitch in [0.0, 30.0, 60.0, 90.0] {
            let pose = Pose::from_setting(pitch, 10.0, -5.0, 37.0);
            let gt = ground_truth(&p, &cam, &pose);
            for pt in &gt.points {
                let alpha = p
                    .control_points()
                    .iter()
                    .find(|c| c.id == pt.id)
                    .unwrap()
                    .alpha
                    .to_degrees();
                assert_eq!(
                    pt.facing,
                    (alpha - pitch).abs() < limit,
                    "{} at pitch {pitch}",
                    pt.id
                );
            }
        }
    }

    #[test]
    fn every_grid_setting_shows_two_pairs_whole() {
        // reference-device.md §3: "Every setting of the sweep grid shows at least two
        // pairs whole."
        let p = Profile::reference();
        for res in [240, 480] {
            let cam = p.camera(res, res).unwrap();
            for (pitch, yaw, tx) in p.sweep_grid() {
                let gt = ground_truth(&p, &cam, &Pose::from_setting(pitch, yaw, tx, 37.0));
                assert!(
                    gt.pairs_shown_whole.len() >= 2,
                    "{res}: p{pitch} y{yaw} t{tx}: {:?}",
                    gt.pairs_shown_whole
                );
            }
        }
    }
}
