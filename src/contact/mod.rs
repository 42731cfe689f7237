//! The contact map on the spacer and the force–vision cross-check (`contact.md`).
//!
//! The insert's articular surface is fixed in the camera frame C (§1); the femoral
//! surface, the condylar cylinder of `reference-device.md` §3, follows from the
//! frame's pose. On a grid of 0.25 mm cells over each compartment's footprint the
//! gap is measured along `+Z_C` from the insert to the cylinder's lowest
//! intersection (§2); cells within 0.5 mm are in contact — the fluoroscopy paper's
//! proximity (its Section 2.3), whose contact region and centroid per compartment
//! this reproduces. The six force sensors place a centre of pressure per
//! compartment (§3), which the contact centroid must match.
//!
//! Compartments come in the order `[medial, lateral]`: the medial one is the
//! footprint on the profile's medial side, carried by the medial sensors.

use crate::geometry::Pose;
use crate::profile::{InsertSection, MedialSide, Profile};

/// The grid's cell side, mm (§2).
pub const CELL_MM: f64 = 0.25;
/// A cell whose gap is at most this is in contact, mm (§2, the paper's 0.5 mm).
pub const CONTACT_MM: f64 = 0.5;
/// A compartment carries a centre of pressure from this load on, N (§3).
pub const CARRY_MIN_N: f64 = 1.0;
/// A compartment without contact carrying this much disagrees with its pose, N (§3).
pub const LIFTED_LOAD_N: f64 = 5.0;
/// The most cells a compartment may have (a footprint 100 mm square).
const MAX_CELLS: usize = 160_000;

/// Why an insert surface is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A key of `[insert]` describes no usable surface.
    #[error("insert `{key}`: {reason}")]
    Invalid {
        /// the profile key, e.g. `insert.sagittal-radius-mm`
        key: &'static str,
        /// what is wrong, quoting the value
        reason: String,
    },
}

impl Error {
    /// The profile key at fault.
    #[must_use]
    pub fn key(&self) -> &'static str {
        match self {
            Self::Invalid { key, .. } => key,
        }
    }

    /// What is wrong with it.
    #[must_use]
    pub fn reason(&self) -> &str {
        match self {
            Self::Invalid { reason, .. } => reason,
        }
    }
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// The insert's articular surface (§1), checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    s: InsertSection,
}

fn invalid<T>(key: &'static str, reason: String) -> Result<T> {
    Err(Error::Invalid { key, reason })
}

/// How many whole cells span `len` mm, if it is a whole number of them.
fn whole_cells(len: f64) -> Option<usize> {
    let n = (len / CELL_MM).round();
    ((len / CELL_MM - n).abs() < 1e-6 && n >= 1.0).then_some(n as usize)
}

