//! The spacer camera's view of the femoral component, ray-cast per pixel.
//!
//! For each pixel the camera model gives the ray (`Camera::unproject`, once per
//! camera, kept in a look-up table); the ray is carried into the femoral frame by the
//! pose (`C_F = R_CF (C_C − t_CF)`, equation 6) and met with the condylar cylinder
//! `y² + z² = R²` (`reference-device.md` §3). The hit's arc angle `α = atan2(y, −z)`
//! and `x` place it on the condyles, in the notch, or beyond; on the surface, the
//! markers are tested in surface coordinates `(x, s = R α)`, so their sizes are
//! measured along the surface as the spec says.
//!
//! Supersampling is adaptive: a pixel is sampled on an `n × n` grid only where an
//! edge may cross it (its label differs from a neighbour's, or a marker's or a
//! condyle's boundary is within the pixel's footprint on the surface); elsewhere the
//! centre sample stands for the pixel. Near a marker the grid is the appearance's
//! `supersampling` (8 on `clean`), at the other edges (silhouette, notch, condyle
//! ends) at most 3 × 3: those only shape the image, the markers' must be unbiased.
//!
//! Cost (release, one core, CPU time on this shared machine, `tests/benches/sim.rs`):
//! render + force block + FRAME encode about 5.6 ms at 240² `bench`, 8.6 ms `clean`,
//! 5.9 ms `harsh`, 21 ms at 480² `bench`. Two measured hot spots were replaced: libm's
//! `atan2` (a third of the time, now a polynomial) and `powf` for the highlight. Sub-pixel rays are bilinear blends of the
//! rays through the pixel's corners, which over one pixel differ from the exact
//! rays by far less than 0.001 px. A regular grid over the pixel makes the coverage
//! an unbiased estimate of the area, so the marker centroids are unbiased (tested
//! against forward projection of the markers in `tests/sim/render.rs`).

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::Rng;
use rand::SeedableRng;
use rand_distr::StandardNormal;

use super::appearance::Appearance;
use crate::camera::Camera;
use crate::geometry::Pose;
use crate::profile::{ControlPointId, MarkerShape, Profile};
use crate::protocol::frame::FORCE_ROWS;
use crate::protocol::rgb565::pack_rgb8;

/// Marks a pixel or corner with no ray (outside the image circle); a unit vector
/// never has `z = −2`.
const NO_RAY: [f32; 3] = [0.0, 0.0, -2.0];

fn has_ray(r: &[f32; 3]) -> bool {
    r[2] > -1.5
}

const LABEL_INVALID: u8 = 255;
const LABEL_MISS: u8 = 0;
const LABEL_NOTCH: u8 = 1;
const LABEL_METAL: u8 = 2;
/// Marker `k` is label `LABEL_MARKER + k`.
const LABEL_MARKER: u8 = 3;

/// Lighting is normalised at the distance of the lowest line of a seated component
/// from the lens (37 mm − 20 mm).
const REFERENCE_DISTANCE_MM: f64 = 17.0;
/// Slight warm tint of the LEDs on steel; the vision chain reads G only.
const TINT: [f32; 3] = [1.0, 0.96, 0.88];

/// One rendered image: RGB565 pixels in the OV7670 byte order, rows 0–3 left zero
/// for the force block.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// px
    pub width: u32,
    /// px
    pub height: u32,
    /// `width · height · 2` bytes, row-major
    pub pixels: Vec<u8>,
}

/// How much of each pixel one marker covers (noise-free, no blur).
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerCoverage {
    /// which marker
    pub id: ControlPointId,
    /// `(u, v, fraction)` for every pixel it touches
    pub pixels: Vec<(u32, u32, f32)>,
}

impl MarkerCoverage {
    /// The covered area, px².
    #[must_use]
    pub fn area(&self) -> f64 {
        self.pixels.iter().map(|p| f64::from(p.2)).sum()
    }

