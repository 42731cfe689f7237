//! The component's contours as the camera sees them at a pose: marker outlines,
//! the condyles' ends (the notch at `|x| = inner`, the outer ends at `|x| = outer`)
//! and the cylinder's occluding contours (its limbs), sampled at an even spacing
//! in the image, each sample with its image normal pointing from the dark side to
//! the bright one.
//!
//! Markers and ends are curves fixed on the component, kept as dense points (a
//! step finer than a pixel at the closest view); a pose's samples walk each
//! curve, stride ahead by the image spacing over the curve's image speed at the
//! last sample, and project only where they stop. A limb is not fixed: it is the
//! generator of the cylinder where the tangent plane passes through the lens, so
//! it moves over the surface as the lens moves. Its samples are placed at the
//! pose they are drawn at and then treated as fixed: moving along the surface at
//! the limb moves the image along the limb itself (the line of sight lies in the
//! tangent plane), so the normal residual's derivative is the same to first order.

use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};

use super::edges::Pixels;
use crate::camera::Camera;
use crate::femoral::{Component, Marker};
use crate::pose::refine::{Params, rotation_and_derivatives};
use crate::protocol::frame::FORCE_ROWS;

/// The arc from a limb towards the front whose chord orients the limb's normal.
const LIMB_CHORD_RAD: f64 = 0.1;

/// What a contour sample belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) enum Feature {
    /// the outline of marker `k` (index into [`Component::markers`])
    Marker(u8),
    /// a condyle's end at the notch (`|x| = inner`); `true` for `x > 0`
    Notch(bool),
    /// a condyle's outer end (`|x| = outer`)
    End(bool),
    /// an occluding contour of a condyle: `(x > 0, the limb at the larger α)`
    Limb(bool, bool),
}

impl Feature {
    /// Whether it belongs to the outline (everything but the markers): the part
    /// of the picture a pitch turn leaves unchanged.
    pub(crate) fn is_outline(self) -> bool {
        !matches!(self, Self::Marker(_))
    }
}

/// A point of a contour on the component, with the directions that orient it,
/// all in F.
#[derive(Debug, Clone, Copy)]
struct CurvePoint {
    /// on the component, mm
    at: Vector3<f64>,
    /// unit, along the curve
    along: Vector3<f64>,
    /// towards the bright side (outward from a marker, onto a condyle at an end)
    bright: Vector3<f64>,
    /// the surface's normal
    surface: Vector3<f64>,
}

/// A contour fixed on the component: points `step_mm` apart.
#[derive(Debug, Clone)]
struct Curve {
    feature: Feature,
    points: Vec<CurvePoint>,
    step_mm: f64,
}

/// One contour sample at one pose.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sample {
    pub(crate) feature: Feature,
    /// on the component, F, mm
    pub(crate) p_f: Vector3<f64>,
    /// its image, px
    pub(crate) uv: Vector2<f64>,
    /// unit image normal, from the dark side to the bright one
    pub(crate) normal: Vector2<f64>,
}

/// Where samples may go: the image proper, inside the lens's image circle.
#[derive(Debug, Clone)]
pub(crate) struct View {
    pub(crate) width: usize,
    pub(crate) height: usize,
    /// cosine of the usable field's half-angle (the image circle less a margin)
    pub(crate) cos_field: f64,
    /// margin from the image edge, px
    pub(crate) margin: f64,
}

impl View {
    /// Whether an image point (of the spacer-frame point `p_c`) is in the usable
    /// field.
    pub(crate) fn contains(&self, uv: &Vector2<f64>, p_c: &Vector3<f64>) -> bool {
        let m = self.margin;
        uv.x >= m
            && uv.y >= FORCE_ROWS as f64 + m
            && uv.x <= self.width as f64 - 1.0 - m
            && uv.y <= self.height as f64 - 1.0 - m
            && p_c.z > self.cos_field * p_c.norm()
    }
}

