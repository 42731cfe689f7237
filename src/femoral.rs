//! The femoral component's geometry (`reference-device.md` §3), read from a profile:
//! the condylar cylinder, the two condyles' extent, and the printed markers in
//! surface coordinates. One description that the simulator renders and the tracker
//! fits, so the two cannot drift apart.
//!
//! A point of the surface is given by `(x, s)`: `x` along `X_F`, `s = R α` the arc
//! length from the lowest line (`α = 0`), so the markers' sizes are measured along
//! the surface as the spec says. In F it is `(x, R sin α, −R cos α)`.

use nalgebra::Vector3;

use crate::profile::{ControlPointId, MarkerShape, Profile};

/// One printed marker in surface coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Marker {
    /// which control point it carries
    pub id: ControlPointId,
    /// centre `x` in F, mm
    pub x: f64,
    /// centre arc length `s = R α`, mm
    pub s: f64,
    /// centre arc angle α, rad
    pub alpha: f64,
    /// its shape
    pub shape: MarkerShape,
    /// side, or diameter for a round, mm along the surface
    pub size: f64,
    /// radius of a circle about the centre holding the whole marker, mm
    pub bound: f64,
}

/// A point of a marker's outline in surface coordinates, with its unit tangent
/// (counter-clockwise in `(x, s)`) and unit outward normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutlinePoint {
    /// `(x, s)`, mm
    pub at: (f64, f64),
    /// unit tangent `(dx, ds)`
    pub tangent: (f64, f64),
    /// unit outward normal `(dx, ds)`
    pub normal: (f64, f64),
}

/// The signed distance of [`Marker::sdf`] for a marker of `shape` and `size` (mm),
/// at `(dx, ds)` from its centre: negative inside, zero on the outline, never more
/// than the true distance outside.
#[must_use]
pub fn marker_sdf(shape: MarkerShape, size: f64, dx: f64, ds: f64) -> f64 {
    match shape {
        MarkerShape::Round => (dx * dx + ds * ds).sqrt() - size / 2.0,
        MarkerShape::Square => dx.abs().max(ds.abs()) - size / 2.0,
        MarkerShape::Triangle => {
            // equilateral, centroid at the origin, apex towards +s (increasing α):
            // three half-planes at the inradius a / (2√3), normals 120° apart
            let r_in = size / (2.0 * 3f64.sqrt());
            let (c, sn) = (0.5, 3f64.sqrt() / 2.0);
            let base = -ds;
            let right = sn * dx + c * ds;
            let left = -sn * dx + c * ds;
            base.max(right).max(left) - r_in
        }
    }
}

impl Marker {
    /// The triangle's corners relative to its centroid, apex towards increasing α.
    fn triangle(size: f64) -> [(f64, f64); 3] {
        let h = size * 3f64.sqrt() / 2.0;
        let a = size / 2.0;
        [(-a, -h / 3.0), (a, -h / 3.0), (0.0, 2.0 * h / 3.0)]
    }

    /// The length of its outline, mm.
    #[must_use]
    pub fn perimeter(&self) -> f64 {
        match self.shape {
            MarkerShape::Round => std::f64::consts::PI * self.size,
            MarkerShape::Square => 4.0 * self.size,
            MarkerShape::Triangle => 3.0 * self.size,
        }
    }

    /// A signed distance in surface coordinates: negative inside, zero on the
    /// outline, and never more than the true distance outside (so it is a safe
    /// test for "the outline is within d").
    #[must_use]
    pub fn sdf(&self, x: f64, s: f64) -> f64 {
        marker_sdf(self.shape, self.size, x - self.x, s - self.s)
    }