    /// The area centroid `(u, v)`, or `None` when nothing is covered.
    #[must_use]
    pub fn centroid(&self) -> Option<Vector2<f64>> {
        let a = self.area();
        if a <= 0.0 {
            return None;
        }
        let (mut su, mut sv) = (0.0, 0.0);
        for &(u, v, f) in &self.pixels {
            su += f64::from(u) * f64::from(f);
            sv += f64::from(v) * f64::from(f);
        }
        Some(Vector2::new(su / a, sv / a))
    }
}

/// A printed marker in surface coordinates.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Marker {
    pub(crate) id: ControlPointId,
    /// centre `x` in F, mm
    pub(crate) x: f64,
    /// centre arc length `s = R α`, mm
    pub(crate) s: f64,
    pub(crate) shape: MarkerShape,
    pub(crate) size: f64,
    /// radius of a circle about the centre holding the whole marker, mm
    pub(crate) bound: f64,
}

impl Marker {
    pub(crate) fn from_profile(profile: &Profile) -> Vec<Self> {
        let r = profile.femoral.condyle_radius_mm;
        profile
            .control_points()
            .into_iter()
            .map(|cp| {
                let bound = match cp.marker {
                    MarkerShape::Round => cp.size_mm / 2.0,
                    MarkerShape::Square => cp.size_mm / std::f64::consts::SQRT_2,
                    MarkerShape::Triangle => cp.size_mm / 3f64.sqrt(),
                };
                Self {
                    id: cp.id,
                    x: cp.position_f.x,
                    s: r * cp.alpha,
                    shape: cp.marker,
                    size: cp.size_mm,
                    bound,
                }
            })
            .collect()
    }

    /// Signed distance-like function in surface coordinates: negative inside, zero
    /// on the boundary, and never more than the true distance outside (so it is a
    /// safe test for "the boundary is within d").
    pub(crate) fn sdf(&self, x: f64, s: f64) -> f64 {
        crate::femoral::marker_sdf(self.shape, self.size, x - self.x, s - self.s)
    }

    /// Points of its outline in surface coordinates, for projection.
    pub(crate) fn outline(&self, per_side: usize) -> Vec<(f64, f64)> {
        let n = per_side.max(2);
        let mut out = Vec::new();
        let mut polygon = |corners: &[(f64, f64)]| {
            for k in 0..corners.len() {
                let (a, b) = (corners[k], corners[(k + 1) % corners.len()]);
                for i in 0..n {
                    let t = i as f64 / n as f64;
                    out.push((
                        self.x + a.0 + t * (b.0 - a.0),
                        self.s + a.1 + t * (b.1 - a.1),
                    ));
                }
            }
        };
        match self.shape {
            MarkerShape::Round => {
                let r = self.size / 2.0;
                let m = 4 * n;
                for i in 0..m {
                    let t = std::f64::consts::TAU * i as f64 / m as f64;
                    out.push((self.x + r * t.cos(), self.s + r * t.sin()));
                }
            }
            MarkerShape::Square => {
                let h = self.size / 2.0;
                polygon(&[(-h, -h), (h, -h), (h, h), (-h, h)]);
            }
            MarkerShape::Triangle => {
                let ht = self.size * 3f64.sqrt() / 2.0;
                let a = self.size / 2.0;
                polygon(&[(-a, -ht / 3.0), (a, -ht / 3.0), (0.0, 2.0 * ht / 3.0)]);
            }
        }
        out
    }
}

/// One ray's answer.
#[derive(Debug, Clone, Copy)]
struct Sample {
    label: u8,
    /// surface coordinates of the hit (on the cylinder, whatever the label)
    x: f64,
    s: f64,
    /// noise-free linear intensity before vignetting
    intensity: f32,
}

/// The pose, once per frame: the camera origin and the rotation into F.
struct Scene {
    rot: Matrix3<f64>,
    origin: Vector3<f64>,
}

