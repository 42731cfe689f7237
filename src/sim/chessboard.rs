//! Chessboard views through a known camera, for testing the camera calibration.
//!
//! Every pixel is split into `n × n` sub-pixels; each sub-pixel's ray
//! ([`Camera::unproject`], either lens model) is cut with the board's plane and takes the
//! colour of the square it hits, and the pixel is their mean (antialiasing, so edges and
//! corners keep their sub-pixel position). The board has a white margin one square wide,
//! so its outline makes no X-junctions; beyond lies a grey background, and outside the
//! lens's image circle the sensor is dark. Optional blur, vignetting (by the angle from
//! the axis) and read noise follow. The rays depend only on the camera, so a
//! [`ChessboardRenderer`] computes them once for any number of views.

use nalgebra::{Matrix3, Rotation3, Unit, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::calibrate::{Board, BoardPose};
use crate::camera::{Camera, Distortion};

/// How a view looks besides its geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChessboardLook {
    /// Gaussian blur σ, px (0: none)
    pub blur_px: f64,
    /// read noise σ, 8-bit levels (0: none)
    pub noise: f64,
    /// brightness lost at 70° from the axis, 0–1
    pub vignetting: f64,
    /// grey level of the black squares
    pub black: f64,
    /// grey level of the white squares and the margin
    pub white: f64,
    /// grey level of what lies around the board
    pub background: f64,
    /// seed of the noise
    pub seed: u64,
}

impl ChessboardLook {
    /// Sharp, noise-free, evenly lit.
    #[must_use]
    pub fn clean() -> Self {
        Self {
            blur_px: 0.0,
            noise: 0.0,
            vignetting: 0.0,
            black: 25.0,
            white: 225.0,
            background: 110.0,
            seed: 1,
        }
    }

    /// Like a real bench: some defocus, vignetting and noise.
    #[must_use]
    pub fn bench() -> Self {
        Self {
            blur_px: 0.7,
            noise: 2.0,
            vignetting: 0.4,
            ..Self::clean()
        }
    }
}

/// Renders chessboard views through one camera.
#[derive(Debug, Clone)]
pub struct ChessboardRenderer {
    camera: Camera,
    supersample: usize,
    /// unit rays per sub-pixel, row-major over (v, sub-v, u, sub-u); `None` outside the
    /// image circle
    rays: Vec<Option<[f32; 3]>>,
}

impl ChessboardRenderer {
    /// Precomputes the rays of `supersample²` sub-pixels per pixel (1 to 8).
    #[must_use]
    pub fn new(camera: &Camera, supersample: usize) -> Self {
        let n = supersample.clamp(1, 8);
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut rays = Vec::with_capacity(w * h * n * n);
        for v in 0..h {
            for sv in 0..n {
                let y = v as f64 + (sv as f64 + 0.5) / n as f64 - 0.5;
                for u in 0..w {
                    for su in 0..n {
                        let x = u as f64 + (su as f64 + 0.5) / n as f64 - 0.5;
                        rays.push(
                            camera
                                .unproject(x, y)
                                .map(|r| [r.x as f32, r.y as f32, r.z as f32]),
                        );
                    }
                }
            }
        }
        Self {
            camera: *camera,
            supersample: n,
            rays,
        }
    }

