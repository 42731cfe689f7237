//! PNG plots of a run's logs (`kneebench report DIR`), drawn with plotters into a
//! buffer and saved with `image` (plotters' own encoder pulls an older `image`).
//!
//! - `errors_vs_setting.png`: pitch, yaw and tx error against the setting (the
//!   paper's Figure 16);
//! - `imbalance.png`: measured against applied imbalance (Figure 17), when loads exist;
//! - `trajectory.png`: the kinetic trajectory of P, YOZ and XOY views (Figure 18);
//! - `heatmap_pitch_tx.png`, `heatmap_pitch_yaw.png`: mean |pitch error| over the grid;
//! - `force_agreement.png`: Bland–Altman of the compartment forces against the
//!   platform's load cells, when settings carry loads ([`agreement_png`]);
//! - `contact.png`: each compartment's contact centroid and force centre of pressure
//!   (`contact.md` §2–3), `x` and `y`, frame by frame over the run (a sweep or a
//!   kinetic segment), where they agree and where they part.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::analysis::FrameRecord;

/// Why a plot could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The log could not be read (the message names it).
    #[error(transparent)]
    Read(#[from] super::Error),
    /// Drawing or saving failed.
    #[error("plot {path:?}: {message}")]
    Draw {
        /// the file
        path: PathBuf,
        /// what was wrong
        message: String,
    },
}

/// The `frames.csv` columns the plots use, one row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlotRow {
    /// the setting in force was a `setting`
    pub under_setting: bool,
    /// estimates
    pub pitch: Option<f64>,
    /// estimates
    pub yaw: Option<f64>,
    /// estimates
    pub tx: Option<f64>,
    /// settings
    pub gt_pitch: Option<f64>,
    /// settings
    pub gt_yaw: Option<f64>,
    /// settings
    pub gt_tx: Option<f64>,
    /// trajectory point P
    pub p: Option<[f64; 3]>,
    /// measured imbalance
    pub imbalance: Option<f64>,
    /// applied imbalance
    pub gt_imbalance: Option<f64>,
    /// contact centroid per compartment, `[medial, lateral]`, mm
    pub centroid: [Option<(f64, f64)>; 2],
    /// centre of pressure per compartment, `[medial, lateral]`, mm
    pub cop: [Option<(f64, f64)>; 2],
}

impl From<&FrameRecord> for PlotRow {
    fn from(r: &FrameRecord) -> Self {
        let pose = r.pose();
        let setting = r.truth.setting();
        let finite = |v: f64| v.is_finite().then_some(v);
        Self {
            under_setting: setting.is_some(),
            pitch: pose.and_then(|p| finite(p.pitch_deg)),
            yaw: pose.and_then(|p| finite(p.yaw_deg)),
            tx: pose.and_then(|p| finite(p.t_mm[0])),
            gt_pitch: setting.and_then(|s| s.pitch_deg),
            gt_yaw: setting.and_then(|s| s.yaw_deg),
            gt_tx: setting.and_then(|s| s.tx_mm),
            p: pose
                .map(|p| p.p_mm)
                .filter(|p| p.iter().all(|v| v.is_finite())),
            imbalance: r.forces.as_ref().map(crate::analysis::Forces::imbalance_n),
            gt_imbalance: setting
                .and_then(|s| s.medial_n.zip(s.lateral_n))
                .map(|(m, l)| m - l),
            centroid: [0, 1].map(|k| r.contact.contact.and_then(|c| c[k].centroid_mm)),
            cop: r.contact.cop_mm,
        }
    }
}

/// Reads `frames.csv` (through [`super::resume::records`], the one reader of the log).
pub fn read_frames(path: &Path) -> Result<Vec<PlotRow>, PlotError> {
    let records = super::resume::records(path)?;
    Ok(records.iter().map(PlotRow::from).collect())
}

/// Registers the bundled sans-serif font with plotters, once.
pub(crate) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // plotters has no font of its own with `ab_glyph`: use a bundled one
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
    });
}

