//! The femoral component as the detector models it: each printed marker's outline on
//! the condylar cylinder, its projected footprint for a candidate pose, and a small
//! Gauss-Newton pose fit over the six pose parameters.
//!
//! Written here rather than borrowed from the simulator (which the detector must not
//! depend on): the markers' geometry is the spec's (`reference-device.md` §3), read
//! from the profile.

use nalgebra::{Matrix2, Matrix3, Matrix6, Rotation3, Vector2, Vector3, Vector6};

use crate::camera::Camera;
use crate::geometry::Pose;
use crate::profile::{ControlPointId, MarkerShape, Profile};

/// One printed marker in surface coordinates `(x, s = R α)`.
#[derive(Debug, Clone)]
pub(crate) struct MarkerModel {
    pub(crate) id: ControlPointId,
    /// control point (marker centre / triangle centroid) in F, mm
    pub(crate) position_f: Vector3<f64>,
    /// arc angle of the centre, rad
    pub(crate) alpha: f64,
    /// outline points in F, counter-clockwise in `(x, s)`, mm
    pub(crate) outline_f: Vec<Vector3<f64>>,
    /// arc half-extent of the marker, rad (for the facing test)
    pub(crate) half_arc: f64,
    /// the outlines in F of the layout's *other* marker kinds (shape and size),
    /// centred on this control point: what this marker would look like were it
    /// another. Scoring a blob's shape against these as well as against its own
    /// cancels what every kind shares at that place (blur, shading, the view's
    /// foreshortening), so the shape evidence is relative, as identity is.
    pub(crate) other_outlines_f: Vec<Vec<Vector3<f64>>>,
    /// index of this marker's kind (shape and size) among the layout's kinds
    pub(crate) kind: usize,
}

/// The projected footprint of one marker for one pose: the moments of the image
/// region bounded by the projected outline (Green's theorem on the polygon).
#[derive(Debug, Clone)]
pub(crate) struct Footprint {
    /// px²
    pub(crate) area: f64,
    /// area centroid, px
    pub(crate) centroid: Vector2<f64>,
    /// central second moments / area, px²
    pub(crate) cov: Matrix2<f64>,
    /// the control point's projection, px
    pub(crate) point: Vector2<f64>,
    /// every outline point faces the camera
    pub(crate) facing: bool,
    /// the projected outline, px
    pub(crate) outline: Vec<Vector2<f64>>,
}

impl Footprint {
    /// Width across the footprint's narrowest direction, px (≈ 4σ_minor for a
    /// uniform disc; used to decide whether its area can be measured).
    pub(crate) fn minor_width(&self) -> f64 {
        let e = self.cov.symmetric_eigenvalues();
        4.0 * e.min().max(0.0).sqrt()
    }
}

impl MarkerModel {
    pub(crate) fn from_profile(profile: &Profile) -> Vec<Self> {
        let r = profile.femoral.condyle_radius_mm;
        let points = profile.control_points();
        let mut kinds: Vec<(MarkerShape, f64)> = Vec::new();
        for cp in &points {
            if !kinds.contains(&(cp.marker, cp.size_mm)) {
                kinds.push((cp.marker, cp.size_mm));
            }
        }
        points
            .iter()
            .map(|cp| {
                let (x0, s0) = (cp.position_f.x, r * cp.alpha);
                let wrap = |outline_s: &[(f64, f64)]| -> Vec<Vector3<f64>> {
                    outline_s
                        .iter()
                        .map(|&(dx, ds)| {
                            let a = (s0 + ds) / r;
                            Vector3::new(x0 + dx, r * a.sin(), -r * a.cos())
                        })
                        .collect()
                };
                let outline_s = outline(cp.marker, cp.size_mm, 12);
                let half_arc = outline_s.iter().map(|p| p.1.abs()).fold(0.0f64, f64::max) / r;
                let other_outlines_f = kinds
                    .iter()
                    .filter(|&&k| k != (cp.marker, cp.size_mm))
                    .map(|&(shape, size)| wrap(&outline(shape, size, 12)))
                    .collect();
                Self {
                    id: cp.id,
                    position_f: cp.position_f,
                    alpha: cp.alpha,
                    outline_f: wrap(&outline_s),
                    half_arc,
                    other_outlines_f,
                    kind: kinds
                        .iter()
                        .position(|&k| k == (cp.marker, cp.size_mm))
                        .unwrap_or(0),
                }
            })
            .collect()
    }
}