/// The lens seen from F: its position, and the arc angle and half-angle of the
/// surface facing it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Lens {
    pub(crate) o_f: Vector3<f64>,
    /// arc angle of the lens about `X_F`
    pub(crate) alpha: f64,
    /// half-angle of the arc facing the lens (`acos(R / d)`), 0 inside the cylinder
    pub(crate) half: f64,
}

impl Lens {
    pub(crate) fn new(rotation: &Matrix3<f64>, t: &Vector3<f64>, radius: f64) -> Self {
        let o_f = -(rotation * t);
        let d = o_f.y.hypot(o_f.z);
        Self {
            o_f,
            alpha: o_f.y.atan2(-o_f.z),
            half: if d > radius { (radius / d).acos() } else { 0.0 },
        }
    }
}

/// How a pose's contours are sampled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Sampling {
    /// samples about this far apart along each curve (never closer), px
    pub(crate) spacing_px: f64,
    /// markers and ends only where the surface faces the lens by this cosine
    pub(crate) min_facing: f64,
    pub(crate) which: Which,
}

/// What a frame is looked at with: the camera, its usable field, the
/// component's contours and the frame's pixels.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sight<'a> {
    pub(crate) camera: &'a Camera,
    pub(crate) view: &'a View,
    pub(crate) model: &'a ContourModel,
    pub(crate) px: Pixels<'a>,
}

impl Sight<'_> {
    /// The contour samples at pose `q` ([`ContourModel::samples`]).
    pub(crate) fn samples(&self, q: &Params, sampling: Sampling, out: &mut Vec<Sample>) {
        self.model.samples(self.camera, self.view, q, sampling, out);
    }
}

/// Which contours to sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Which {
    pub(crate) markers: bool,
    pub(crate) outline: bool,
}

impl Which {
    pub(crate) const ALL: Self = Self {
        markers: true,
        outline: true,
    };
    pub(crate) const OUTLINE: Self = Self {
        markers: false,
        outline: true,
    };
}

/// The contours of the component, precomputed in F.
#[derive(Debug, Clone)]
pub(crate) struct ContourModel {
    component: Component,
    /// marker outlines and condyle ends
    curves: Vec<Curve>,
    /// step along a limb, mm
    limb_step_mm: f64,
}

/// What a walk along one curve needs of the pose.
struct Walk<'a> {
    camera: &'a Camera,
    view: &'a View,
    rt: Matrix3<f64>,
    t: Vector3<f64>,
    lens: Lens,
    spacing_px: f64,
    min_facing: f64,
}

impl Walk<'_> {
    /// Samples one curve (`facing` false: no facing test, for the limbs).
    ///
    /// Each projection strides to where the image should have moved the
    /// spacing at the curve's image speed there, then, where it has moved
    /// less (the image speeding up), point by point until it has: samples are
    /// never closer than the spacing (denser contours measure no better;
    /// sparser ones lose accuracy on oblique views), and where the speed holds
    /// one projection places each. Points off the view are passed over at the
    /// last stride (a sample may be lost where the curve comes back into view).
    fn curve(
        &self,
        feature: Feature,
        points: &[CurvePoint],
        step_mm: f64,
        facing: bool,
        out: &mut Vec<Sample>,
    ) {
        let mut last: Option<Vector2<f64>> = None;
        let mut stride = 1;
        let mut i = 0;
        while i < points.len() {
            let cp = &points[i];
            if facing {
                let sight = self.lens.o_f - cp.at;
                if sight.dot(&cp.surface) < self.min_facing * sight.norm() {
                    last = None;
                    i += 1;
                    continue;
                }
            }
            let p_c = self.rt * cp.at + self.t;
            let projected = self
                .camera
                .project_with_jacobian_fused(&p_c)
                .filter(|(uv, _)| self.view.contains(uv, &p_c));
            let Some((uv, jp)) = projected else {
                last = None;
                i += stride;
                continue;
            };
            let tau = jp * (self.rt * cp.along);
            let speed = tau.norm() * step_mm;
            stride = if speed > 1e-9 {
                (self.spacing_px / speed).ceil().max(1.0) as usize
            } else {
                1
            };
            if last.is_some_and(|l| (uv - l).norm() < self.spacing_px) {
                i += 1;
                continue;
            }
            if let Some(normal) = image_normal(&tau, &(jp * (self.rt * cp.bright))) {
                last = Some(uv);
                out.push(Sample {
                    feature,
                    p_f: cp.at,
                    uv,
                    normal,
                });
            }
            i += stride;
        }
    }
}

