//! Agreement of the spacer's compartment forces with the platform's load cells
//! (the settings' `medial_n`, `lateral_n`): a Bland–Altman analysis per
//! compartment over the frames under settings with force samples — the bias (mean
//! of spacer − load cell), the 95 % limits of agreement (bias ± 1.96 sd) and the
//! proportional bias (the least-squares slope of the difference against the mean
//! of the two).

use crate::stats::Summary;

use super::FrameRecord;

/// The compartments, in order.
pub const COMPARTMENTS: [&str; 2] = ["medial", "lateral"];

/// A Bland–Altman analysis of one compartment.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BlandAltman {
    /// `medial` or `lateral`
    pub compartment: &'static str,
    /// the differences' statistics: `n`, `mean` (the bias), `std` …
    pub difference: Summary,
    /// bias − 1.96 sd, N (below two pairs: none)
    pub loa_low: Option<f64>,
    /// bias + 1.96 sd, N
    pub loa_high: Option<f64>,
    /// slope of the difference against the mean (proportional bias), N per N; none
    /// when the means do not vary
    pub slope: Option<f64>,
    /// the fit's intercept, N
    pub intercept: Option<f64>,
}

/// Per compartment, the (spacer, load cell) pairs of the frames under settings
/// with both.
#[must_use]
pub fn force_pairs(records: &[FrameRecord]) -> [Vec<(f64, f64)>; 2] {
    let mut out: [Vec<(f64, f64)>; 2] = Default::default();
    for r in records {
        let (Some(f), Some(s)) = (r.forces.as_ref(), r.truth.setting()) else {
            continue;
        };
        for (k, (spacer, cell)) in [(f.medial_n, s.medial_n), (f.lateral_n, s.lateral_n)]
            .into_iter()
            .enumerate()
        {
            if let Some(cell) = cell.filter(|c| c.is_finite()) {
                if spacer.is_finite() {
                    out[k].push((spacer, cell));
                }
            }
        }
    }
    out
}

/// The analysis of (spacer, load cell) pairs; `None` without pairs.
#[must_use]
pub fn bland_altman(compartment: &'static str, pairs: &[(f64, f64)]) -> Option<BlandAltman> {
    if pairs.is_empty() {
        return None;
    }
    let diff: Vec<f64> = pairs.iter().map(|(a, b)| a - b).collect();
    let mean: Vec<f64> = pairs.iter().map(|(a, b)| (a + b) / 2.0).collect();
    let difference = Summary::of(&diff);
    let bias = difference.mean;
    let n = pairs.len() as f64;
    let m_bar = mean.iter().sum::<f64>() / n;
    let sxx: f64 = mean.iter().map(|m| (m - m_bar).powi(2)).sum();
    let sxy: f64 = mean
        .iter()
        .zip(&diff)
        .map(|(m, d)| (m - m_bar) * (d - bias))
        .sum();
    // means that do not vary (beyond rounding) leave the slope undetermined
    let slope = (sxx > 1e-9 * n).then(|| sxy / sxx);
    Some(BlandAltman {
        compartment,
        difference,
        loa_low: difference.std.map(|sd| bias - 1.96 * sd),
        loa_high: difference.std.map(|sd| bias + 1.96 * sd),
        slope,
        intercept: slope.map(|b| bias - b * m_bar),
    })
}

/// Both compartments' analyses over a sweep's records (none where no setting
/// carried that compartment's load).
#[must_use]
pub fn force_agreement(records: &[FrameRecord]) -> Vec<BlandAltman> {
    let pairs = force_pairs(records);
    COMPARTMENTS
        .iter()
        .zip(&pairs)
        .filter_map(|(c, p)| bland_altman(c, p))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bias_limits_and_slope_of_a_known_line() {
        // spacer = 1.1 · cell + 0.5, so d = 0.1 c + 0.5 and m = 1.05 c + 0.25
        let pairs: Vec<(f64, f64)> = (0..11)
            .map(|i| {
                let c = 20.0 + 5.0 * f64::from(i);
                (1.1 * c + 0.5, c)
            })
            .collect();
        let ba = bland_altman("medial", &pairs).unwrap();
        assert!((ba.slope.unwrap() - 0.1 / 1.05).abs() < 1e-12, "{ba:?}");
        let d: Vec<f64> = pairs.iter().map(|(a, b)| a - b).collect();
        let bias = d.iter().sum::<f64>() / 11.0;
        let sd = (d.iter().map(|x| (x - bias).powi(2)).sum::<f64>() / 10.0).sqrt();
        assert!((ba.difference.mean - bias).abs() < 1e-12);
        assert!((ba.loa_high.unwrap() - (bias + 1.96 * sd)).abs() < 1e-12);
        assert!((ba.loa_low.unwrap() - (bias - 1.96 * sd)).abs() < 1e-12);
        // the same pair throughout: no slope, but a bias
        let flat = bland_altman("lateral", &[(35.2, 35.0), (35.2, 35.0)]).unwrap();
        assert!(flat.slope.is_none() && (flat.difference.mean - 0.2).abs() < 1e-9);
        assert!(bland_altman("medial", &[]).is_none());
    }
}