/// Outline offsets from the centre `(dx, ds)` in mm, counter-clockwise.
fn outline(shape: MarkerShape, size: f64, per_side: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut polygon = |corners: &[(f64, f64)]| {
        for k in 0..corners.len() {
            let (a, b) = (corners[k], corners[(k + 1) % corners.len()]);
            for i in 0..per_side {
                let t = i as f64 / per_side as f64;
                out.push((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
            }
        }
    };
    match shape {
        MarkerShape::Round => {
            let m = 4 * per_side;
            for i in 0..m {
                let t = std::f64::consts::TAU * i as f64 / m as f64;
                out.push((size / 2.0 * t.cos(), size / 2.0 * t.sin()));
            }
        }
        MarkerShape::Square => {
            let h = size / 2.0;
            polygon(&[(-h, -h), (h, -h), (h, h), (-h, h)]);
        }
        MarkerShape::Triangle => {
            // equilateral, centroid at the origin, apex towards +s (increasing α)
            let ht = size * 3f64.sqrt() / 2.0;
            let a = size / 2.0;
            polygon(&[(-a, -ht / 3.0), (a, -ht / 3.0), (0.0, 2.0 * ht / 3.0)]);
        }
    }
    out
}

/// The lens seen from F: arc angle and half-angle of the surface that faces it.
pub(crate) struct Visibility {
    alpha_c: f64,
    half_angle: f64,
}

impl Visibility {
    pub(crate) fn new(pose: &Pose, radius: f64) -> Self {
        let lens = pose.spacer_to_femoral(&Vector3::zeros());
        let d = lens.y.hypot(lens.z);
        Self {
            alpha_c: lens.y.atan2(-lens.z),
            half_angle: if d > radius { (radius / d).acos() } else { 0.0 },
        }
    }

    /// Whether arc angle `alpha ± half` faces the lens entirely.
    pub(crate) fn faces(&self, alpha: f64, half: f64) -> bool {
        let mut da = (alpha - self.alpha_c).rem_euclid(std::f64::consts::TAU);
        if da > std::f64::consts::PI {
            da -= std::f64::consts::TAU;
        }
        da.abs() + half < self.half_angle
    }
}

/// `(area, centroid, central second moments / area, [μ30, μ21, μ12, μ03] / area)`.
pub(crate) type PolygonMoments = (f64, Vector2<f64>, Matrix2<f64>, [f64; 4]);

/// Area, centroid, and central second and third moments (per unit area) of a
/// polygon, by Green's theorem over its edges; `None` for a degenerate polygon.
pub(crate) fn polygon_moments(pts: &[Vector2<f64>]) -> Option<PolygonMoments> {
    let n = pts.len();
    if n < 3 {
        return None;
    }
    let o = pts[0];
    let (mut a2, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for k in 0..n {
        let (p, q) = (pts[k] - o, pts[(k + 1) % n] - o);
        let c = p.x * q.y - q.x * p.y;
        a2 += c;
        cx += (p.x + q.x) * c;
        cy += (p.y + q.y) * c;
    }
    if a2.abs() < 1e-9 {
        return None;
    }
    let area = a2 / 2.0;
    let centroid = o + Vector2::new(cx / (6.0 * area), cy / (6.0 * area));
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    let (mut s30, mut s21, mut s12, mut s03) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..n {
        let (p, q) = (pts[k] - centroid, pts[(k + 1) % n] - centroid);
        let (x0, y0, x1, y1) = (p.x, p.y, q.x, q.y);
        let c = x0 * y1 - x1 * y0;
        sxx += (x0 * x0 + x0 * x1 + x1 * x1) * c;
        syy += (y0 * y0 + y0 * y1 + y1 * y1) * c;
        sxy += (x0 * y1 + 2.0 * x0 * y0 + 2.0 * x1 * y1 + x1 * y0) * c;
        s30 += (x0 * x0 * x0 + x0 * x0 * x1 + x0 * x1 * x1 + x1 * x1 * x1) * c;
        s03 += (y0 * y0 * y0 + y0 * y0 * y1 + y0 * y1 * y1 + y1 * y1 * y1) * c;
        s21 +=
            (x0 * x0 * (3.0 * y0 + y1) + 2.0 * x0 * x1 * (y0 + y1) + x1 * x1 * (y0 + 3.0 * y1)) * c;
        s12 +=
            (y0 * y0 * (3.0 * x0 + x1) + 2.0 * y0 * y1 * (x0 + x1) + y1 * y1 * (x0 + 3.0 * x1)) * c;
    }
    let cov = Matrix2::new(sxx / 12.0, sxy / 24.0, sxy / 24.0, syy / 12.0) / area;
    let m3 = [
        s30 / 20.0 / area,
        s21 / 60.0 / area,
        s12 / 60.0 / area,
        s03 / 20.0 / area,
    ];
    Some((area.abs(), centroid, cov, m3))
}

/// The footprint of a marker for a pose, `None` if any of it is behind the lens.
pub(crate) fn footprint(
    camera: &Camera,
    pose: &Pose,
    vis: &Visibility,
    m: &MarkerModel,
) -> Option<Footprint> {
    footprint_of_outline(camera, pose, vis, m, &m.outline_f)
}

/// The footprint `outline_f` (an outline in F centred on `m`'s control point)
/// projects to for a pose.
pub(crate) fn footprint_of_outline(
    camera: &Camera,
    pose: &Pose,
    vis: &Visibility,
    m: &MarkerModel,
    outline_f: &[Vector3<f64>],
) -> Option<Footprint> {
    let point = camera.project(&pose.femoral_to_spacer(&m.position_f))?;
    let rt = pose.rotation.transpose();
    let mut pts = Vec::with_capacity(outline_f.len());
    for pf in outline_f {
        pts.push(camera.project(&(rt * pf + pose.translation))?);
    }
    let (area, centroid, cov, _) = polygon_moments(&pts)?;
    Some(Footprint {
        area,
        centroid,
        cov,
        point,
        facing: vis.faces(m.alpha, m.half_arc),
        outline: pts,
    })
}

impl Footprint {
    /// How many of the pixels `(u, v)` given (sorted by row) have their centre inside
    /// the footprint, and how many pixel centres the footprint holds: scanline
    /// crossings of the outline, one row at a time.
    /// Length of the projected outline, px.
    pub(crate) fn perimeter(&self) -> f64 {
        let n = self.outline.len();
        (0..n)
            .map(|i| (self.outline[(i + 1) % n] - self.outline[i]).norm())
            .sum()
    }

    pub(crate) fn overlap(&self, pixels: &[(u16, u16)]) -> (usize, usize) {
        let pts = &self.outline;
        let (vmin, vmax) = pts
            .iter()
            .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.y), a.1.max(p.y)));
        let mut inside_pred = 0usize;
        let mut hit = 0usize;
        let mut xs: Vec<f64> = Vec::with_capacity(8);
        let mut k = 0;
        let (v0, v1) = (vmin.ceil().max(0.0) as i64, vmax.floor() as i64);
        for v in v0..=v1 {
            row_crossings(pts, v as f64, &mut xs);
            for span in xs.chunks_exact(2) {
                inside_pred += (span[1].ceil() - span[0].ceil()).max(0.0) as usize;
            }
            while k < pixels.len() && i64::from(pixels[k].1) < v {
                k += 1;
            }
            while k < pixels.len() && i64::from(pixels[k].1) == v {
                let u = f64::from(pixels[k].0);
                if xs.chunks_exact(2).any(|s| s[0] <= u && u < s[1]) {
                    hit += 1;
                }
                k += 1;
            }
        }
        (hit, inside_pred)
    }
}