impl Surface {
    /// The surface a profile's `[insert]` describes; `sensors` are the force sensors'
    /// `(x, y)`, which the footprints must cover (a compartment rests on its sensors).
    pub fn new(s: &InsertSection, sensors: &[(f64, f64)]) -> Result<Self> {
        let [inner, outer] = s.footprint_x_mm;
        for (key, v) in [
            ("insert.height-mm", s.height_mm),
            ("insert.sagittal-radius-mm", s.sagittal_radius_mm),
            ("insert.crown-radius-mm", s.crown_radius_mm),
            ("insert.crown-x-mm", s.crown_x_mm),
            ("insert.footprint-x-mm", inner),
            ("insert.footprint-x-mm", outer),
            ("insert.footprint-half-depth-mm", s.footprint_half_depth_mm),
        ] {
            if !v.is_finite() {
                return invalid(key, format!("'{v}' is not a number"));
            }
        }
        if !(0.0 <= inner && inner < outer) {
            return invalid(
                "insert.footprint-x-mm",
                format!(
                    "[{inner}, {outer}] leaves the spacer: needs 0 ≤ inner < outer (a compartment stays on its side of x = 0)"
                ),
            );
        }
        let half = s.footprint_half_depth_mm;
        if !(half > 0.0) {
            return invalid(
                "insert.footprint-half-depth-mm",
                format!("'{half}' must be positive"),
            );
        }
        let (Some(nx), Some(ny)) = (whole_cells(outer - inner), whole_cells(2.0 * half)) else {
            return invalid(
                "insert.footprint-x-mm",
                format!("[{inner}, {outer}] × ±{half} is not a whole number of {CELL_MM} mm cells"),
            );
        };
        if nx * ny > MAX_CELLS {
            return invalid(
                "insert.footprint-x-mm",
                format!(
                    "[{inner}, {outer}] × ±{half} leaves the spacer: {} cells, at most {MAX_CELLS}",
                    nx * ny
                ),
            );
        }
        if !(s.sagittal_radius_mm >= half) {
            return invalid(
                "insert.sagittal-radius-mm",
                format!(
                    "'{}' is below the footprint's half-depth {half} mm (the dish needs R_s ≥ |y|)",
                    s.sagittal_radius_mm
                ),
            );
        }
        let reach = (inner - s.crown_x_mm)
            .abs()
            .max((outer - s.crown_x_mm).abs());
        if !(s.crown_radius_mm >= reach) {
            return invalid(
                "insert.crown-radius-mm",
                format!(
                    "'{}' is below the footprint's reach {reach} mm from the crown line (the crown needs R_c ≥ ||x| − crown-x|)",
                    s.crown_radius_mm
                ),
            );
        }
        let surface = Self { s: *s };
        // the lowest point of the footprint: on y = 0 (the dish rises either way),
        // at the edge farthest from the crown line
        let lowest = surface.z(s.crown_x_mm + reach, 0.0);
        if !(lowest > 0.0) {
            return invalid(
                "insert.height-mm",
                format!(
                    "'{}' puts the surface at {lowest:.3} mm, below the spacer's bottom plane z = 0",
                    s.height_mm
                ),
            );
        }
        for (k, &(x, y)) in sensors.iter().enumerate() {
            if !((inner..=outer).contains(&x.abs()) && y.abs() <= half) {
                return invalid(
                    "insert.footprint-x-mm",
                    format!(
                        "[{inner}, {outer}] × ±{half} leaves the spacer: force sensor {k} at ({x}, {y}) lies outside its compartment"
                    ),
                );
            }
        }
        Ok(surface)
    }

    /// The reference insert (`contact.md` §1).
    #[must_use]
    pub fn reference() -> Self {
        Self {
            s: InsertSection::default(),
        }
    }

    /// `z_I(x, y)`, mm (§1); defined over the footprints.
    #[must_use]
    pub fn z(&self, x: f64, y: f64) -> f64 {
        let s = &self.s;
        let d = x.abs() - s.crown_x_mm;
        s.height_mm + (s.sagittal_radius_mm - (s.sagittal_radius_mm.powi(2) - y * y).sqrt())
            - (s.crown_radius_mm - (s.crown_radius_mm.powi(2) - d * d).sqrt())
    }

    /// The section it was made from.
    #[must_use]
    pub fn section(&self) -> &InsertSection {
        &self.s
    }
}

/// The cell grid of one compartment (§2): `nx` cells along `|x|` from the footprint's
/// inner edge outwards, `ny` along `y` from its back edge forwards.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// cells along `|x|`
    pub nx: usize,
    /// cells along `y`
    pub ny: usize,
    /// `|x|` of the cell centres, mm
    pub abs_x: Vec<f64>,
    /// `y` of the cell centres, mm
    pub y: Vec<f64>,
    /// `z_I` at the cell centres, row-major (`j · nx + i`), mm
    z: Vec<f64>,
}

impl Grid {
    fn new(surface: &Surface) -> Self {
        let s = surface.section();
        let [inner, outer] = s.footprint_x_mm;
        let half = s.footprint_half_depth_mm;
        let nx = whole_cells(outer - inner).unwrap_or(1);
        let ny = whole_cells(2.0 * half).unwrap_or(1);
        let abs_x: Vec<f64> = (0..nx)
            .map(|i| inner + CELL_MM * (i as f64 + 0.5))
            .collect();
        let y: Vec<f64> = (0..ny)
            .map(|j| -half + CELL_MM * (j as f64 + 0.5))
            .collect();
        let z = y
            .iter()
            .flat_map(|&yy| abs_x.iter().map(move |&xx| surface.z(xx, yy)))
            .collect();
        Self {
            nx,
            ny,
            abs_x,
            y,
            z,
        }
    }