/// The PNG of an RGB buffer (`path` names it in errors). The encoder is given
/// the same pixels and settings every time, so the same buffer gives the same bytes.
fn png(buf: &[u8], w: u32, h: u32, path: &Path) -> Result<Vec<u8>, PlotError> {
    use image::ImageEncoder as _;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(buf, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| draw_err(path)(&e))?;
    Ok(out)
}

fn save(buf: &[u8], w: u32, h: u32, path: &Path) -> Result<(), PlotError> {
    let bytes = png(buf, w, h, path)?;
    std::fs::write(path, bytes).map_err(|e| draw_err(path)(&e))
}

fn draw_err(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> PlotError + '_ {
    move |e| PlotError::Draw {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

fn range(v: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    if lo.is_finite() && hi.is_finite() && hi > lo {
        let m = (hi - lo) * pad;
        (lo - m, hi + m)
    } else if lo.is_finite() {
        (lo - 1.0, lo + 1.0)
    } else {
        (-1.0, 1.0)
    }
}

type Pts = Vec<(f64, f64)>;
/// Picks `(setting, error)` of one axis from a row.
type ErrorOf = fn(&PlotRow) -> Option<(f64, f64)>;

/// A scatter chart of `(x, y)` points in `area`.
fn scatter<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    pts: &Pts,
    lines: &[Pts],
) -> Result<(), String> {
    let (x0, x1) = range(
        pts.iter()
            .map(|p| p.0)
            .chain(lines.iter().flatten().map(|p| p.0)),
        0.05,
    );
    let (y0, y1) = range(
        pts.iter()
            .map(|p| p.1)
            .chain(lines.iter().flatten().map(|p| p.1)),
        0.1,
    );
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .draw()
        .map_err(|e| e.to_string())?;
    for l in lines {
        chart
            .draw_series(LineSeries::new(l.iter().copied(), &BLACK))
            .map_err(|e| e.to_string())?;
    }
    chart
        .draw_series(
            pts.iter()
                .map(|&(x, y)| Circle::new((x, y), 2, BLUE.mix(0.6).filled())),
        )
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Makes every plot the rows allow into `dir`; returns the files written.
pub fn make_all(rows: &[PlotRow], dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let mut written = Vec::new();
    let settled: Vec<&PlotRow> = rows.iter().filter(|r| r.under_setting).collect();

    // Figure 16: error against setting, one panel per axis
    let path = dir.join("errors_vs_setting.png");
    let (w, h) = (1500u32, 500u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(&path)(&e))?;
        let panels = root.split_evenly((1, 3));
        let axes: [(&str, &str, ErrorOf); 3] = [
            ("pitch error", "pitch setting (°)", |r| {
                r.gt_pitch.zip(r.pitch).map(|(g, e)| (g, e - g))
            }),
            ("yaw error", "yaw setting (°)", |r| {
                r.gt_yaw.zip(r.yaw).map(|(g, e)| (g, e - g))
            }),
            ("mediolateral translation error", "tx setting (mm)", |r| {
                r.gt_tx.zip(r.tx).map(|(g, e)| (g, e - g))
            }),
        ];
        for (panel, (title, xl, f)) in panels.iter().zip(axes) {
            let pts: Pts = settled.iter().filter_map(|r| f(r)).collect();
            let unit = if xl.contains("mm") {
                "error (mm)"
            } else {
                "error (°)"
            };
            scatter(panel, title, xl, unit, &pts, &[]).map_err(|e| draw_err(&path)(&e))?;
        }
        root.present().map_err(|e| draw_err(&path)(&e))?;
    }
    save(&buf, w, h, &path)?;
    written.push(path);

    // Figure 17: measured against applied imbalance
    let imb: Pts = settled
        .iter()
        .filter_map(|r| r.gt_imbalance.zip(r.imbalance))
        .collect();
    if !imb.is_empty() {
        let path = dir.join("imbalance.png");
        let (w, h) = (700u32, 600u32);
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| draw_err(&path)(&e))?;
            let (lo, hi) = range(imb.iter().flat_map(|p| [p.0, p.1]), 0.05);
            let ideal = vec![(lo, lo), (hi, hi)];
            scatter(
                &root,
                "imbalance: measured against applied",
                "applied medial − lateral (N)",
                "measured (N)",
                &imb,
                std::slice::from_ref(&ideal),
            )
            .map_err(|e| draw_err(&path)(&e))?;
            root.present().map_err(|e| draw_err(&path)(&e))?;
        }
        save(&buf, w, h, &path)?;
        written.push(path);
    }

    // Figure 18: the kinetic trajectory of P
    let p: Vec<[f64; 3]> = rows.iter().filter_map(|r| r.p).collect();
    if !p.is_empty() {
        let path = dir.join("trajectory.png");
        let (w, h) = (1200u32, 550u32);
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| draw_err(&path)(&e))?;
            let panels = root.split_evenly((1, 2));
            let yoz: Pts = p.iter().map(|q| (q[1], q[2])).collect();
            let xoy: Pts = p.iter().map(|q| (q[0], q[1])).collect();
            scatter(
                &panels[0],
                "trajectory of P, YOZ view",
                "y (mm)",
                "z (mm)",
                &yoz,
                std::slice::from_ref(&yoz),
            )
            .map_err(|e| draw_err(&path)(&e))?;
            scatter(
                &panels[1],
                "trajectory of P, XOY view",
                "x (mm)",
                "y (mm)",
                &xoy,
                std::slice::from_ref(&xoy),
            )
            .map_err(|e| draw_err(&path)(&e))?;
            root.present().map_err(|e| draw_err(&path)(&e))?;
        }
        save(&buf, w, h, &path)?;
        written.push(path);
    }

    // contact centroid and centre of pressure, frame by frame
    if rows
        .iter()
        .any(|r| r.centroid.iter().chain(&r.cop).any(Option::is_some))
    {
        let path = dir.join("contact.png");
        contact_plot(rows, &path)?;
        written.push(path);
    }

    // accuracy heat maps over the grid
    for (name, bytes) in heatmaps(rows)? {
        let path = dir.join(name);
        std::fs::write(&path, bytes).map_err(|e| draw_err(&path)(&e))?;
        written.push(path);
    }
    Ok(written)
}