/// Renders the spacer camera's images for one camera and one appearance.
///
/// Everything that depends only on the camera (the rays, the vignetting, the image
/// circle) is computed once here; a frame costs one ray-cylinder intersection per
/// pixel plus the supersamples at edges.
#[derive(Debug, Clone)]
pub struct Renderer {
    camera: Camera,
    appearance: Appearance,
    radius: f64,
    inner: f64,
    outer: f64,
    markers: Vec<Marker>,
    /// the highlight's exponent, whole (`powi` is far cheaper than `powf` per ray)
    shininess: i32,
    width: usize,
    height: usize,
    /// unit ray per pixel centre; [`NO_RAY`] outside the image circle
    centre_rays: Vec<[f32; 3]>,
    /// unit ray per pixel corner, `(width + 1) × (height + 1)`, at `(i − ½, j − ½)`
    corner_rays: Vec<[f32; 3]>,
    /// vignetting × fixed unevenness per pixel
    gain: Vec<f32>,
    /// Gaussian taps of the defocus blur (empty: none)
    blur_taps: Vec<f32>,
    // scratch, reused across frames
    labels: Vec<u8>,
    hits: Vec<[f32; 2]>,
    intensity: Vec<f32>,
    blurred: Vec<f32>,
}

impl Renderer {
    /// Prepares a renderer: the ray table for the camera, the gain map.
    #[must_use]
    pub fn new(profile: &Profile, camera: &Camera, appearance: Appearance) -> Self {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let circle = appearance.image_circle_deg.to_radians();
        let ray = |u: f64, v: f64| -> [f32; 3] {
            match camera.unproject(u, v) {
                Some(d) if d.z.clamp(-1.0, 1.0).acos() < circle => {
                    [d.x as f32, d.y as f32, d.z as f32]
                }
                _ => NO_RAY,
            }
        };
        let mut centre_rays = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                centre_rays.push(ray(u as f64, v as f64));
            }
        }
        let mut corner_rays = Vec::with_capacity((w + 1) * (h + 1));
        for j in 0..=h {
            for i in 0..=w {
                corner_rays.push(ray(i as f64 - 0.5, j as f64 - 0.5));
            }
        }
        // the unevenness of the LED light: three slow waves, fixed per device
        let mut pattern_rng = rand_chacha::ChaCha8Rng::seed_from_u64(appearance.pattern_seed);
        let waves: Vec<(f64, f64, f64)> = (0..3)
            .map(|_| {
                let fu = pattern_rng.random_range(-1.5..1.5);
                let fv = pattern_rng.random_range(-1.5..1.5);
                (fu, fv, pattern_rng.random_range(0.0..std::f64::consts::TAU))
            })
            .collect();
        let gain = centre_rays
            .iter()
            .enumerate()
            .map(|(i, r)| {
                if !has_ray(r) {
                    return 0.0;
                }
                let off_axis = f64::from(r[2]).clamp(-1.0, 1.0).acos() / circle;
                let (u, v) = ((i % w) as f64 / w as f64, (i / w) as f64 / h as f64);
                let wave: f64 = waves
                    .iter()
                    .map(|&(fu, fv, ph)| (std::f64::consts::TAU * (fu * u + fv * v) + ph).cos())
                    .sum::<f64>()
                    / 3.0;
                let vignette = 1.0 - f64::from(appearance.vignetting) * off_axis * off_axis;
                (vignette * (1.0 + f64::from(appearance.unevenness) * wave)).max(0.0) as f32
            })
            .collect();
        let sigma = f64::from(appearance.defocus_px) * w as f64 / 240.0;
        let blur_taps = if sigma > 0.05 {
            let r = (3.0 * sigma).ceil() as i32;
            let taps: Vec<f64> = (-r..=r)
                .map(|k| (-(f64::from(k).powi(2)) / (2.0 * sigma * sigma)).exp())
                .collect();
            let sum: f64 = taps.iter().sum();
            taps.iter().map(|t| (t / sum) as f32).collect()
        } else {
            Vec::new()
        };
        let f = &profile.femoral;
        Self {
            camera: *camera,
            appearance,
            radius: f.condyle_radius_mm,
            inner: f.condyle_inner_x_mm,
            outer: f.condyle_outer_x_mm,
            markers: Marker::from_profile(profile),
            shininess: appearance.shininess.round().clamp(1.0, 1000.0) as i32,
            width: w,
            height: h,
            centre_rays,
            corner_rays,
            gain,
            blur_taps,
            labels: vec![LABEL_INVALID; w * h],
            hits: vec![[0.0; 2]; w * h],
            intensity: vec![0.0; w * h],
            blurred: vec![0.0; w * h],
        }
    }

    /// The camera it renders for.
    #[must_use]
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The appearance it renders with.
    #[must_use]
    pub fn appearance(&self) -> &Appearance {
        &self.appearance
    }

    /// Renders one frame's image for a pose; `rng` drives the sensor noise.
    pub fn render<R: Rng + ?Sized>(&mut self, pose: &Pose, rng: &mut R) -> Image {
        let mut pixels = vec![0u8; self.width * self.height * 2];
        self.render_into(pose, rng, &mut pixels);
        Image {
            width: self.width as u32,
            height: self.height as u32,
            pixels,
        }
    }

    /// Renders into a `width · height · 2` RGB565 buffer (rows 0–3 are zeroed).
    ///
    /// # Panics
    /// If the buffer has the wrong length (a programming error).
    pub fn render_into<R: Rng + ?Sized>(&mut self, pose: &Pose, rng: &mut R, pixels: &mut [u8]) {
        assert_eq!(
            pixels.len(),
            self.width * self.height * 2,
            "pixel buffer size"
        );
        self.trace(pose, None);
        self.finish(rng, pixels);
    }

    /// The noise-free linear intensity of every pixel (before blur), for inspection.
    pub fn intensity(&mut self, pose: &Pose) -> &[f32] {
        self.trace(pose, None);
        &self.intensity
    }

    /// The coverage of every marker that shows at all, from the same ray casting and
    /// supersampling as [`Self::render`] but without blur or noise. Its centroid is
    /// where an ideal detector would put the marker.
    pub fn marker_coverage(&mut self, pose: &Pose) -> Vec<MarkerCoverage> {
        let mut cov: Vec<MarkerCoverage> = self
            .markers
            .iter()
            .map(|m| MarkerCoverage {
                id: m.id,
                pixels: Vec::new(),
            })
            .collect();
        self.trace(pose, Some(&mut cov));
        cov.retain(|c| !c.pixels.is_empty());
        cov
    }

    fn scene(pose: &Pose) -> Scene {
        Scene {
            rot: pose.rotation,
            origin: -(pose.rotation * pose.translation),
        }
    }

    /// Casts one ray (direction already turned into F, any length) and shades its hit.
    fn cast(&self, scene: &Scene, d_f: Vector3<f64>) -> Sample {
        let o = &scene.origin;
        let a = d_f.y * d_f.y + d_f.z * d_f.z;
        let b = o.y * d_f.y + o.z * d_f.z;
        let c = o.y * o.y + o.z * o.z - self.radius * self.radius;
        let disc = b * b - a * c;
        let miss = Sample {
            label: LABEL_MISS,
            x: f64::NAN,
            s: f64::NAN,
            intensity: self.appearance.shell_level * self.appearance.exposure,
        };
        if a <= 0.0 || disc < 0.0 {
            return miss;
        }
        let sq = disc.sqrt();
        // the nearer root in front of the camera (the camera is outside the cylinder)
        let t = if (-b - sq) / a > 0.0 {
            (-b - sq) / a
        } else {
            (-b + sq) / a
        };
        if t <= 0.0 {
            return miss;
        }
        let p = o + d_f * t;
        let s = self.radius * fast_atan2(p.y, -p.z);
        let ax = p.x.abs();
        if ax > self.outer {
            return Sample { x: p.x, s, ..miss };
        }
        if ax < self.inner {
            return Sample {
                label: LABEL_NOTCH,
                x: p.x,
                s,
                intensity: self.appearance.notch_level * self.appearance.exposure,
            };
        }
        let len = d_f.norm();
        let dist = t * len;
        // normal (0, y, z)/R; view vector −d/|d|
        let cos_i = (-(p.y * d_f.y + p.z * d_f.z) / (self.radius * len)).max(0.0);
        let falloff = (REFERENCE_DISTANCE_MM / dist).powi(2);
        let ap = &self.appearance;
        let marker = self
            .markers
            .iter()
            .position(|m| (s - m.s).abs() <= m.bound && m.sdf(p.x, s) <= 0.0);
        let (label, intensity) = if let Some(k) = marker {
            (
                LABEL_MARKER + k as u8,
                ap.surface_ambient + ap.marker_albedo * (cos_i * falloff) as f32,
            )
        } else {
            let diffuse = ap.metal_albedo * (cos_i * falloff) as f32;
            let spec = if ap.highlight > 0.0 {
                ap.highlight * (cos_i.powi(self.shininess) * falloff.sqrt()) as f32
            } else {
                0.0
            };
            (LABEL_METAL, ap.surface_ambient + diffuse + spec)
        };
        Sample {
            label,
            x: p.x,
            s,
            intensity: intensity * ap.exposure,
        }
    }

    /// Whether a surface pixel's footprint may hold a condyle's edge.
    fn near_condyle_edge(&self, x: f64, foot: f64) -> bool {
        let ax = x.abs();
        (ax - self.inner).abs() < foot || (ax - self.outer).abs() < foot
    }

    /// Whether a surface pixel's footprint may hold a marker's boundary.
    fn near_marker(&self, x: f64, s: f64, foot: f64) -> bool {
        self.markers
            .iter()
            .any(|m| (s - m.s).abs() <= m.bound + foot && m.sdf(x, s).abs() < foot)
    }

    /// Pass 1 and 2: centre samples, then supersampling where an edge may cross.
    fn trace(&mut self, pose: &Pose, mut coverage: Option<&mut Vec<MarkerCoverage>>) {
        let scene = Self::scene(pose);
        let (w, h) = (self.width, self.height);
        let mut labels = std::mem::take(&mut self.labels);
        let mut hits = std::mem::take(&mut self.hits);
        let mut intensity = std::mem::take(&mut self.intensity);
        labels.fill(LABEL_INVALID);
        intensity.fill(0.0);
        for i in FORCE_ROWS * w..w * h {
            let r = self.centre_rays[i];
            if !has_ray(&r) {
                continue;
            }
            let smp = self.cast(
                &scene,
                scene.rot * Vector3::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2])),
            );
            labels[i] = smp.label;
            hits[i] = [smp.x as f32, smp.s as f32];
            intensity[i] = smp.intensity;
        }
        // The full grid where a marker's edge may cross (its centroid must be
        // unbiased); a coarser one at the other edges (silhouette, notch, condyle
        // ends), which only shape the image.
        let n_fine = usize::from(self.appearance.supersampling.max(1));
        let n_coarse = n_fine.min(3);
        for v in FORCE_ROWS..h {
            for u in 0..w {
                let i = v * w + u;
                let label = labels[i];
                if label == LABEL_INVALID {
                    continue;
                }
                let mut differs = false;
                let mut marker_edge = false;
                let mut foot = 0.0f64;
                // a surface neighbour of a pixel off the surface (silhouette, notch)
                let mut surface_neighbour: Option<[f32; 2]> = None;
                for dv in -1i32..=1 {
                    for du in -1i32..=1 {
                        let (uu, vv) = (u as i32 + du, v as i32 + dv);
                        if (du == 0 && dv == 0)
                            || uu < 0
                            || vv < FORCE_ROWS as i32
                            || uu >= w as i32
                            || vv >= h as i32
                        {
                            continue;
                        }
                        let j = vv as usize * w + uu as usize;
                        let lj = labels[j];
                        if lj == LABEL_INVALID {
                            continue;
                        }
                        differs |= lj != label;
                        marker_edge |= lj != label && (lj >= LABEL_MARKER || label >= LABEL_MARKER);
                        if lj >= LABEL_METAL && label < LABEL_METAL {
                            surface_neighbour = Some(hits[j]);
                        }
                        if label >= LABEL_METAL && lj >= LABEL_METAL && (du == 0 || dv == 0) {
                            let dx = f64::from(hits[j][0] - hits[i][0]);
                            let ds = f64::from(hits[j][1] - hits[i][1]);
                            foot = foot.max((dx * dx + ds * ds).sqrt());
                        }
                    }
                }
                if label >= LABEL_METAL && !marker_edge {
                    let foot = if foot > 0.0 { foot } else { 1.0 };
                    let (x, s) = (f64::from(hits[i][0]), f64::from(hits[i][1]));
                    marker_edge = self.near_marker(x, s, foot);
                    differs |= marker_edge || self.near_condyle_edge(x, foot);
                }
                if let (Some([x, s]), false) = (surface_neighbour, marker_edge) {
                    // a marker seen at grazing incidence may lie in a sliver by the
                    // horizon, within a pixel of a surface neighbour; the margin is far
                    // more than one pixel's footprint there
                    marker_edge = self.markers.iter().any(|m| {
                        (f64::from(s) - m.s).abs() <= m.bound + 2.0
                            && (f64::from(x) - m.x).abs() <= m.bound + 2.0
                    });
                }
                let n = if marker_edge { n_fine } else { n_coarse };
                let needs = n > 1 && differs;
                let inv = 1.0 / n as f64;
                let corners = [
                    self.corner_rays[v * (w + 1) + u],
                    self.corner_rays[v * (w + 1) + u + 1],
                    self.corner_rays[(v + 1) * (w + 1) + u],
                    self.corner_rays[(v + 1) * (w + 1) + u + 1],
                ];
                if !needs || !corners.iter().all(has_ray) {
                    if let (Some(cov), true) = (coverage.as_deref_mut(), label >= LABEL_MARKER) {
                        cov[usize::from(label - LABEL_MARKER)]
                            .pixels
                            .push((u as u32, v as u32, 1.0));
                    }
                    continue;
                }
                // the corner rays turned into F once; sub-pixel rays blend them (the rotation
                // is linear, so blending before or after it is the same)
                let corners = corners.map(|c| {
                    scene.rot * Vector3::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2]))
                });
                let mut sum = 0.0f32;
                let mut counts = [0u16; 16];
                for sv in 0..n {
                    let fv = (sv as f64 + 0.5) * inv;
                    for su in 0..n {
                        let fu = (su as f64 + 0.5) * inv;
                        let top = corners[0] * (1.0 - fu) + corners[1] * fu;
                        let bottom = corners[2] * (1.0 - fu) + corners[3] * fu;
                        let smp = self.cast(&scene, top * (1.0 - fv) + bottom * fv);
                        sum += smp.intensity;
                        if smp.label >= LABEL_MARKER {
                            let k = usize::from(smp.label - LABEL_MARKER);
                            if k < counts.len() {
                                counts[k] += 1;
                            }
                        }
                    }
                }
                intensity[i] = sum / (n * n) as f32;
                if let Some(cov) = coverage.as_deref_mut() {
                    for (k, &c) in counts.iter().enumerate().take(cov.len()) {
                        if c > 0 {
                            cov[k]
                                .pixels
                                .push((u as u32, v as u32, f32::from(c) / (n * n) as f32));
                        }
                    }
                }
            }
        }
        self.labels = labels;
        self.hits = hits;
        self.intensity = intensity;
    }

    /// Vignetting, defocus, noise, the image circle and RGB565.
    fn finish<R: Rng + ?Sized>(&mut self, rng: &mut R, pixels: &mut [u8]) {
        let (w, h) = (self.width, self.height);
        for (x, g) in self.intensity.iter_mut().zip(&self.gain) {
            *x *= g;
        }
        if !self.blur_taps.is_empty() {
            blur_rows(&self.intensity, &mut self.blurred, w, h, &self.blur_taps);
            blur_columns(&self.blurred, &mut self.intensity, w, h, &self.blur_taps);
        }
        pixels[..FORCE_ROWS * w * 2].fill(0);
        let ap = self.appearance;
        let noisy = ap.noise_sigma > 0.0 || ap.shot_noise > 0.0;
        for i in FORCE_ROWS * w..w * h {
            let out = &mut pixels[2 * i..2 * i + 2];
            if self.gain[i] <= 0.0 {
                out.fill(0);
                continue;
            }
            let mut x = self.intensity[i];
            if noisy {
                let n: f32 = rng.sample(StandardNormal);
                x += n * ap.noise_sigma_at(x);
            }
            // `as u8` saturates (and takes NaN to 0), so no clamp is needed
            let to8 = |t: f32| (x * t * 255.0 + 0.5) as u8;
            out.copy_from_slice(&pack_rgb8(to8(TINT[0]), to8(TINT[1]), to8(TINT[2])));
        }
    }
}