    /// Cells in a compartment.
    #[must_use]
    pub fn cells(&self) -> usize {
        self.nx * self.ny
    }
}

/// The gap map of one compartment: `d` per cell, row-major (`j · nx + i`), mm;
/// `+∞` where the vertical line meets no condyle.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CompartmentMap {
    /// `−1` for the `x < 0` footprint, `+1` for the `x > 0` one: cell `i` is at
    /// `x = sign · abs_x[i]`
    pub sign: f64,
    /// the gaps
    pub gaps: Vec<f64>,
}

/// The gap maps of both compartments, `[medial, lateral]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ContactMap {
    /// per compartment
    pub compartments: [CompartmentMap; 2],
}

/// The contact quantities of one compartment (§2).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Compartment {
    /// cells in contact
    pub cells: usize,
    /// contact area, mm² (0.0625 mm² a cell)
    pub area_mm2: f64,
    /// mean `(x, y)` of the contact cells, mm; `None` without contact
    pub centroid_mm: Option<(f64, f64)>,
    /// the smallest gap, mm (lift-off when positive, overlap when negative); `None`
    /// when no cell meets a condyle
    pub gap_mm: Option<f64>,
}

/// The cross-check of one compartment (§3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CrossCheck {
    /// contact, a load of at least 1 N, and its centre of pressure within the limit
    Ok,
    /// the centre of pressure beyond the limit, or ≥ 5 N with no contact
    Disagree,
    /// no pose, no forces, or nothing the sensors could confirm
    #[default]
    Unchecked,
}

impl CrossCheck {
    /// The `cross_check_*` column's word.
    #[must_use]
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Disagree => "disagree",
            Self::Unchecked => "unchecked",
        }
    }

    /// The word of a column back.
    #[must_use]
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "ok" => Some(Self::Ok),
            "disagree" => Some(Self::Disagree),
            "unchecked" => Some(Self::Unchecked),
            _ => None,
        }
    }
}

/// Everything §2–§3 say about one frame, `[medial, lateral]` throughout.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct FrameContact {
    /// contact at the frame's pose; `None` without a pose
    pub contact: Option<[Compartment; 2]>,
    /// each compartment's centre of pressure, mm; `None` without forces or under 1 N
    pub cop_mm: [Option<(f64, f64)>; 2],
    /// each compartment's load, N; `None` without forces
    pub load_n: Option<[f64; 2]>,
    /// the cross-check per compartment
    pub cross_check: [CrossCheck; 2],
    /// contact at the platform setting's pose (the truth), under a setting
    pub truth: Option<[Compartment; 2]>,
}

/// The contact model of one device: its insert, its femoral cylinder and its sensors.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactModel {
    grid: Grid,
    surface: Surface,
    /// the compartments' signs of `x`, `[medial, lateral]`
    signs: [f64; 2],
    radius: f64,
    condyle: (f64, f64),
    /// the sensors' channels per compartment, `[medial, lateral]`
    channels: [Vec<usize>; 2],
    positions: [(f64, f64); 6],
    limit_mm: f64,
}