/// The heat maps of mean |pitch error| over pitch × tx and pitch × yaw, by file
/// name, as PNG (none where no frame under a setting has a pose).
pub fn heatmaps(rows: &[PlotRow]) -> Result<Vec<(&'static str, Vec<u8>)>, PlotError> {
    register_font();
    let settled: Vec<&PlotRow> = rows.iter().filter(|r| r.under_setting).collect();
    let mut out = Vec::new();
    for (name, other, label, key) in [
        (
            "heatmap_pitch_tx.png",
            "tx setting (mm)",
            "tx",
            (|r: &PlotRow| r.gt_tx) as fn(&PlotRow) -> Option<f64>,
        ),
        (
            "heatmap_pitch_yaw.png",
            "yaw setting (°)",
            "yaw",
            |r: &PlotRow| r.gt_yaw,
        ),
    ] {
        let mut cells: BTreeMap<(i64, i64), (f64, u32)> = BTreeMap::new();
        for r in &settled {
            if let (Some(gp), Some(go), Some(e)) = (r.gt_pitch, key(r), r.pitch) {
                let c = cells
                    .entry(((gp * 100.0).round() as i64, (go * 100.0).round() as i64))
                    .or_default();
                c.0 += (e - gp).abs();
                c.1 += 1;
            }
        }
        if cells.is_empty() {
            continue;
        }
        out.push((name, heatmap(&cells, other, label, Path::new(name))?));
    }
    Ok(out)
}

/// The name of the force agreement plot.
pub const AGREEMENT_PNG: &str = "force_agreement.png";