/// Where the horizontal line at `y` crosses the closed polygon `poly`, sorted by
/// x, into `out`: the spans between pairs are inside (the even-odd rule; a vertex
/// exactly on the line counts for the edge that leaves upwards).
pub(crate) fn row_crossings(poly: &[Vector2<f64>], y: f64, out: &mut Vec<f64>) {
    out.clear();
    let n = poly.len();
    for i in 0..n {
        let (p, q) = (poly[i], poly[(i + 1) % n]);
        if (p.y <= y) != (q.y <= y) {
            out.push(p.x + (y - p.y) * (q.x - p.x) / (q.y - p.y));
        }
    }
    out.sort_by(f64::total_cmp);
}

/// Whether `p` is inside the closed polygon `poly` (even-odd, as
/// [`row_crossings`]); `buf` is scratch.
pub(crate) fn contains(poly: &[Vector2<f64>], p: Vector2<f64>, buf: &mut Vec<f64>) -> bool {
    row_crossings(poly, p.y, buf);
    buf.iter().filter(|&&x| p.x < x).count() % 2 == 1
}

/// Gauss-Newton (Levenberg-damped) on the six pose parameters: a rotation increment
/// `ω` applied as `R_CFᵀ ← exp([ω]×) R_CFᵀ` and the translation `t_CF`, minimising
/// the weighted squared pixel residuals of `points_f` projected against `observed`.
/// Returns the pose and the weighted RMS residual, px.
pub(crate) fn fit_pose(
    camera: &Camera,
    start: &Pose,
    points_f: &[Vector3<f64>],
    observed: &[Vector2<f64>],
    weights: &[f64],
    iterations: usize,
) -> Option<(Pose, f64)> {
    if points_f.len() < 3 {
        return None;
    }
    let mut rt: Matrix3<f64> = start.rotation.transpose();
    let mut t = start.translation;
    let cost_of = |rt: &Matrix3<f64>, t: &Vector3<f64>| -> Option<f64> {
        let mut c = 0.0;
        for ((pf, o), w) in points_f.iter().zip(observed).zip(weights) {
            let uv = camera.project(&(rt * pf + t))?;
            c += w * (uv - o).norm_squared();
        }
        Some(c)
    };
    let mut cost = cost_of(&rt, &t)?;
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        for ((pf, o), &w) in points_f.iter().zip(observed).zip(weights) {
            let q = rt * pf;
            let (uv, jp) = camera.project_with_jacobian(&(q + t))?;
            // ∂p/∂ω = −[q]×, ∂p/∂t = I
            let skew = Matrix3::new(0.0, q.z, -q.y, -q.z, 0.0, q.x, q.y, -q.x, 0.0);
            let jw = jp * skew;
            let mut j = nalgebra::Matrix2x6::<f64>::zeros();
            j.fixed_view_mut::<2, 3>(0, 0).copy_from(&jw);
            j.fixed_view_mut::<2, 3>(0, 3).copy_from(&jp);
            let r = uv - o;
            h += j.transpose() * j * w;
            g += j.transpose() * r * w;
        }
        let mut improved = false;
        for _ in 0..6 {
            let mut hd = h;
            for k in 0..6 {
                hd[(k, k)] += lambda * (h[(k, k)] + 1e-9);
            }
            let Some(step) = hd.cholesky().map(|c| -c.solve(&g)) else {
                lambda *= 10.0;
                continue;
            };
            let w = Vector3::new(step[0], step[1], step[2]);
            let rt_new = Rotation3::new(w).matrix() * rt;
            let t_new = t + Vector3::new(step[3], step[4], step[5]);
            match cost_of(&rt_new, &t_new) {
                Some(c) if c <= cost => {
                    let small = step.norm() < 1e-9;
                    rt = rt_new;
                    t = t_new;
                    cost = c;
                    lambda = (lambda * 0.3).max(1e-7);
                    improved = !small;
                    break;
                }
                _ => lambda *= 10.0,
            }
        }
        if !improved {
            break;
        }
    }
    // re-orthonormalise (exp steps keep it orthonormal up to rounding)
    let rot = Rotation3::from_matrix(&rt.transpose()).into_inner();
    let wsum: f64 = weights.iter().sum();
    Some((
        Pose {
            rotation: rot,
            translation: t,
        },
        (cost / wsum.max(1e-12)).sqrt(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frontal_round_marker_footprint_is_about_a_disc() {
        let p = Profile::reference();
        let cam = p.camera(240, 240).unwrap();
        let pose = Pose::from_setting(0.0, 0.0, 0.0, 37.0);
        let models = MarkerModel::from_profile(&p);
        let m = models
            .iter()
            .find(|m| m.id.pair == 2 && !m.id.right)
            .unwrap();
        let vis = Visibility::new(&pose, 20.0);
        let f = footprint(&cam, &pose, &vis, m).unwrap();
        assert!(f.facing);
        // 5 mm at 17 mm from the lens, ~96 px per unit tangent, a bit off-axis
        let d = 2.0 * (f.area / std::f64::consts::PI).sqrt();
        assert!(d > 15.0 && d < 35.0, "{d}");
        assert!((f.centroid - f.point).norm() < 1.5);
    }

    #[test]
    fn polygon_moments_of_a_unit_square_and_a_triangle() {
        let sq: Vec<_> = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]
            .iter()
            .map(|&(x, y)| Vector2::new(x, y))
            .collect();
        let (a, c, cov, m3) = polygon_moments(&sq).unwrap();
        assert!((a - 4.0).abs() < 1e-12 && (c - Vector2::new(1.0, 1.0)).norm() < 1e-12);
        // side 2: variance 4/12 on each axis, no correlation, no skew
        assert!((cov[(0, 0)] - 1.0 / 3.0).abs() < 1e-12 && cov[(0, 1)].abs() < 1e-12);
        assert!(m3.iter().all(|m| m.abs() < 1e-12));
        // right triangle (0,0) (1,0) (0,1): μ30 = ∫(x − 1/3)³ dA / A = 1/135
        let tri: Vec<_> = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]
            .iter()
            .map(|&(x, y)| Vector2::new(x, y))
            .collect();
        let (a, c, cov, m3) = polygon_moments(&tri).unwrap();
        assert!((a - 0.5).abs() < 1e-12 && (c.x - 1.0 / 3.0).abs() < 1e-12);
        assert!((cov[(0, 0)] - 1.0 / 18.0).abs() < 1e-12, "{}", cov[(0, 0)]);
        assert!((cov[(0, 1)] + 1.0 / 36.0).abs() < 1e-12, "{}", cov[(0, 1)]);
        assert!((m3[0] - 1.0 / 135.0).abs() < 1e-12, "{}", m3[0]);
        assert!((m3[3] - 1.0 / 135.0).abs() < 1e-12);
        // μ21 = ∫(x−1/3)²(y−1/3) dA / A = −1/270
        assert!((m3[1] + 1.0 / 270.0).abs() < 1e-12, "{}", m3[1]);
    }

    #[test]
    fn pose_fit_recovers_a_perturbed_pose() {
        let p = Profile::reference();
        let cam = p.camera(240, 240).unwrap();
        let truth = Pose::from_setting(40.0, 7.0, -4.0, 37.0);
        let pts: Vec<_> = p
            .control_points()
            .iter()
            .filter(|c| c.id.pair >= 2 && c.id.pair <= 4)
            .map(|c| c.position_f)
            .collect();
        let obs: Vec<_> = pts
            .iter()
            .map(|pf| cam.project(&truth.femoral_to_spacer(pf)).unwrap())
            .collect();
        let start = Pose::from_setting(30.0, 0.0, 0.0, 37.0);
        let (fit, rms) = fit_pose(&cam, &start, &pts, &obs, &vec![1.0; pts.len()], 50).unwrap();
        assert!(rms < 1e-6, "{rms}");
        let e = fit.euler();
        assert!(
            (e.pitch - 40.0).abs() < 1e-4 && (e.yaw - 7.0).abs() < 1e-4,
            "{e:?}"
        );
        assert!((fit.translation - truth.translation).norm() < 1e-4);
    }
}
