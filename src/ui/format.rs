//! Fixed-width numbers: a value keeps its columns from frame to frame, and a missing
//! one is a dash of the same width, so nothing on screen jumps.

/// `v` right-aligned in `width` columns with `prec` decimals; `—` when absent or not
/// finite; `#` marks when it does not fit.
#[must_use]
pub fn fixed(v: Option<f64>, width: usize, prec: usize) -> String {
    fit(
        v.filter(|x| x.is_finite())
            .map(|x| format!("{:>width$.prec$}", no_negative_zero(x, prec))),
        width,
    )
}

/// A value that rounds to zero is shown as 0, not as −0.
fn no_negative_zero(x: f64, prec: usize) -> f64 {
    let scale = 10f64.powi(prec.min(15) as i32);
    if (x * scale).round() == 0.0 { 0.0 } else { x }
}

/// As [`fixed`], with a sign always shown.
#[must_use]
pub fn signed(v: Option<f64>, width: usize, prec: usize) -> String {
    fit(
        v.filter(|x| x.is_finite())
            .map(|x| format!("{:>+width$.prec$}", no_negative_zero(x, prec))),
        width,
    )
}

/// An integer right-aligned in `width` columns.
#[must_use]
pub fn count(v: u64, width: usize) -> String {
    fit(Some(format!("{v:>width$}")), width)
}

fn fit(s: Option<String>, width: usize) -> String {
    match s {
        Some(s) if s.chars().count() <= width => s,
        Some(_) => "#".repeat(width),
        None => format!("{:>width$}", "—"),
    }
}

/// Bytes in B, kB, MB or GB, always 8 columns.
#[must_use]
pub fn bytes(n: u64) -> String {
    let x = n as f64;
    let (v, unit) = if x < 1e3 {
        return format!("{n:>5} B ");
    } else if x < 1e6 {
        (x / 1e3, "kB")
    } else if x < 1e9 {
        (x / 1e6, "MB")
    } else {
        (x / 1e9, "GB")
    };
    format!("{v:>5.1} {unit}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn widths_never_change() {
        for v in [
            None,
            Some(0.0),
            Some(-3.25),
            Some(45.0),
            Some(1e9),
            Some(f64::NAN),
        ] {
            assert_eq!(fixed(v, 6, 1).chars().count(), 6, "{v:?}");
            assert_eq!(signed(v, 7, 2).chars().count(), 7, "{v:?}");
        }
        assert_eq!(fixed(Some(12.5), 6, 2), " 12.50");
        assert_eq!(signed(Some(12.5), 6, 1), " +12.5");
        assert_eq!(fixed(Some(123_456.0), 4, 0), "####");
        assert_eq!(fixed(None, 3, 0), "  —");
        assert_eq!(fixed(Some(-0.04), 5, 1), "  0.0");
        assert_eq!(signed(Some(-0.04), 5, 1), " +0.0");
        assert_eq!(fixed(Some(-0.06), 5, 1), " -0.1");
        for n in [0, 999, 1000, 12_345_678, 9_999_999_999] {
            assert_eq!(bytes(n).chars().count(), 8, "{n}");
        }
    }
}
