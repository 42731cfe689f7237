//! Error statistics of `reference-device.md` §6: per quantity `n`, `max_abs`,
//! `mean_abs`, `mean`, `std` (sample, n−1), `rms` and `worst` (the signed error of
//! largest magnitude) — the paper's Table 2 plus the fluoroscopy paper's Table 1.
//!
//! Accumulated online (Welford for the variance) so a sweep of any length costs
//! constant memory and the live screen can read the summary at any moment.

/// Running statistics of one error quantity.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct ErrorStats {
    n: u64,
    mean: f64,
    m2: f64,
    sum_abs: f64,
    sum_sq: f64,
    worst: f64,
}

/// The finished numbers of an [`ErrorStats`]; the default is that of no samples
/// (`n` 0, every number 0, no `std`).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Summary {
    /// samples
    pub n: u64,
    /// largest |error|
    pub max_abs: f64,
    /// mean |error|
    pub mean_abs: f64,
    /// mean error (bias)
    pub mean: f64,
    /// sample standard deviation (n−1); `None` below two samples
    pub std: Option<f64>,
    /// root mean square
    pub rms: f64,
    /// the signed error of largest magnitude
    pub worst: f64,
}

impl Summary {
    /// The numbers of a list of errors; the default's without samples.
    #[must_use]
    pub fn of(errors: &[f64]) -> Self {
        let mut acc = ErrorStats::default();
        for &e in errors {
            acc.push(e);
        }
        acc.summary().unwrap_or_default()
    }
}

impl ErrorStats {
    /// Adds one error; non-finite values are ignored (they never reach here from a
    /// solved pose, and must not poison a whole sweep).
    pub fn push(&mut self, e: f64) {
        if !e.is_finite() {
            return;
        }
        self.n += 1;
        let d = e - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (e - self.mean);
        self.sum_abs += e.abs();
        self.sum_sq += e * e;
        if self.n == 1 || e.abs() > self.worst.abs() {
            self.worst = e;
        }
    }

    /// Samples so far.
    #[must_use]
    pub fn n(&self) -> u64 {
        self.n
    }

    /// The numbers, `None` without samples.
    #[must_use]
    pub fn summary(&self) -> Option<Summary> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        Some(Summary {
            n: self.n,
            max_abs: self.worst.abs(),
            mean_abs: self.sum_abs / n,
            mean: self.mean,
            std: (self.n > 1).then(|| (self.m2 / (n - 1.0)).max(0.0).sqrt()),
            rms: (self.sum_sq / n).sqrt(),
            worst: self.worst,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textbook_values() {
        let mut s = ErrorStats::default();
        for e in [1.0, -3.0, 2.0, f64::NAN, 0.0] {
            s.push(e);
        }
        let m = s.summary().unwrap();
        assert_eq!(m.n, 4);
        assert_eq!((m.max_abs, m.worst), (3.0, -3.0));
        assert!((m.mean_abs - 1.5).abs() < 1e-12);
        assert!((m.mean - 0.0).abs() < 1e-12);
        // sample variance of 1, -3, 2, 0 = (1 + 9 + 4 + 0) / 3
        assert!((m.std.unwrap() - (14.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((m.rms - (14.0f64 / 4.0).sqrt()).abs() < 1e-12);
        assert!(ErrorStats::default().summary().is_none());
        let mut one = ErrorStats::default();
        one.push(-0.5);
        assert_eq!(one.summary().unwrap().std, None);
    }
}