    /// The camera.
    #[must_use]
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// One view, as 8-bit grey levels, row-major.
    #[must_use]
    pub fn render(&self, board: &Board, pose: &BoardPose, look: &ChessboardLook) -> Vec<u8> {
        let n = self.supersample;
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let normal = pose.rotation.column(2).into_owned();
        let plane_d = normal.dot(&pose.translation);
        let rt = pose.rotation.transpose();
        let s = board.square_mm;
        let (x_lo, x_hi) = (-s, board.cols as f64 * s);
        let (y_lo, y_hi) = (-s, board.rows as f64 * s);
        let colour = |ray: &[f32; 3]| -> f64 {
            let d = Vector3::new(f64::from(ray[0]), f64::from(ray[1]), f64::from(ray[2]));
            let den = normal.dot(&d);
            if den.abs() < 1e-12 {
                return look.background;
            }
            let lambda = plane_d / den;
            if lambda <= 0.0 {
                return look.background;
            }
            let p = rt * (d * lambda - pose.translation);
            if p.x < x_lo - s || p.x > x_hi + s || p.y < y_lo - s || p.y > y_hi + s {
                look.background
            } else if p.x < x_lo || p.x > x_hi || p.y < y_lo || p.y > y_hi {
                look.white // the margin
            } else {
                let q = (p.x / s).floor() as i64 + (p.y / s).floor() as i64;
                if q.rem_euclid(2) == 1 {
                    look.black
                } else {
                    look.white
                }
            }
        };
        let mut img = vec![0f64; w * h];
        let inv = 1.0 / (n * n) as f64;
        for v in 0..h {
            for u in 0..w {
                let mut sum = 0.0;
                for sv in 0..n {
                    let row = ((v * n + sv) * w + u) * n;
                    for r in &self.rays[row..row + n] {
                        sum += r.as_ref().map_or(0.0, colour);
                    }
                }
                img[v * w + u] = sum * inv;
            }
        }
        if look.blur_px > 0.0 {
            gaussian_blur(&mut img, w, h, look.blur_px);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(look.seed);
        let edge = 70f64.to_radians();
        img.iter()
            .enumerate()
            .map(|(i, &g)| {
                let mut g = g;
                if look.vignetting > 0.0 {
                    let ray = self.rays[((i / w) * n * w + i % w) * n];
                    if let Some(r) = ray {
                        let t = f64::from(r[2]).clamp(-1.0, 1.0).acos() / edge;
                        g *= (1.0 - look.vignetting * t * t).max(0.0);
                    }
                }
                if look.noise > 0.0 {
                    g += rng.sample::<f64, _>(StandardNormal) * look.noise;
                }
                g.round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }
}

/// Separable Gaussian, edges clamped.
fn gaussian_blur(img: &mut [f64], w: usize, h: usize, sigma: f64) {
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = k.iter().sum();
    let k: Vec<f64> = k.iter().map(|x| x / sum).collect();
    let mut tmp = vec![0.0; img.len()];
    blur_pass(img, &mut tmp, (w, h), &k, (1, 0));
    blur_pass(&tmp, img, (w, h), &k, (0, 1));
}

/// One pass of the centred kernel `k` along `(dx, dy)` from `src` into `dst`, edges
/// clamped.
fn blur_pass(
    src: &[f64],
    dst: &mut [f64],
    (w, h): (usize, usize),
    k: &[f64],
    (dx, dy): (isize, isize),
) {
    let r = (k.len() / 2) as isize;
    for y in 0..h {
        for x in 0..w {
            let mut a = 0.0;
            for (o, kv) in k.iter().enumerate() {
                let d = o as isize - r;
                let xx = (x as isize + d * dx).clamp(0, w as isize - 1) as usize;
                let yy = (y as isize + d * dy).clamp(0, h as isize - 1) as usize;
                a += kv * src[yy * w + xx];
            }
            dst[y * w + x] = a;
        }
    }
}

/// The true image positions of the board's inner corners (row-major), `None` where a
/// corner does not project.
#[must_use]
pub fn true_corners(camera: &Camera, board: &Board, pose: &BoardPose) -> Vec<Option<Vector2<f64>>> {
    board
        .corners()
        .iter()
        .map(|p| camera.project(&pose.apply(p)))
        .collect()
}

/// `count` views of the board that a careful engineer would take: near and far, tilted up
/// to about 50°, turned in its plane, and spread over the field of view out to the
/// wide-angle edge. Every corner lies at least `margin` px inside the image (and, for
/// Kannala-Brandt, within 68° of the axis), squares are at least 6 px. Deterministic by
/// seed; fewer views come back if the board cannot be placed (too big or too small).
#[must_use]
pub fn survey_views(camera: &Camera, board: &Board, count: usize, seed: u64) -> Vec<BoardPose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let margin = 0.04 * w.min(h) + 3.0;
    let s = board.square_mm;
    let centre = Vector3::new(
        (board.cols - 1) as f64 * s / 2.0,
        (board.rows - 1) as f64 * s / 2.0,
        0.0,
    );
    let half_diag = ((board.cols + 1) as f64 * s).hypot((board.rows + 1) as f64 * s) / 2.0;
    let max_off_axis: f64 = match camera.distortion {
        Distortion::KannalaBrandt(_) => 62f64.to_radians(),
        Distortion::BrownConrady { .. } => 30f64.to_radians(),
    };
    let max_theta = 68f64.to_radians();
    let mut out = Vec::with_capacity(count);
    let mut attempts = 0;
    while out.len() < count && attempts < 20_000 {
        attempts += 1;
        // the first views look straight on from the centre, then ever further out
        let reach = ((out.len() as f64 + 1.0) / count as f64).min(1.0);
        let off = max_off_axis * reach * rng.random_range(0.3..1.0f64);
        let az = rng.random_range(0.0..std::f64::consts::TAU);
        let dir = Vector3::new(off.sin() * az.cos(), off.sin() * az.sin(), off.cos());
        // the board's half diagonal spans 20–45° seen from the camera
        let span = rng.random_range(20f64..45.0).to_radians();
        let dist = half_diag / span.tan();
        // board z along the line of sight (its front faces the camera), then tilted
        let base =
            Rotation3::rotation_between(&Vector3::z(), &dir).unwrap_or_else(Rotation3::identity);
        let tilt_axis = Unit::new_normalize(Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            0.0,
        ));
        let tilt =
            Rotation3::from_axis_angle(&tilt_axis, rng.random_range(5f64..50.0).to_radians());
        let spin = Rotation3::from_axis_angle(&Vector3::z_axis(), rng.random_range(-0.6..0.6));
        let rotation: Matrix3<f64> = (base * tilt * spin).into_inner();
        let pose = BoardPose {
            rotation,
            translation: dir * dist - rotation * centre,
        };
        if view_is_usable(camera, board, &pose, margin, max_theta) {
            out.push(pose);
        }
    }
    out
}

fn view_is_usable(
    camera: &Camera,
    board: &Board,
    pose: &BoardPose,
    margin: f64,
    max_theta: f64,
) -> bool {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let pts = true_corners(camera, board, pose);
    let mut all = Vec::with_capacity(pts.len());
    for (p, c) in pts.iter().zip(board.corners()) {
        let Some(p) = p else { return false };
        let pc = pose.apply(&c);
        if pc.z <= 0.0 || (pc.xy().norm() / pc.z).atan() > max_theta {
            return false;
        }
        if p.x < margin || p.y < margin || p.x > w - 1.0 - margin || p.y > h - 1.0 - margin {
            return false;
        }
        all.push(*p);
    }
    // the board must face the camera and no square may shrink below 6 px
    for j in 0..board.rows {
        for i in 0..board.cols {
            let p = all[j * board.cols + i];
            if i + 1 < board.cols && (all[j * board.cols + i + 1] - p).norm() < 6.0 {
                return false;
            }
            if j + 1 < board.rows && (all[(j + 1) * board.cols + i] - p).norm() < 6.0 {
                return false;
            }
        }
    }
    pose.rotation.column(2).dot(&pose.translation) > 0.0
}

/// The cameras the calibration tests recover: the reference spacer's Kannala-Brandt lens
/// (140°) with its principal point and focal lengths moved off the nominal values, or a
/// narrower Brown-Conrady lens with strong barrel distortion and some tangential terms.
#[must_use]
pub fn test_camera(kannala_brandt: bool, resolution: u32) -> Camera {
    let s = f64::from(resolution) / 240.0;
    if kannala_brandt {
        Camera {
            width: resolution,
            height: resolution,
            fx: 97.3 * s,
            fy: 96.1 * s,
            cx: 121.4 * s,
            cy: 117.8 * s,
            distortion: Distortion::KannalaBrandt([-0.012, 0.0025, -0.0004, 0.0]),
        }
    } else {
        Camera {
            width: resolution,
            height: resolution,
            fx: 152.0 * s,
            fy: 150.4 * s,
            cx: 121.9 * s,
            cy: 117.3 * s,
            distortion: Distortion::BrownConrady {
                k1: -0.28,
                k2: 0.1,
                p1: 0.0008,
                p2: -0.0006,
                k3: -0.015,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_fit_and_corners_sit_on_the_squares() {
        let cam = test_camera(true, 240);
        let board = Board::parse("7x5", 6.0).unwrap();
        let views = survey_views(&cam, &board, 6, 3);
        assert_eq!(views.len(), 6);
        let r = ChessboardRenderer::new(&cam, 2);
        let img = r.render(&board, &views[0], &ChessboardLook::clean());
        // around a corner the four squares alternate: the square to the (+, +) side of
        // corner (i, j) is black when i + j is odd, its two neighbours white
        let s = board.square_mm;
        let at = |x: f64, y: f64| {
            let p = cam
                .project(&views[0].apply(&Vector3::new(x, y, 0.0)))
                .unwrap();
            img[p.y.round() as usize * 240 + p.x.round() as usize]
        };
        let (i, j) = (2.0, 1.0);
        let (c, d) = (i * s, j * s);
        let q = 0.4 * s;
        let (pp, mm, pm, mp) = (
            at(c + q, d + q),
            at(c - q, d - q),
            at(c + q, d - q),
            at(c - q, d + q),
        );
        assert_eq!((pp, mm, pm, mp), (25, 25, 225, 225));
        // the margin is white, what lies beyond it grey
        assert_eq!(at(-1.5 * s, d), 225);
        assert_eq!(at(-2.5 * s, d), 110);
        // outside the 140° image circle the sensor is dark
        assert_eq!(img[0], 0);
    }
}