/// `atan2(y, x)` by Abramowitz & Stegun 4.4.49 (|error| ≤ 2·10⁻⁸ rad, smooth):
/// libm's `atan2` was a third of the frame time (perf), and 2·10⁻⁸ rad on a 20 mm
/// radius is 4·10⁻⁷ mm, far below a pixel.
fn fast_atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    if hi == 0.0 {
        return 0.0;
    }
    let a = lo / hi;
    let s = a * a;
    let mut r = a
        * (1.0
            + s * (-0.333_331_452_8
                + s * (0.199_935_508_5
                    + s * (-0.142_088_994_4
                        + s * (0.106_562_639_3
                            + s * (-0.075_289_640_0
                                + s * (0.042_909_613_8
                                    + s * (-0.016_165_736_7 + s * 0.002_866_225_7))))))));
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 { -r } else { r }
}

/// Separable Gaussian along rows, edges clamped. Written here because it is a
/// dozen lines and runs on the simulator's own float buffer (no image crate type).
fn blur_rows(src: &[f32], dst: &mut [f32], w: usize, h: usize, taps: &[f32]) {
    let r = taps.len() / 2;
    for v in FORCE_ROWS..h {
        let row = &src[v * w..(v + 1) * w];
        for u in 0..w {
            let mut acc = 0.0;
            for (k, &t) in taps.iter().enumerate() {
                let uu = (u + k).saturating_sub(r).min(w - 1);
                acc += t * row[uu];
            }
            dst[v * w + u] = acc;
        }
    }
}

