//! A result's series against a reference's, on the reference's samples within the window
//! both cover (the result interpolated linearly): RMS and largest difference. A comparison
//! that cannot be made says why instead of passing: a NaN or infinite sample on either side,
//! windows that do not overlap, a result with fewer than two samples.

use std::fmt;

/// RMS and largest |difference| of one series, and where the largest is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Difference {
    pub rms: f64,
    pub max: f64,
    pub at: f64,
    /// Reference samples compared.
    pub samples: usize,
}

/// Why a comparison could not be made.
#[derive(Clone, Debug, PartialEq)]
pub enum NotCompared {
    /// A sample that is not finite: which side, its time.
    NotFinite { side: &'static str, time: f64 },
    /// No reference sample within the result's time span.
    NoOverlap {
        result: (f64, f64),
        reference: (f64, f64),
    },
    /// The result has fewer than two samples, or times and values differ in length.
    TooShort,
}

impl fmt::Display for NotCompared {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NotCompared::NotFinite { side, time } => {
                write!(f, "the {side} is not finite at t = {time}")
            }
            NotCompared::NoOverlap { result, reference } => write!(
                f,
                "no overlap: the result spans {}–{} s, the reference {}–{} s",
                result.0, result.1, reference.0, reference.1
            ),
            NotCompared::TooShort => write!(f, "the result has fewer than two samples"),
        }
    }
}

/// The result's value at `t` by linear interpolation (`time` increasing, `t` within it).
fn interp(time: &[f64], value: &[f64], t: f64) -> f64 {
    let k = time.partition_point(|&x| x <= t).clamp(1, time.len() - 1);
    let (t0, t1) = (time[k - 1], time[k]);
    let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    value[k - 1] + w * (value[k] - value[k - 1])
}

/// Compares `result` (times, values) with `reference` on the reference's samples within the
/// window both cover (widened by 1 ns for round-off in the times).
pub fn compare(
    result: (&[f64], &[f64]),
    reference: (&[f64], &[f64]),
) -> Result<Difference, NotCompared> {
    let (rt, rv) = result;
    let (ft, fv) = reference;
    if rt.len() < 2 || rt.len() != rv.len() || ft.len() != fv.len() || ft.is_empty() {
        return Err(NotCompared::TooShort);
    }
    for (side, t, v) in [("result", rt, rv), ("reference", ft, fv)] {
        if let Some(k) = (0..t.len()).find(|&k| !t[k].is_finite() || !v[k].is_finite()) {
            return Err(NotCompared::NotFinite { side, time: t[k] });
        }
    }
    let t0 = rt[0].max(ft[0]) - 1e-9;
    let t1 = rt[rt.len() - 1].min(ft[ft.len() - 1]) + 1e-9;
    let (mut ss, mut max, mut at, mut n) = (0.0, 0.0, f64::NAN, 0usize);
    for (k, &t) in ft.iter().enumerate() {
        if t < t0 || t > t1 {
            continue;
        }
        let d = (interp(rt, rv, t.clamp(rt[0], rt[rt.len() - 1])) - fv[k]).abs();
        ss += d * d;
        n += 1;
        if d >= max {
            max = d;
            at = t;
        }
    }
    if n == 0 {
        return Err(NotCompared::NoOverlap {
            result: (rt[0], rt[rt.len() - 1]),
            reference: (ft[0], ft[ft.len() - 1]),
        });
    }
    Ok(Difference {
        rms: (ss / n as f64).sqrt(),
        max,
        at,
        samples: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shifted_line_differs_by_its_shift() {
        let t = [0.0, 1.0, 2.0];
        let d = compare((&t, &[0.0, 1.0, 2.0]), (&[0.5, 1.5], &[1.0, 2.0])).unwrap();
        // Result 0.5 and 1.5 at the reference's times: 0.5 off at both.
        assert!((d.rms - 0.5).abs() < 1e-12 && (d.max - 0.5).abs() < 1e-12);
        assert_eq!(d.samples, 2);
    }

    #[test]
    fn nan_on_either_side_fails() {
        let t = [0.0, 1.0];
        let e = compare((&t, &[0.0, f64::NAN]), (&t, &[0.0, 0.0])).unwrap_err();
        assert_eq!(
            e,
            NotCompared::NotFinite {
                side: "result",
                time: 1.0
            }
        );
        let e = compare((&t, &[0.0, 0.0]), (&t, &[f64::INFINITY, 0.0])).unwrap_err();
        assert!(e.to_string().contains("reference is not finite"), "{e}");
    }

    #[test]
    fn windows_that_do_not_overlap_fail() {
        let e = compare((&[0.0, 1.0], &[0.0, 0.0]), (&[2.0, 3.0], &[0.0, 0.0])).unwrap_err();
        assert!(matches!(e, NotCompared::NoOverlap { .. }), "{e}");
    }

    #[test]
    fn a_result_of_one_sample_fails() {
        let e = compare((&[0.0], &[0.0]), (&[0.0], &[0.0])).unwrap_err();
        assert_eq!(e, NotCompared::TooShort);
    }
}