impl ContactModel {
    /// The model of a profile's device (its `[insert]`, `[femoral]`, `[force]` and
    /// `[contact]`).
    pub fn new(profile: &Profile) -> Result<Self> {
        let ch = &profile.force.channel;
        let positions: Vec<(f64, f64)> = ch.iter().map(|c| (c.x_mm, c.y_mm)).collect();
        let surface = Surface::new(&profile.insert, &positions)?;
        let limit = profile.contact.cross_check_limit_mm;
        if !(limit.is_finite() && limit > 0.0) {
            return invalid(
                "contact.cross-check-limit-mm",
                format!("'{limit}' must be a positive distance in mm"),
            );
        }
        let medial_sign = match profile.force.medial_side {
            MedialSide::XNegative => -1.0,
            MedialSide::XPositive => 1.0,
        };
        let n = ch.len().min(6);
        let channels = [true, false].map(|medial| {
            (0..n)
                .filter(|&i| profile.is_medial(i) == medial)
                .collect::<Vec<_>>()
        });
        let f = &profile.femoral;
        Ok(Self {
            grid: Grid::new(&surface),
            surface,
            signs: [medial_sign, -medial_sign],
            radius: f.condyle_radius_mm,
            condyle: (f.condyle_inner_x_mm, f.condyle_outer_x_mm),
            channels,
            positions: std::array::from_fn(|i| positions.get(i).copied().unwrap_or_default()),
            limit_mm: limit,
        })
    }

    /// The reference device's model.
    #[must_use]
    pub fn reference() -> Self {
        Self::new(&Profile::reference()).expect("the reference insert is valid (tested)")
    }

    /// The grid of each compartment.
    #[must_use]
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The insert surface.
    #[must_use]
    pub fn surface(&self) -> &Surface {
        &self.surface
    }

    /// The cross-check's limit, mm.
    #[must_use]
    pub fn limit_mm(&self) -> f64 {
        self.limit_mm
    }

    /// The sign of `x` of each compartment, `[medial, lateral]`.
    #[must_use]
    pub fn signs(&self) -> [f64; 2] {
        self.signs
    }

    /// The sensors' `(x, y)` of each compartment, `[medial, lateral]`.
    #[must_use]
    pub fn sensors(&self) -> [Vec<(f64, f64)>; 2] {
        [0, 1].map(|k| {
            self.channels[k]
                .iter()
                .map(|&i| self.positions[i])
                .collect()
        })
    }

    /// Calls `cell(index, x, y, gap)` for every cell of compartment `k` at `pose` (§2).
    fn for_each_gap(&self, pose: &Pose, k: usize, mut cell: impl FnMut(usize, f64, f64, f64)) {
        let r = &pose.rotation;
        // p(z) = R ((x, y, z) − t) = x·c0 + y·c1 + z·d + q along the vertical line
        let c0 = r.column(0);
        let c1 = r.column(1);
        let d = r.column(2);
        let q = -(r * pose.translation);
        let a = d[1] * d[1] + d[2] * d[2];
        let sign = self.signs[k];
        let (inner, outer) = self.condyle;
        let r2 = self.radius * self.radius;
        let g = &self.grid;
        if a < 1e-12 {
            // the cylinder's axis is vertical: no vertical line meets it once
            for (j, &y) in g.y.iter().enumerate() {
                for (i, &ax) in g.abs_x.iter().enumerate() {
                    cell(j * g.nx + i, sign * ax, y, f64::INFINITY);
                }
            }
            return;
        }
        for (j, &y) in g.y.iter().enumerate() {
            let row = j * g.nx;
            let base = [y * c1[0] + q[0], y * c1[1] + q[1], y * c1[2] + q[2]];
            for (i, &ax) in g.abs_x.iter().enumerate() {
                let x = sign * ax;
                let p0 = x * c0[0] + base[0];
                let p1 = x * c0[1] + base[1];
                let p2 = x * c0[2] + base[2];
                // (p1 + z d1)² + (p2 + z d2)² = R²: the lower root is the first meeting
                let bh = p1 * d[1] + p2 * d[2];
                let c = p1 * p1 + p2 * p2 - r2;
                let disc = bh * bh - a * c;
                let gap = if disc < 0.0 {
                    f64::INFINITY
                } else {
                    let z = (-bh - disc.sqrt()) / a;
                    let xf = (p0 + z * d[0]).abs();
                    if inner <= xf && xf <= outer {
                        z - g.z[row + i]
                    } else {
                        f64::INFINITY
                    }
                };
                cell(row + i, x, y, gap);
            }
        }
    }