/// The Bland–Altman plot of the compartment forces against the load cells
/// ([`crate::analysis::agreement`]): per compartment the difference (spacer − load
/// cell) against the mean of the two, with the bias, the 95 % limits of agreement
/// and the proportional-bias line; `None` where no setting carried loads.
pub fn agreement_png(records: &[FrameRecord]) -> Result<Option<Vec<u8>>, PlotError> {
    use crate::analysis::agreement::{COMPARTMENTS, bland_altman, force_pairs};
    let pairs = force_pairs(records);
    if pairs.iter().all(Vec::is_empty) {
        return Ok(None);
    }
    register_font();
    let path = Path::new(AGREEMENT_PNG);
    let (w, h) = (1200u32, 520u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(path)(&e))?;
        let panels = root.split_evenly((1, 2));
        for ((panel, name), p) in panels.iter().zip(COMPARTMENTS).zip(&pairs) {
            let pts: Pts = p.iter().map(|(a, b)| ((a + b) / 2.0, a - b)).collect();
            let mut lines = Vec::new();
            if let Some(ba) = bland_altman(name, p) {
                let (x0, x1) = range(pts.iter().map(|q| q.0), 0.0);
                let level = |y: f64| vec![(x0, y), (x1, y)];
                lines.push(level(ba.difference.mean));
                lines.extend(ba.loa_low.map(level));
                lines.extend(ba.loa_high.map(level));
                if let (Some(b), Some(a)) = (ba.slope, ba.intercept) {
                    lines.push(vec![(x0, a + b * x0), (x1, a + b * x1)]);
                }
            }
            let title = format!("{name}: spacer − load cell (bias, 95 % limits, slope)");
            scatter(
                panel,
                &title,
                "mean of the two (N)",
                "difference (N)",
                &pts,
                &lines,
            )
            .map_err(|e| draw_err(path)(&e))?;
        }
        root.present().map_err(|e| draw_err(path)(&e))?;
    }
    png(&buf, w, h, path).map(Some)
}