/// Separable Gaussian along columns (the image proper only), edges clamped.
fn blur_columns(src: &[f32], dst: &mut [f32], w: usize, h: usize, taps: &[f32]) {
    let r = taps.len() / 2;
    for v in FORCE_ROWS..h {
        let out = &mut dst[v * w..(v + 1) * w];
        out.fill(0.0);
        for (k, &t) in taps.iter().enumerate() {
            let vv = (v + k).saturating_sub(r).clamp(FORCE_ROWS, h - 1);
            let row = &src[vv * w..(vv + 1) * w];
            for (o, &s) in out.iter_mut().zip(row) {
                *o += t * s;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::Profile;

    #[test]
    fn fast_atan2_matches_libm() {
        let mut worst = 0.0f64;
        for i in -200..=200 {
            for j in -200..=200 {
                let (y, x) = (f64::from(i) * 0.37, f64::from(j) * 0.53);
                worst = worst.max((fast_atan2(y, x) - y.atan2(x)).abs());
            }
        }
        assert!(worst < 5e-8, "{worst}");
    }

    #[test]
    fn triangle_sdf_has_apex_towards_increasing_alpha() {
        let p = Profile::reference();
        let m = Marker::from_profile(&p)
            .into_iter()
            .find(|m| m.shape == MarkerShape::Triangle)
            .unwrap();
        let ht = 6.0 * 3f64.sqrt() / 2.0;
        // apex at +2h/3, base at −h/3 (the centroid is the control point)
        assert!(m.sdf(m.x, m.s + 2.0 * ht / 3.0 - 1e-6) < 0.0);
        assert!(m.sdf(m.x, m.s + 2.0 * ht / 3.0 + 1e-3) > 0.0);
        assert!(m.sdf(m.x, m.s - ht / 3.0 + 1e-6) < 0.0);
        assert!(m.sdf(m.x, m.s - ht / 3.0 - 1e-3) > 0.0);
        assert!(m.sdf(m.x + 3.0 - 1e-3, m.s - ht / 3.0 + 1e-4) < 0.0);
        assert!(m.sdf(m.x + 3.0 + 1e-2, m.s - ht / 3.0 + 1e-4) > 0.0);
    }
}