impl ContourModel {
    /// The contours of `component`, points about `step_mm` apart on the component
    /// (fine enough for the closest view; the image spacing thins them).
    pub(crate) fn new(component: &Component, step_mm: f64) -> Self {
        let r = component.radius;
        let mut curves = Vec::new();
        for (k, m) in component.markers.iter().enumerate() {
            curves.push(marker_curve(
                component,
                m,
                Feature::Marker(k as u8),
                step_mm,
            ));
        }
        let n = ((std::f64::consts::TAU * r / step_mm).ceil() as usize).max(64);
        for (x, feature, towards) in [
            (-component.inner, Feature::Notch(false), -1.0),
            (component.inner, Feature::Notch(true), 1.0),
            (-component.outer, Feature::End(false), 1.0),
            (component.outer, Feature::End(true), -1.0),
        ] {
            let points = (0..n)
                .map(|i| {
                    let s =
                        r * (std::f64::consts::TAU * i as f64 / n as f64 - std::f64::consts::PI);
                    CurvePoint {
                        at: component.point(x, s),
                        along: component.arc_tangent(s),
                        bright: Vector3::x() * towards,
                        surface: component.normal(s),
                    }
                })
                .collect();
            curves.push(Curve {
                feature,
                points,
                step_mm: std::f64::consts::TAU * r / n as f64,
            });
        }
        Self {
            component: component.clone(),
            curves,
            limb_step_mm: step_mm,
        }
    }

    pub(crate) fn component(&self) -> &Component {
        &self.component
    }

    /// The samples at pose `q`: visible, in the usable field, spaced and chosen
    /// as `sampling` says.
    pub(crate) fn samples(
        &self,
        camera: &Camera,
        view: &View,
        q: &Params,
        sampling: Sampling,
        out: &mut Vec<Sample>,
    ) {
        let Sampling {
            spacing_px,
            min_facing,
            which,
        } = sampling;
        out.clear();
        let [rt, ..] = rotation_and_derivatives(q);
        let t = Vector3::new(q[3], q[4], q[5]);
        let lens = Lens::new(&rt.transpose(), &t, self.component.radius);
        let walk = Walk {
            camera,
            view,
            rt,
            t,
            lens,
            spacing_px,
            min_facing,
        };
        for c in &self.curves {
            let wanted = if c.feature.is_outline() {
                which.outline
            } else {
                which.markers
            };
            if !wanted {
                continue;
            }
            // a surface point facing the lens is seen: the cylinder is convex,
            // and the notch hides nothing of the condyles' fronts
            if matches!(c.feature, Feature::Marker(_)) {
                walk.curve(c.feature, &c.points, c.step_mm, true, out);
            } else {
                // an end is a whole circle from α = −π; only the arc within the
                // lens's half-angle of its arc angle can face it
                let n = c.points.len();
                let index = |a: f64| {
                    ((a + std::f64::consts::PI) / std::f64::consts::TAU * n as f64).floor() as i64
                };
                let (i0, i1) = (
                    index(lens.alpha - lens.half) - 1,
                    index(lens.alpha + lens.half) + 1,
                );
                let mut run = |a: i64, b: i64| {
                    let (a, b) = (a.clamp(0, n as i64) as usize, b.clamp(0, n as i64) as usize);
                    if a < b {
                        walk.curve(c.feature, &c.points[a..b], c.step_mm, true, out);
                    }
                };
                // the arc may wrap past ±π
                run(i0, i1);
                run(i0 + n as i64, i1 + n as i64);
                run(i0 - n as i64, i1 - n as i64);
            }
        }
        if !which.outline || lens.half <= 0.0 {
            return;
        }
        let r = self.component.radius;
        let c = &self.component;
        let mut points = Vec::new();
        for upper in [false, true] {
            let a = if upper {
                lens.alpha + lens.half
            } else {
                lens.alpha - lens.half
            };
            let (sa, ca) = a.sin_cos();
            let p_yz = Vector3::new(0.0, r * sa, -r * ca);
            // towards the front (the lens's arc angle), a chord into the silhouette: the
            // surface's own direction at the limb images along the limb itself
            let back = if upper {
                a - LIMB_CHORD_RAD
            } else {
                a + LIMB_CHORD_RAD
            };
            let bright = Vector3::new(0.0, r * back.sin(), -r * back.cos()) - p_yz;
            let normal = Vector3::new(0.0, sa, -ca);
            for right in [false, true] {
                let (x0, x1) = (c.inner, c.outer);
                let m = (((x1 - x0) / self.limb_step_mm).ceil() as usize).max(2);
                points.clear();
                points.extend((0..=m).map(|i| {
                    let ax = x0 + (x1 - x0) * i as f64 / m as f64;
                    CurvePoint {
                        at: Vector3::new(if right { ax } else { -ax }, p_yz.y, p_yz.z),
                        along: Vector3::x(),
                        bright,
                        surface: normal,
                    }
                }));
                walk.curve(
                    Feature::Limb(right, upper),
                    &points,
                    (x1 - x0) / m as f64,
                    false,
                    out,
                );
            }
        }
    }
}