    /// The gap maps of both compartments at `pose`, written into `map` (its buffers
    /// are reused).
    pub fn map_into(&self, pose: &Pose, map: &mut ContactMap) {
        for k in 0..2 {
            let m = &mut map.compartments[k];
            m.sign = self.signs[k];
            m.gaps.clear();
            m.gaps.resize(self.grid.cells(), f64::INFINITY);
            let gaps = &mut m.gaps;
            self.for_each_gap(pose, k, |idx, _, _, d| gaps[idx] = d);
        }
    }

    /// The gap maps of both compartments at `pose`.
    #[must_use]
    pub fn map(&self, pose: &Pose) -> ContactMap {
        let mut m = ContactMap::default();
        self.map_into(pose, &mut m);
        m
    }

    /// The contact quantities of a compartment's map.
    #[must_use]
    pub fn summarise(&self, map: &CompartmentMap) -> Compartment {
        let mut acc = Accumulator::default();
        let nx = self.grid.nx;
        for (idx, &d) in map.gaps.iter().enumerate() {
            acc.push(
                map.sign * self.grid.abs_x[idx % nx],
                self.grid.y[idx / nx],
                d,
            );
        }
        acc.finish()
    }

    /// The contact quantities of both compartments at `pose`, without keeping a map.
    #[must_use]
    pub fn contact(&self, pose: &Pose) -> [Compartment; 2] {
        [0, 1].map(|k| {
            let mut acc = Accumulator::default();
            self.for_each_gap(pose, k, |_, x, y, d| acc.push(x, y, d));
            acc.finish()
        })
    }

    /// Each compartment's load and centre of pressure from the six forces (§3):
    /// `Σ fᵢ pᵢ / Σ fᵢ`, `None` under 1 N.
    #[must_use]
    pub fn centre_of_pressure(&self, forces: &[f64; 6]) -> ([f64; 2], [Option<(f64, f64)>; 2]) {
        let mut load = [0.0; 2];
        let mut cop = [None; 2];
        for k in 0..2 {
            let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
            for &i in &self.channels[k] {
                let (x, y) = self.positions[i];
                s += forces[i];
                sx += forces[i] * x;
                sy += forces[i] * y;
            }
            load[k] = s;
            if s >= CARRY_MIN_N {
                cop[k] = Some((sx / s, sy / s));
            }
        }
        (load, cop)
    }

    /// Whether `p` lies in the triangle of compartment `k`'s three sensors (on its
    /// edge counts as inside); never for a compartment without exactly three.
    #[must_use]
    pub fn inside_sensors(&self, k: usize, p: (f64, f64)) -> bool {
        let ch = &self.channels[k];
        if ch.len() != 3 {
            return false;
        }
        let [a, b, c] = [0, 1, 2].map(|m| self.positions[ch[m]]);
        let cross = |o: (f64, f64), u: (f64, f64), v: (f64, f64)| {
            (u.0 - o.0) * (v.1 - o.1) - (u.1 - o.1) * (v.0 - o.0)
        };
        let (d1, d2, d3) = (cross(a, b, p), cross(b, c, p), cross(c, a, p));
        let eps = 1e-9;
        let neg = d1 < -eps || d2 < -eps || d3 < -eps;
        let pos = d1 > eps || d2 > eps || d3 > eps;
        !(neg && pos)
    }

    /// The cross-check of compartment `k` (§3).
    #[must_use]
    pub fn cross_check(
        &self,
        k: usize,
        contact: Option<&Compartment>,
        load_n: Option<f64>,
        cop: Option<(f64, f64)>,
    ) -> CrossCheck {
        let (Some(c), Some(load)) = (contact, load_n) else {
            return CrossCheck::Unchecked;
        };
        match c.centroid_mm {
            None if load >= LIFTED_LOAD_N => CrossCheck::Disagree,
            None => CrossCheck::Unchecked,
            Some(centroid) if !self.inside_sensors(k, centroid) => CrossCheck::Unchecked,
            Some(centroid) => match cop {
                Some(p) if (p.0 - centroid.0).hypot(p.1 - centroid.1) <= self.limit_mm => {
                    CrossCheck::Ok
                }
                Some(_) => CrossCheck::Disagree,
                None => CrossCheck::Unchecked,
            },
        }
    }