    /// Points of its outline about `step_mm` apart along it, counter-clockwise;
    /// each side of a polygon starts at its corner, with the side's own tangent and
    /// normal.
    #[must_use]
    pub fn outline(&self, step_mm: f64) -> Vec<OutlinePoint> {
        let step = step_mm.max(1e-3);
        let mut out = Vec::new();
        let mut polygon = |corners: &[(f64, f64)]| {
            let n = corners.len();
            for k in 0..n {
                let (a, b) = (corners[k], corners[(k + 1) % n]);
                let (ex, es) = (b.0 - a.0, b.1 - a.1);
                let len = ex.hypot(es);
                let t = (ex / len, es / len);
                // counter-clockwise: the outward normal is the tangent turned clockwise
                let nrm = (t.1, -t.0);
                let m = (len / step).ceil().max(1.0) as usize;
                for i in 0..m {
                    let f = i as f64 / m as f64;
                    out.push(OutlinePoint {
                        at: (self.x + a.0 + f * ex, self.s + a.1 + f * es),
                        tangent: t,
                        normal: nrm,
                    });
                }
            }
        };
        match self.shape {
            MarkerShape::Round => {
                let r = self.size / 2.0;
                let m = ((std::f64::consts::TAU * r / step).ceil() as usize).max(8);
                for i in 0..m {
                    let t = std::f64::consts::TAU * i as f64 / m as f64;
                    let (c, s) = (t.cos(), t.sin());
                    out.push(OutlinePoint {
                        at: (self.x + r * c, self.s + r * s),
                        tangent: (-s, c),
                        normal: (c, s),
                    });
                }
            }
            MarkerShape::Square => {
                let h = self.size / 2.0;
                polygon(&[(-h, -h), (h, -h), (h, h), (-h, h)]);
            }
            MarkerShape::Triangle => polygon(&Self::triangle(self.size)),
        }
        out
    }
}

/// The femoral component: the condylar cylinder, its condyles and its markers.
#[derive(Debug, Clone, PartialEq)]
pub struct Component {
    /// radius of the condylar cylinder about `X_F`, mm
    pub radius: f64,
    /// the condyles span `inner ≤ |x| ≤ outer`, mm
    pub inner: f64,
    /// see `inner`
    pub outer: f64,
    /// the printed markers, in the profile's order of control points
    pub markers: Vec<Marker>,
}

impl Component {
    /// The component a profile describes.
    #[must_use]
    pub fn from_profile(profile: &Profile) -> Self {
        let f = &profile.femoral;
        let r = f.condyle_radius_mm;
        let markers = profile
            .control_points()
            .into_iter()
            .map(|cp| Marker {
                id: cp.id,
                x: cp.position_f.x,
                s: r * cp.alpha,
                alpha: cp.alpha,
                shape: cp.marker,
                size: cp.size_mm,
                bound: match cp.marker {
                    MarkerShape::Round => cp.size_mm / 2.0,
                    MarkerShape::Square => cp.size_mm / std::f64::consts::SQRT_2,
                    MarkerShape::Triangle => cp.size_mm / 3f64.sqrt(),
                },
            })
            .collect();
        Self {
            radius: r,
            inner: f.condyle_inner_x_mm,
            outer: f.condyle_outer_x_mm,
            markers,
        }
    }

    /// The surface point `(x, s)` in F.
    #[must_use]
    pub fn point(&self, x: f64, s: f64) -> Vector3<f64> {
        let a = s / self.radius;
        Vector3::new(x, self.radius * a.sin(), -self.radius * a.cos())
    }

    /// The unit vector along increasing `s` at arc length `s`, in F.
    #[must_use]
    pub fn arc_tangent(&self, s: f64) -> Vector3<f64> {
        let a = s / self.radius;
        Vector3::new(0.0, a.cos(), a.sin())
    }

    /// The outward unit normal of the surface at arc length `s`, in F.
    #[must_use]
    pub fn normal(&self, s: f64) -> Vector3<f64> {
        let a = s / self.radius;
        Vector3::new(0.0, a.sin(), -a.cos())
    }

