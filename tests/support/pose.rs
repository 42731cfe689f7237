//! Synthetic frames shared by the pose tests: exact projections of the control points
//! that face the camera and fall inside the image.
#![allow(dead_code)]

use kneebench::camera::Camera;
use kneebench::geometry::{Pose, rotation_from_euler};
use kneebench::pose::ImagePoint;
use kneebench::profile::Profile;
use nalgebra::{Vector2, Vector3};
use rand::Rng;

/// The points of `pose` a camera sees: facing it (the surface normal towards the camera)
/// and projecting inside the image, exact.
pub fn visible_points(
    profile: &Profile,
    camera: &Camera,
    pose: &Pose,
    sigma_px: f64,
) -> Vec<ImagePoint> {
    profile
        .control_points()
        .iter()
        .filter_map(|c| {
            let p = pose.femoral_to_spacer(&c.position_f);
            let normal_f = Vector3::new(0.0, c.alpha.sin(), -c.alpha.cos());
            let normal_c = pose.rotation.transpose() * normal_f;
            // facing within 75° of the line of sight, like a marker that images
            if normal_c.dot(&(-p)) <= p.norm() * 75f64.to_radians().cos() {
                return None;
            }
            let uv = camera.project(&p)?;
            let inside = uv.x > 2.0
                && uv.y > 2.0
                && uv.x < f64::from(camera.width) - 3.0
                && uv.y < f64::from(camera.height) - 3.0;
            inside.then_some(ImagePoint {
                id: c.id,
                uv,
                sigma_px,
                cov_px: None,
                footprint_width_px: None,
            })
        })
        .collect()
}

/// A random pose in the reference sweep range, with small roll and off-grid t_y, t_z.
pub fn random_pose(rng: &mut impl Rng) -> Pose {
    let pitch: f64 = rng.random_range(0.0..90.0);
    let yaw: f64 = rng.random_range(-15.0..15.0);
    let roll: f64 = rng.random_range(-3.0..3.0);
    Pose {
        rotation: rotation_from_euler(pitch.to_radians(), yaw.to_radians(), roll.to_radians()),
        translation: Vector3::new(
            rng.random_range(-15.0..15.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(35.0..39.0),
        ),
    }
}

/// Number of whole pairs among the points.
pub fn whole_pairs(points: &[ImagePoint]) -> usize {
    (1..=5u8)
        .filter(|&k| points.iter().filter(|p| p.id.pair == k).count() == 2)
        .count()
}

/// Adds Gaussian noise of σ to each coordinate.
pub fn with_noise(points: &[ImagePoint], sigma: f64, rng: &mut impl Rng) -> Vec<ImagePoint> {
    let normal = rand_distr::Normal::new(0.0, sigma).unwrap();
    points
        .iter()
        .map(|p| ImagePoint {
            uv: p.uv + Vector2::new(rng.sample(normal), rng.sample(normal)),
            sigma_px: sigma,
            cov_px: None,
            footprint_width_px: None,
            ..*p
        })
        .collect()
}

/// Largest angle difference in degrees (pitch, yaw, roll) and translation difference in mm.
pub fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    let (ea, eb) = (a.euler(), b.euler());
    let ang = (ea.pitch - eb.pitch)
        .abs()
        .max((ea.yaw - eb.yaw).abs())
        .max((ea.roll - eb.roll).abs());
    (ang, (a.translation - b.translation).amax())
}