/// A marker's outline as a curve on the component.
fn marker_curve(component: &Component, m: &Marker, feature: Feature, step_mm: f64) -> Curve {
    let outline = m.outline(step_mm);
    let points = outline
        .iter()
        .map(|p| {
            let (x, s) = p.at;
            let e_s = component.arc_tangent(s);
            let e_x = Vector3::x();
            CurvePoint {
                at: component.point(x, s),
                along: e_x * p.tangent.0 + e_s * p.tangent.1,
                bright: e_x * p.normal.0 + e_s * p.normal.1,
                surface: component.normal(s),
            }
        })
        .collect();
    Curve {
        feature,
        points,
        step_mm: m.perimeter() / outline.len().max(1) as f64,
    }
}

/// The unit image normal of a curve whose image tangent is `tau`: perpendicular
/// to it, on the side the image `b` of the bright direction points to.
fn image_normal(tau: &Vector2<f64>, b: &Vector2<f64>) -> Option<Vector2<f64>> {
    let len = tau.norm();
    if !(len > 1e-9) {
        return None;
    }
    let n = Vector2::new(-tau.y, tau.x) / len;
    let side = n.dot(b);
    if side.abs() < 1e-12 {
        return None;
    }
    Some(if side > 0.0 { n } else { -n })
}