    /// Everything about one frame: contact at its pose, centres of pressure from its
    /// forces, the cross-check, and with `truth_pose` the contact there.
    #[must_use]
    pub fn frame(
        &self,
        pose: Option<&Pose>,
        forces: Option<&[f64; 6]>,
        truth_pose: Option<&Pose>,
    ) -> FrameContact {
        let contact = pose.map(|p| self.contact(p));
        let (load_n, cop_mm) = match forces {
            Some(f) => {
                let (l, c) = self.centre_of_pressure(f);
                (Some(l), c)
            }
            None => (None, [None; 2]),
        };
        let cross_check = [0, 1].map(|k| {
            self.cross_check(
                k,
                contact.as_ref().map(|c| &c[k]),
                load_n.map(|l| l[k]),
                cop_mm[k],
            )
        });
        FrameContact {
            contact,
            cop_mm,
            load_n,
            cross_check,
            truth: truth_pose.map(|p| self.contact(p)),
        }
    }

    /// Per-sensor forces that follow the contact (§4): compartment `k`'s load `L`
    /// placed at its contact centroid by statics over its three sensors, a negative
    /// force set to zero and the others scaled to sum to `L`; a compartment without
    /// contact carries nothing.
    #[must_use]
    pub fn forces_following(&self, contact: &[Compartment; 2], loads_n: [f64; 2]) -> [f64; 6] {
        let mut out = [0.0; 6];
        for k in 0..2 {
            let Some(c) = contact[k].centroid_mm else {
                continue;
            };
            let ch = &self.channels[k];
            let supports: Vec<(f64, f64)> = ch.iter().map(|&i| self.positions[i]).collect();
            for (&i, w) in ch.iter().zip(statics(&supports, c)) {
                out[i] = loads_n[k] * w;
            }
        }
        out
    }
}

/// The shares of a unit load at `c` over three supports: `Σ wᵢ = 1`,
/// `Σ wᵢ pᵢ = c` (§4), negatives set to zero and the rest scaled to sum to 1; for any
/// other number of supports, even shares.
#[must_use]
pub fn statics(supports: &[(f64, f64)], c: (f64, f64)) -> Vec<f64> {
    if supports.len() != 3 {
        let n = supports.len().max(1) as f64;
        return vec![1.0 / n; supports.len()];
    }
    let [(x1, y1), (x2, y2), (x3, y3)] = [supports[0], supports[1], supports[2]];
    let det = (y2 - y3) * (x1 - x3) + (x3 - x2) * (y1 - y3);
    if det.abs() < 1e-9 {
        return vec![1.0 / 3.0; 3];
    }
    let l1 = ((y2 - y3) * (c.0 - x3) + (x3 - x2) * (c.1 - y3)) / det;
    let l2 = ((y3 - y1) * (c.0 - x3) + (x1 - x3) * (c.1 - y3)) / det;
    let mut l = [l1, l2, 1.0 - l1 - l2].map(|v| v.max(0.0));
    let sum: f64 = l.iter().sum();
    for v in &mut l {
        *v /= sum;
    }
    l.to_vec()
}

#[derive(Default)]
struct Accumulator {
    cells: usize,
    sx: f64,
    sy: f64,
    gap: f64,
    any: bool,
}

impl Accumulator {
    fn push(&mut self, x: f64, y: f64, d: f64) {
        if d.is_finite() {
            if !self.any || d < self.gap {
                self.gap = d;
            }
            self.any = true;
        }
        if d <= CONTACT_MM {
            self.cells += 1;
            self.sx += x;
            self.sy += y;
        }
    }

    fn finish(self) -> Compartment {
        let n = self.cells as f64;
        Compartment {
            cells: self.cells,
            area_mm2: CELL_MM * CELL_MM * n,
            centroid_mm: (self.cells > 0).then(|| (self.sx / n, self.sy / n)),
            gap_mm: self.any.then_some(self.gap),
        }
    }
}

#[cfg(test)]
mod tests;
