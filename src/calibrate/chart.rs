//! The per-view reprojection error bar chart (PNG), drawn with plotters into a buffer
//! and saved with `image`, as `report::plots` does. A view is flagged (red) when its RMS
//! error exceeds three times the median view's: it is the one to retake or drop.

use std::path::Path;

use plotters::prelude::*;

use super::{Error, Result};

/// Views whose RMS error exceeds three times the median.
#[must_use]
pub fn flagged_views(view_rms_px: &[f64]) -> Vec<usize> {
    if view_rms_px.is_empty() {
        return Vec::new();
    }
    let mut sorted = view_rms_px.to_vec();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    view_rms_px
        .iter()
        .enumerate()
        .filter(|&(_, &e)| e > 3.0 * median)
        .map(|(i, _)| i)
        .collect()
}

/// Draws one bar per view (labelled by `names`), the overall RMS as a line, flagged
/// views in red.
pub fn view_errors_png(
    names: &[String],
    view_rms_px: &[f64],
    rms_px: f64,
    path: &Path,
) -> Result<()> {
    crate::report::plots::register_font();
    let err = |e: &dyn std::fmt::Display| Error::Chart {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let flagged = flagged_views(view_rms_px);
    let (w, h) = (900u32, 450u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let top = view_rms_px.iter().copied().fold(rms_px, f64::max).max(1e-3) * 1.15;
        let n = view_rms_px.len().max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("reprojection error per view (RMS {rms_px:.3} px; red: > 3× median)"),
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5f64..n as f64 - 0.5, 0f64..top)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n.min(30))
            .x_label_formatter(&|x| {
                // ticks at whole numbers, the bars centred on them
                let i = x.round();
                if (x - i).abs() > 0.01 || i < 0.0 {
                    return String::new();
                }
                names.get(i as usize).cloned().unwrap_or_default()
            })
            .y_desc("RMS error (px)")
            .x_desc("view")
            .draw()
            .map_err(|e| err(&e))?;
        chart
            .draw_series(view_rms_px.iter().enumerate().map(|(i, &e)| {
                let colour = if flagged.contains(&i) { RED } else { BLUE };
                Rectangle::new(
                    [(i as f64 - 0.35, 0.0), (i as f64 + 0.35, e)],
                    colour.filled(),
                )
            }))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(LineSeries::new(
                [(-0.5, rms_px), (n as f64 - 0.5, rms_px)],
                BLACK.stroke_width(1),
            ))
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| err(&"buffer size"))?;
    img.save(path).map_err(|e| err(&e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_view_three_times_the_median_is_flagged() {
        assert_eq!(flagged_views(&[0.05, 0.06, 0.04, 0.5, 0.05]), vec![3]);
        assert!(flagged_views(&[0.05, 0.06, 0.07]).is_empty());
    }
}