/// The 1×6 derivative of a sample's normal coordinate `νᵀ u(q)` by `q`, with the
/// projection; `d` is [`rotation_and_derivatives`] of `q`.
pub(crate) fn normal_jacobian(
    camera: &Camera,
    d: &[Matrix3<f64>; 4],
    t: &Vector3<f64>,
    p_f: &Vector3<f64>,
    normal: &Vector2<f64>,
) -> Option<(Vector2<f64>, [f64; 6])> {
    let p_c = d[0] * p_f + t;
    let (uv, jp): (Vector2<f64>, Matrix2x3<f64>) = camera.project_with_jacobian_fused(&p_c)?;
    let row = normal.transpose() * jp;
    let a = [d[1] * p_f, d[2] * p_f, d[3] * p_f];
    Some((
        uv,
        [
            row.dot(&a[0].transpose()),
            row.dot(&a[1].transpose()),
            row.dot(&a[2].transpose()),
            row[0],
            row[1],
            row[2],
        ],
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose;
    use crate::pose::refine::params_of;
    use crate::profile::Profile;

    fn setup() -> (ContourModel, Camera, View) {
        let p = Profile::reference();
        let cam = p.camera(240, 240).unwrap();
        let model = ContourModel::new(&Component::from_profile(&p), 0.2);
        let view = View {
            width: 240,
            height: 240,
            cos_field: 85f64.to_radians().cos(),
            margin: 3.0,
        };
        (model, cam, view)
    }

    #[test]
    fn limbs_are_where_the_line_of_sight_grazes_the_cylinder() {
        let (model, cam, view) = setup();
        let q = params_of(&Pose::from_setting(40.0, 8.0, 3.0, 37.0));
        let mut out = Vec::new();
        let sampling = Sampling {
            spacing_px: 2.0,
            min_facing: 0.2,
            which: Which::OUTLINE,
        };
        model.samples(&cam, &view, &q, sampling, &mut out);
        let pose = crate::pose::refine::pose_of(&q);
        let lens = pose.spacer_to_femoral(&Vector3::zeros());
        let limbs: Vec<_> = out
            .iter()
            .filter(|s| matches!(s.feature, Feature::Limb(..)))
            .collect();
        assert!(limbs.len() > 40, "{}", limbs.len());
        for s in limbs {
            let sight = (s.p_f - lens).normalize();
            let normal = Vector3::new(0.0, s.p_f.y, s.p_f.z) / 20.0;
            assert!(sight.dot(&normal).abs() < 1e-9);
        }
    }

    #[test]
    fn normals_point_to_the_bright_side_and_jacobians_match_differences() {
        let (model, cam, view) = setup();
        let q = params_of(&Pose::from_setting(30.0, -6.0, 2.0, 37.5));
        let mut out = Vec::new();
        let sampling = Sampling {
            spacing_px: 1.5,
            min_facing: 0.2,
            which: Which::ALL,
        };
        model.samples(&cam, &view, &q, sampling, &mut out);
        assert!(out.iter().any(|s| matches!(s.feature, Feature::Marker(_))));
        assert!(out.iter().any(|s| matches!(s.feature, Feature::Notch(_))));
        let comp = model.component();
        let d = rotation_and_derivatives(&q);
        let t = Vector3::new(q[3], q[4], q[5]);
        for s in out.iter().step_by(7) {
            // a point a little to the bright side of the contour, in F
            let pose = crate::pose::refine::pose_of(&q);
            match s.feature {
                Feature::Marker(k) => {
                    let m = &comp.markers[k as usize];
                    // back-project a step along the normal onto the cylinder is
                    // awkward; check the marker centre is on the dark side instead
                    let c = cam
                        .project(&pose.femoral_to_spacer(&comp.point(m.x, m.s)))
                        .unwrap();
                    assert!(s.normal.dot(&(s.uv - c)) > 0.0, "{:?}", s.feature);
                }
                Feature::Notch(right) | Feature::End(right) => {
                    // the condyle's middle at the same arc is on the bright side
                    let x_mid = if right { 19.0 } else { -19.0 };
                    let p = Vector3::new(x_mid, s.p_f.y, s.p_f.z);
                    let c = cam.project(&pose.femoral_to_spacer(&p)).unwrap();
                    assert!(s.normal.dot(&(c - s.uv)) > 0.0, "{:?}", s.feature);
                }
                Feature::Limb(..) => {}
            }
            let (uv, j) = normal_jacobian(&cam, &d, &t, &s.p_f, &s.normal).unwrap();
            assert!((uv - s.uv).norm() < 1e-9);
            for k in 0..6 {
                let h = if k < 3 { 1e-6 } else { 1e-5 };
                let (mut qp, mut qm) = (q, q);
                qp[k] += h;
                qm[k] -= h;
                let proj = |q: &Params| {
                    let p = crate::pose::refine::pose_of(q);
                    s.normal
                        .dot(&cam.project(&p.femoral_to_spacer(&s.p_f)).unwrap())
                };
                let num = (proj(&qp) - proj(&qm)) / (2.0 * h);
                assert!(
                    (num - j[k]).abs() < 1e-4 * (1.0 + num.abs()),
                    "{k}: {num} {}",
                    j[k]
                );
            }
        }
    }
}