fn heatmap(
    cells: &BTreeMap<(i64, i64), (f64, u32)>,
    other: &str,
    label: &str,
    path: &Path,
) -> Result<Vec<u8>, PlotError> {
    let xs: Vec<i64> = {
        let mut v: Vec<i64> = cells.keys().map(|k| k.0).collect();
        v.dedup();
        v.sort_unstable();
        v.dedup();
        v
    };
    let ys: Vec<i64> = {
        let mut v: Vec<i64> = cells.keys().map(|k| k.1).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let max = cells
        .values()
        .map(|(s, n)| s / f64::from(*n))
        .fold(1e-9, f64::max);
    let (w, h) = (900u32, 600u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(path)(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("mean |pitch error| over pitch × {label} (max {max:.3}°)"),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..xs.len() as f64 - 0.5, -0.5..ys.len() as f64 - 0.5)
            .map_err(|e| draw_err(path)(&e))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("pitch setting (°)")
            .y_desc(other)
            .x_labels(xs.len())
            .y_labels(ys.len())
            .x_label_formatter(&|v| cell_label(&xs, *v))
            .y_label_formatter(&|v| cell_label(&ys, *v))
            .draw()
            .map_err(|e| draw_err(path)(&e))?;
        chart
            .draw_series(cells.iter().map(|(k, (s, n))| {
                let xi = xs.iter().position(|v| *v == k.0).unwrap_or(0) as f64;
                let yi = ys.iter().position(|v| *v == k.1).unwrap_or(0) as f64;
                let t = (s / f64::from(*n) / max).clamp(0.0, 1.0);
                let color = RGBColor(
                    (255.0 * t) as u8,
                    (80.0 + 120.0 * (1.0 - t)) as u8,
                    (255.0 * (1.0 - t)) as u8,
                );
                Rectangle::new([(xi - 0.5, yi - 0.5), (xi + 0.5, yi + 0.5)], color.filled())
            }))
            .map_err(|e| draw_err(path)(&e))?;
        root.present().map_err(|e| draw_err(path)(&e))?;
    }
    png(&buf, w, h, path)
}

/// The grid value of a cell index, for tick labels at cell centres.
fn cell_label(values: &[i64], at: f64) -> String {
    let i = at.round();
    if (at - i).abs() > 0.01 || i < 0.0 {
        return String::new();
    }
    values
        .get(i as usize)
        .map_or(String::new(), |v| format!("{}", *v as f64 / 100.0))
}

/// `contact.png`: a panel per compartment and axis, the centroid and the centre of
/// pressure against the frame's place in the log.
fn contact_plot(rows: &[PlotRow], path: &Path) -> Result<(), PlotError> {
    let (w, h) = (1400u32, 800u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(path)(&e))?;
        let panels = root.split_evenly((2, 2));
        for (i, panel) in panels.iter().enumerate() {
            let (axis, k) = (i / 2, i % 2);
            let pick = |p: Option<(f64, f64)>| p.map(|q| if axis == 0 { q.0 } else { q.1 });
            let centroid: Pts = rows
                .iter()
                .enumerate()
                .filter_map(|(n, r)| pick(r.centroid[k]).map(|v| (n as f64, v)))
                .collect();
            let cop: Pts = rows
                .iter()
                .enumerate()
                .filter_map(|(n, r)| pick(r.cop[k]).map(|v| (n as f64, v)))
                .collect();
            let side = if k == 0 { "medial" } else { "lateral" };
            let xy = if axis == 0 { "x" } else { "y" };
            let (x0, x1) = range(centroid.iter().chain(&cop).map(|p| p.0), 0.02);
            let (y0, y1) = range(centroid.iter().chain(&cop).map(|p| p.1), 0.1);
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{side}: contact centroid and centre of pressure, {xy}"),
                    ("sans-serif", 18),
                )
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(55)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| draw_err(path)(&e))?;
            chart
                .configure_mesh()
                .x_desc("frame")
                .y_desc(format!("{xy} (mm)"))
                .draw()
                .map_err(|e| draw_err(path)(&e))?;
            chart
                .draw_series(
                    centroid
                        .iter()
                        .map(|&(x, y)| Circle::new((x, y), 2, BLUE.mix(0.7).filled())),
                )
                .map_err(|e| draw_err(path)(&e))?
                .label("contact centroid")
                .legend(|(x, y)| Circle::new((x, y), 3, BLUE.filled()));
            chart
                .draw_series(
                    cop.iter()
                        .map(|&(x, y)| Cross::new((x, y), 3, RED.mix(0.7))),
                )
                .map_err(|e| draw_err(path)(&e))?
                .label("centre of pressure")
                .legend(|(x, y)| Cross::new((x, y), 3, RED));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| draw_err(path)(&e))?;
        }
        root.present().map_err(|e| draw_err(path)(&e))?;
    }
    save(&buf, w, h, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The certificate inlines the heat maps and must be the same bytes run after
    /// run: the same rows draw the same pixels and encode to the same PNG.
    #[test]
    fn the_same_rows_give_the_same_png_bytes() {
        let rows: Vec<PlotRow> = (0..40)
            .map(|i| {
                let gp = f64::from(i % 10) * 10.0;
                let go = f64::from(i / 10) * 5.0 - 10.0;
                PlotRow {
                    under_setting: true,
                    pitch: Some(gp + 0.01 * f64::from(i % 7)),
                    gt_pitch: Some(gp),
                    gt_yaw: Some(go),
                    gt_tx: Some(go),
                    ..PlotRow::default()
                }
            })
            .collect();
        let a = heatmaps(&rows).unwrap();
        let b = heatmaps(&rows).unwrap();
        assert_eq!(a.len(), 2);
        for ((na, pa), (nb, pb)) in a.iter().zip(&b) {
            assert_eq!(na, nb);
            assert!(pa.starts_with(b"\x89PNG") && pa == pb, "{na}");
        }
        // and other rows another picture
        let mut other = rows.clone();
        other[3].pitch = Some(35.0);
        assert_ne!(heatmaps(&other).unwrap()[0].1, a[0].1);
    }
}