    /// Whether `x` lies on a condyle.
    #[must_use]
    pub fn on_condyle(&self, x: f64) -> bool {
        (self.inner..=self.outer).contains(&x.abs())
    }

    /// The arc angles (radians, wrapped to `(−π, π]`) by which the layout of the
    /// pairs maps onto itself for at least two pairs: a pose turned by one of them
    /// about `X_F` puts markers where markers are (30° and 60° on the reference
    /// device, either way), and only the markers' shapes and the layout's ends say
    /// which is right. Smallest magnitude first.
    #[must_use]
    pub fn pair_shifts(&self) -> Vec<f64> {
        let mut alphas: Vec<f64> = self
            .markers
            .iter()
            .filter(|m| m.x < 0.0)
            .map(|m| m.alpha)
            .collect();
        alphas.sort_by(f64::total_cmp);
        let mut shifts: Vec<f64> = Vec::new();
        for &a in &alphas {
            for &b in &alphas {
                let d = b - a;
                if d.abs() < 1e-6 {
                    continue;
                }
                let hits = alphas
                    .iter()
                    .filter(|&&c| alphas.iter().any(|&e| (e - (c + d)).abs() < 1e-6))
                    .count();
                if hits >= 2 && !shifts.iter().any(|&s| (s - d).abs() < 1e-6) {
                    shifts.push(d);
                }
            }
        }
        shifts.sort_by(|a, b| a.abs().total_cmp(&b.abs()).then(a.total_cmp(b)));
        shifts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangle_has_its_apex_towards_increasing_alpha() {
        let c = Component::from_profile(&Profile::reference());
        let m = c
            .markers
            .iter()
            .find(|m| m.shape == MarkerShape::Triangle)
            .unwrap();
        let h = 6.0 * 3f64.sqrt() / 2.0;
        assert!(m.sdf(m.x, m.s + 2.0 * h / 3.0 - 1e-6) < 0.0);
        assert!(m.sdf(m.x, m.s + 2.0 * h / 3.0 + 1e-3) > 0.0);
        assert!(m.sdf(m.x, m.s - h / 3.0 + 1e-6) < 0.0);
        assert!(m.sdf(m.x, m.s - h / 3.0 - 1e-3) > 0.0);
    }

    #[test]
    fn outlines_lie_on_the_boundary_with_outward_normals() {
        let c = Component::from_profile(&Profile::reference());
        for m in &c.markers {
            let pts = m.outline(0.25);
            assert!(pts.len() >= 16, "{} has {} points", m.id, pts.len());
            for p in &pts {
                assert!(m.sdf(p.at.0, p.at.1).abs() < 1e-9, "{}", m.id);
                // a little along the side, off a corner
                let at = (p.at.0 + 0.1 * p.tangent.0, p.at.1 + 0.1 * p.tangent.1);
                let out = (at.0 + 0.02 * p.normal.0, at.1 + 0.02 * p.normal.1);
                let inn = (at.0 - 0.02 * p.normal.0, at.1 - 0.02 * p.normal.1);
                assert!(m.sdf(out.0, out.1) > 0.0 && m.sdf(inn.0, inn.1) < 0.0);
                assert!((p.tangent.0 * p.normal.0 + p.tangent.1 * p.normal.1).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn the_reference_layout_repeats_every_thirty_degrees() {
        let c = Component::from_profile(&Profile::reference());
        let deg: Vec<f64> = c.pair_shifts().iter().map(|s| s.to_degrees()).collect();
        // five pairs 30° apart: shifts of 1–3 pairs leave two or more pairs on pairs
        assert_eq!(deg.len(), 6, "{deg:?}");
        for (got, want) in deg.iter().zip([-30.0, 30.0, -60.0, 60.0, -90.0, 90.0]) {
            assert!((got - want).abs() < 1e-9, "{deg:?}");
        }
        assert!((c.point(0.0, 0.0) - Vector3::new(0.0, 0.0, -20.0)).norm() < 1e-12);
    }
}
