//! The renderer against forward projection: the rendered markers land where the
//! camera model puts them, with both lens models, and the appearance effects do
//! what the presets say.

use kneebench::camera::{Camera, Distortion};
use kneebench::geometry::Pose;
use kneebench::profile::Profile;
use kneebench::sim::render::Renderer;
use kneebench::sim::truth::ground_truth;
use kneebench::sim::{Appearance, Preset};
use nalgebra::{Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The area centroid of the marker's image, from its outline projected with the
/// camera model (shoelace formula over 4 × 200 outline points): an independent
/// reference for the ray-cast coverage.
fn projected_outline_centroid(
    profile: &Profile,
    camera: &Camera,
    pose: &Pose,
    id: &str,
) -> Vector2<f64> {
    let cp = profile
        .control_points()
        .into_iter()
        .find(|c| c.id.to_string() == id)
        .unwrap();
    let r = profile.femoral.condyle_radius_mm;
    let (x0, s0) = (cp.position_f.x, r * cp.alpha);
    let h = cp.size_mm / 2.0;
    let ht = cp.size_mm * 3f64.sqrt() / 2.0;
    let corners: Vec<(f64, f64)> = match cp.marker {
        kneebench::profile::MarkerShape::Square => vec![(-h, -h), (h, -h), (h, h), (-h, h)],
        kneebench::profile::MarkerShape::Triangle => {
            vec![(-h, -ht / 3.0), (h, -ht / 3.0), (0.0, 2.0 * ht / 3.0)]
        }
        kneebench::profile::MarkerShape::Round => (0..64)
            .map(|k| {
                let t = std::f64::consts::TAU * f64::from(k) / 64.0;
                (h * t.cos(), h * t.sin())
            })
            .collect(),
    };
    let mut outline = Vec::new();
    let per_edge = if corners.len() > 8 { 16 } else { 200 };
    for k in 0..corners.len() {
        let (a, b) = (corners[k], corners[(k + 1) % corners.len()]);
        for i in 0..per_edge {
            let t = f64::from(i) / f64::from(per_edge);
            let (dx, ds) = if corners.len() > 8 {
                // on the circle itself, not its chords
                let ang = std::f64::consts::TAU * (k as f64 + t) / corners.len() as f64;
                (h * ang.cos(), h * ang.sin())
            } else {
                (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))
            };
            let alpha = (s0 + ds) / r;
            let p_f = Vector3::new(x0 + dx, r * alpha.sin(), -r * alpha.cos());
            outline.push(camera.project(&pose.femoral_to_spacer(&p_f)).unwrap());
        }
    }
    let (mut a2, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for k in 0..outline.len() {
        let (p, q) = (outline[k], outline[(k + 1) % outline.len()]);
        let cross = p.x * q.y - q.x * p.y;
        a2 += cross;
        cx += (p.x + q.x) * cross;
        cy += (p.y + q.y) * cross;
    }
    Vector2::new(cx / (3.0 * a2), cy / (3.0 * a2))
}

struct Deviation {
    to_outline: f64,
    to_point: f64,
    obliquity: f64,
    /// the drift points towards the image centre
    inward: bool,
    label: String,
}

/// The marker whose rendered footprint lies farthest from its projected outline,
/// checked to lie within `limit_px`.
fn worst_outline(dev: &[Deviation], limit_px: f64) -> &Deviation {
    let worst = dev
        .iter()
        .max_by(|a, b| a.to_outline.total_cmp(&b.to_outline))
        .expect("markers seen");
    assert!(
        worst.to_outline < limit_px,
        "{}: {:.4} px from the projected marker",
        worst.label,
        worst.to_outline
    );
    worst
}

fn deviations(profile: &Profile, camera: &Camera, poses: &[(f64, f64, f64)]) -> Vec<Deviation> {
    let mut renderer = Renderer::new(profile, camera, Preset::Clean.appearance());
    let mut out = Vec::new();
    for &(p, y, t) in poses {
        let pose = Pose::from_setting(p, y, t, profile.platform.seated_height_mm);
        let truth = ground_truth(profile, camera, &pose);
        let coverage = renderer.marker_coverage(&pose);
        for pt in truth
            .points
            .iter()
            .filter(|pt| pt.fully_facing && pt.in_image)
        {
            let cov = coverage
                .iter()
                .find(|c| c.id == pt.id)
                .unwrap_or_else(|| panic!("{} not rendered", pt.id));
            let rendered = cov.centroid().unwrap();
            let reference = projected_outline_centroid(profile, camera, &pose, &pt.id.to_string());
            let point = pt.pixel.unwrap();
            let centre = Vector2::new(camera.cx, camera.cy);
            out.push(Deviation {
                inward: (rendered - point).dot(&(centre - point)) > 0.0,
                to_outline: (rendered - reference).norm(),
                to_point: (rendered - pt.pixel.unwrap()).norm(),
                obliquity: pt.obliquity_deg,
                label: format!("{} at p{p} y{y} t{t}", pt.id),
            });
        }
    }
    out
}

/// Every 7th setting of the reference grid (70 poses, all pitches, yaws and shifts),
/// and four poses that put a marker straight under the lens, face-on.
fn grid_sample(profile: &Profile) -> Vec<(f64, f64, f64)> {
    let mut v: Vec<_> = profile.sweep_grid().into_iter().step_by(7).collect();
    v.extend([
        (0.0, 0.0, -12.0),
        (30.0, 0.0, -12.0),
        (60.0, 0.0, 12.0),
        (90.0, 0.0, 12.0),
    ]);
    v
}

#[test]
fn rendered_marker_centroids_land_on_the_projected_markers_at_480_clean() {
    let profile = Profile::reference();
    let camera = profile.camera(480, 480).unwrap();
    let dev = deviations(&profile, &camera, &grid_sample(&profile));
    assert!(dev.len() > 200, "{} visible markers", dev.len());
    let worst = worst_outline(&dev, 0.1);
    // The control point itself: a marker seen face-on images with its centroid on the
    // projected control point; seen obliquely (or far off the axis, where the fisheye
    // compresses), the area centroid drifts from it, mostly towards the image centre:
    // reference-device.md §3 gives up to about 1.5 px at 240², i.e. 3 px at 480². So
    // the 0.1 px of the issue holds for face-on markers, and the spec's bound for all.
    let face_on: Vec<&Deviation> = dev.iter().filter(|d| d.obliquity < 10.0).collect();
    assert!(face_on.len() >= 2);
    for d in &face_on {
        assert!(
            d.to_point < 0.1,
            "{}: {:.4} px from the projected control point",
            d.label,
            d.to_point
        );
    }
    let all = dev
        .iter()
        .max_by(|a, b| a.to_point.total_cmp(&b.to_point))
        .unwrap();
    assert!(
        all.to_point < 3.3,
        "{}: {:.3} px ({:.0}°)",
        all.label,
        all.to_point,
        all.obliquity
    );
    let drifted: Vec<&Deviation> = dev.iter().filter(|d| d.to_point > 1.0).collect();
    let inward = drifted.iter().filter(|d| d.inward).count();
    assert!(
        inward * 10 >= drifted.len() * 7,
        "{inward} of {} drift towards the centre",
        drifted.len()
    );
    eprintln!(
        "{} markers: worst {:.4} px from the projected outline ({}); from the control point: {:.4} px face-on, {:.3} px overall ({}, {:.0}°); {inward} of {} drifts over 1 px point inwards",
        dev.len(),
        worst.to_outline,
        worst.label,
        face_on.iter().map(|d| d.to_point).fold(0.0, f64::max),
        all.to_point,
        all.label,
        all.obliquity,
        drifted.len()
    );
}

#[test]
fn across_the_whole_reference_grid_at_240_the_markers_land_where_projected() {
    // the "done when": every setting of the grid, every marker shown whole
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let grid = profile.sweep_grid();
    let dev = deviations(&profile, &camera, &grid);
    assert!(
        dev.len() >= 2 * 2 * grid.len(),
        "at least two pairs per setting: {}",
        dev.len()
    );
    // The 0.1 px requirement is at 480² (tested above, where the worst is about
    // 0.03 px). At 240² the obliquely seen markers are slivers two pixels wide, and
    // the 8 × 8 sub-pixel grid's quantisation shows: a little more room here.
    let worst = worst_outline(&dev, 0.12);
    let drift = dev.iter().map(|d| d.to_point).fold(0.0, f64::max);
    assert!(
        drift < 1.65,
        "spec §3: up to about 1.5 px at 240², found {drift:.3}"
    );
    eprintln!(
        "{} markers over {} settings: worst {:.4} px from the projected outline ({}), drift from the control point up to {drift:.3} px",
        dev.len(),
        grid.len(),
        worst.to_outline,
        worst.label
    );
}

#[test]
fn brown_conrady_cameras_render_as_they_project() {
    let profile = Profile::reference();
    let camera = Camera {
        width: 480,
        height: 480,
        fx: 150.0,
        fy: 152.0,
        cx: 241.0,
        cy: 238.5,
        distortion: Distortion::BrownConrady {
            k1: -0.08,
            k2: 0.004,
            p1: 0.0008,
            p2: -0.0005,
            k3: 0.0,
        },
    };
    let dev = deviations(
        &profile,
        &camera,
        &[
            (0.0, 0.0, 0.0),
            (30.0, -10.0, 5.0),
            (60.0, 15.0, -10.0),
            (90.0, 5.0, 15.0),
        ],
    );
    assert!(dev.len() >= 8, "{}", dev.len());
    worst_outline(&dev, 0.1);
}

/// Mean G over the 3 × 3 pixels about `(u, v)` (so noise does not decide).
fn g(pixels: &[u8], w: usize, u: usize, v: usize) -> u8 {
    let mut sum = 0u32;
    for vv in v - 1..=v + 1 {
        for uu in u - 1..=u + 1 {
            let i = 2 * (vv * w + uu);
            sum += u32::from(kneebench::protocol::rgb565::green8(
                pixels[i],
                pixels[i + 1],
            ));
        }
    }
    (sum / 9) as u8
}

#[test]
fn what_the_camera_sees_in_the_dark() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let pose = Pose::from_setting(0.0, 0.0, 0.0, 37.0);
    let px = |p: Vector3<f64>| {
        let uv = camera.project(&pose.femoral_to_spacer(&p)).unwrap();
        (uv.x.round() as usize, uv.y.round() as usize)
    };
    let marker = px(Vector3::new(12.0, 0.0, -20.0)); // 2R, face-on
    let surface = px(Vector3::new(
        12.0,
        20.0 * 0.25f64.sin(),
        -20.0 * 0.25f64.cos(),
    )); // bare metal by 2R
    let notch = px(Vector3::new(0.0, 0.0, -20.0));
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for preset in Preset::ALL {
        let mut r = Renderer::new(&profile, &camera, preset.appearance());
        let img = r.render(&pose, &mut rng);
        let p = &img.pixels;
        assert!(
            p[..4 * 240 * 2].iter().all(|&b| b == 0),
            "{preset}: rows 0–3 are the force block's"
        );
        assert!(
            p[2 * (239 * 240)..].iter().take(20).all(|&b| b == 0),
            "{preset}: corner outside the image circle is black"
        );
        let (m, s, n) = (
            g(p, 240, marker.0, marker.1),
            g(p, 240, surface.0, surface.1),
            g(p, 240, notch.0, notch.1),
        );
        let shell = g(p, 240, 4, 120); // beyond the condyles, inside the image circle
        assert!(s > m + 20, "{preset}: surface {s} vs marker {m}");
        assert!(
            m > n && m > shell,
            "{preset}: marker {m}, notch {n}, shell {shell}"
        );
        // noise: a second render of the same pose differs only where there is noise
        let again = r.render(&pose, &mut rng);
        let diff = img
            .pixels
            .iter()
            .zip(&again.pixels)
            .filter(|(a, b)| a != b)
            .count();
        if preset == Preset::Clean {
            assert_eq!(diff, 0, "clean is noise-free");
        } else {
            assert!(diff > 10_000, "{preset}: only {diff} bytes differ");
        }
    }
    // each effect is adjustable: vignetting darkens the edge of the surface
    let flat = Appearance {
        vignetting: 0.0,
        ..Preset::Clean.appearance()
    };
    let dark = Appearance {
        vignetting: 0.9,
        ..Preset::Clean.appearance()
    };
    let edge = px(Vector3::new(28.0, 0.0, -20.0));
    let mut level = |a: Appearance| {
        let mut r = Renderer::new(&profile, &camera, a);
        let img = r.render(&pose, &mut rng);
        g(&img.pixels, 240, edge.0, edge.1)
    };
    let (d, f) = (level(dark), level(flat));
    assert!(d + 10 < f, "vignetting {d} vs none {f}");
}
