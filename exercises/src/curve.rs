//! The curve shapes templates are written in, as functions of the cycle phase φ ∈ [0, 1].
//!
//! * [`Spline`]: the C² cubic spline through keyframes (φᵢ, yᵢ), with either periodic ends
//!   (y, y′, y″ continuous across φ = 1 → 0) or rest ends (for a repetition that starts and
//!   ends still). On [φᵢ, φᵢ₊₁], with h = φᵢ₊₁ − φᵢ, a = (φᵢ₊₁ − φ)/h, b = 1 − a and
//!   Mᵢ = y″(φᵢ): y = a yᵢ + b yᵢ₊₁ + ((a³ − a) Mᵢ + (b³ − b) Mᵢ₊₁) h²/6, and the Mᵢ solve
//!   the continuity of y′ at the knots (de Boor, *A Practical Guide to Splines*, Springer
//!   1978, ch. IV). Rest ends: the spline with y′ = 0 at φ = 0 and 1, whose first and last
//!   intervals are then replaced by the quintic Hermite pieces that match its value, slope
//!   and curvature at the inner knot and are still at the end (y′ = y″ = 0): a body at rest
//!   starts to move with no step in acceleration, as a minimum-jerk movement does (Flash &
//!   Hogan, J Neurosci 5:1688–1703, 1985), and the curve stays C² through every keyframe.
//! * [`Pchip`]: the shape-preserving piecewise cubic Hermite interpolant (Fritsch & Carlson,
//!   SIAM J Numer Anal 17:238–246, 1980), for loads and EMG envelopes that must not
//!   overshoot below zero between keyframes; C¹ only.
//! * [`Fourier`]: y = a₀ + Σₖ₌₁ᴴ (aₖ cos 2πkφ + bₖ sin 2πkφ), and its least-squares fit to
//!   samples on a uniform grid (the discrete Fourier coefficients).

use std::f64::consts::TAU;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// End conditions of a keyframe spline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ends {
    /// The curve repeats: y(1) = y(0) with continuous slope and curvature.
    Periodic,
    /// The curve starts and ends at rest: y′ = y″ = 0 at 0 and 1.
    Rest,
}

/// Whether keyframes can build a curve: at least two, phases strictly increasing from 0 to 1.
pub fn check_keyframes(phase: &[f64], value: &[f64]) -> std::result::Result<(), String> {
    if phase.len() < 2 {
        return Err(format!("need at least 2 keyframes, found {}", phase.len()));
    }
    if value.len() != phase.len() {
        return Err(format!("{} values for {} phases", value.len(), phase.len()));
    }
    if (phase[0]).abs() > 1e-12 || (phase[phase.len() - 1] - 1.0).abs() > 1e-12 {
        return Err(format!(
            "phases must run from 0 to 1, found {} … {}",
            phase[0],
            phase[phase.len() - 1]
        ));
    }
    if let Some(w) = phase.windows(2).find(|w| w[1] <= w[0]) {
        return Err(format!(
            "phases must increase, found {} then {}",
            w[0], w[1]
        ));
    }
    if let Some(v) = value.iter().chain(phase).find(|v| !v.is_finite()) {
        return Err(format!("values must be finite, found {v}"));
    }
    Ok(())
}

/// Wraps φ into [0, 1) for periodic curves, clamps it to [0, 1] otherwise.
fn wrap(phi: f64, ends: Ends) -> f64 {
    match ends {
        Ends::Periodic => phi - phi.floor(),
        Ends::Rest => phi.clamp(0.0, 1.0),
    }
}

/// Index i of the interval [x[i], x[i+1]] holding t (x spans [0, 1]).
fn interval(x: &[f64], t: f64) -> usize {
    x.partition_point(|&v| v <= t)
        .saturating_sub(1)
        .min(x.len() - 2)
}

/// The C² cubic spline through keyframes on [0, 1].
#[derive(Clone, Debug)]
pub struct Spline {
    x: Vec<f64>,
    y: Vec<f64>,
    /// Second derivatives at the knots.
    m: Vec<f64>,
    ends: Ends,
}

impl Spline {
    /// Builds the spline; keyframes must pass [`check_keyframes`], and for periodic ends the
    /// first and last values must agree (the last is then taken as the first).
    pub fn new(x: &[f64], y: &[f64], ends: Ends) -> std::result::Result<Spline, String> {
        check_keyframes(x, y)?;
        let n = x.len();
        if ends == Ends::Periodic {
            let scale = y.iter().fold(1.0_f64, |a, v| a.max(v.abs()));
            if (y[n - 1] - y[0]).abs() > 1e-9 * scale {
                return Err(format!(
                    "a periodic curve must end where it starts: value {} at phase 0, {} at phase 1",
                    y[0],
                    y[n - 1]
                ));
            }
        }
        let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
        let s: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
        let mut a = DMatrix::<f64>::zeros(n, n);
        let mut r = DVector::<f64>::zeros(n);
        for i in 1..n - 1 {
            a[(i, i - 1)] = h[i - 1];
            a[(i, i)] = 2.0 * (h[i - 1] + h[i]);
            a[(i, i + 1)] = h[i];
            r[i] = 6.0 * (s[i] - s[i - 1]);
        }
        match ends {
            Ends::Rest => {
                a[(0, 0)] = 2.0 * h[0];
                a[(0, 1)] = h[0];
                r[0] = 6.0 * s[0];
                a[(n - 1, n - 2)] = h[n - 2];
                a[(n - 1, n - 1)] = 2.0 * h[n - 2];
                r[n - 1] = -6.0 * s[n - 2];
            }
            Ends::Periodic => {
                // Knot 0 continues knot n−1's interval; row n−1 ties M_{n−1} = M_0.
                a[(0, n - 2)] = h[n - 2];
                a[(0, 0)] = 2.0 * (h[n - 2] + h[0]);
                a[(0, 1)] = h[0];
                r[0] = 6.0 * (s[0] - s[n - 2]);
                a[(n - 1, 0)] = 1.0;
                a[(n - 1, n - 1)] = -1.0;
            }
        }
        let m = a
            .lu()
            .solve(&r)
            .ok_or_else(|| "keyframes give a singular spline system".to_string())?;
        Ok(Spline {
            x: x.to_vec(),
            y: y.to_vec(),
            m: m.iter().copied().collect(),
            ends,
        })
    }

    /// Value, first and second derivative with respect to φ.
    pub fn eval(&self, phi: f64) -> [f64; 3] {
        let t = wrap(phi, self.ends);
        let i = interval(&self.x, t);
        let h = self.x[i + 1] - self.x[i];
        let last = self.x.len() - 2;
        if self.ends == Ends::Rest && (i == 0 || i == last) {
            // The cubic's slope and curvature at a knot of interval i, from its left (0) or
            // right (1) end; at the repetition's ends, rest.
            let s = (self.y[i + 1] - self.y[i]) / h;
            let (mi, mj) = (self.m[i], self.m[i + 1]);
            let left = if i == 0 {
                [self.y[i], 0.0, 0.0]
            } else {
                [self.y[i], s - h * (2.0 * mi + mj) / 6.0, mi]
            };
            let right = if i == last {
                [self.y[i + 1], 0.0, 0.0]
            } else {
                [self.y[i + 1], s + h * (mi + 2.0 * mj) / 6.0, mj]
            };
            return quintic_hermite(left, right, h, (t - self.x[i]) / h);
        }
        let a = (self.x[i + 1] - t) / h;
        let b = 1.0 - a;
        let (mi, mj) = (self.m[i], self.m[i + 1]);
        let v = a * self.y[i]
            + b * self.y[i + 1]
            + ((a * a * a - a) * mi + (b * b * b - b) * mj) * h * h / 6.0;
        let d = (self.y[i + 1] - self.y[i]) / h - (3.0 * a * a - 1.0) / 6.0 * h * mi
            + (3.0 * b * b - 1.0) / 6.0 * h * mj;
        let dd = a * mi + b * mj;
        [v, d, dd]
    }
}

/// The quintic on an interval of length h with value, slope and curvature `a` at its start
/// and `b` at its end, and its value, slope and curvature at u ∈ [0, 1] along it.
fn quintic_hermite(a: [f64; 3], b: [f64; 3], h: f64, u: f64) -> [f64; 3] {
    let (u2, u3) = (u * u, u * u * u);
    let (u4, u5) = (u3 * u, u3 * u2);
    // Basis: value, slope (× h), curvature (× h²) at 0, then at 1; and their u-derivatives.
    let p = [
        1.0 - 10.0 * u3 + 15.0 * u4 - 6.0 * u5,
        u - 6.0 * u3 + 8.0 * u4 - 3.0 * u5,
        0.5 * (u2 - 3.0 * u3 + 3.0 * u4 - u5),
        10.0 * u3 - 15.0 * u4 + 6.0 * u5,
        -4.0 * u3 + 7.0 * u4 - 3.0 * u5,
        0.5 * (u3 - 2.0 * u4 + u5),
    ];
    let p1 = [
        -30.0 * u2 + 60.0 * u3 - 30.0 * u4,
        1.0 - 18.0 * u2 + 32.0 * u3 - 15.0 * u4,
        0.5 * (2.0 * u - 9.0 * u2 + 12.0 * u3 - 5.0 * u4),
        30.0 * u2 - 60.0 * u3 + 30.0 * u4,
        -12.0 * u2 + 28.0 * u3 - 15.0 * u4,
        0.5 * (3.0 * u2 - 8.0 * u3 + 5.0 * u4),
    ];
    let p2 = [
        -60.0 * u + 180.0 * u2 - 120.0 * u3,
        -36.0 * u + 96.0 * u2 - 60.0 * u3,
        0.5 * (2.0 - 18.0 * u + 36.0 * u2 - 20.0 * u3),
        60.0 * u - 180.0 * u2 + 120.0 * u3,
        -24.0 * u + 84.0 * u2 - 60.0 * u3,
        0.5 * (6.0 * u - 24.0 * u2 + 20.0 * u3),
    ];
    let c = [a[0], h * a[1], h * h * a[2], b[0], h * b[1], h * h * b[2]];
    let dot = |w: &[f64; 6]| w.iter().zip(&c).map(|(x, y)| x * y).sum::<f64>();
    [dot(&p), dot(&p1) / h, dot(&p2) / (h * h)]
}

/// The monotone piecewise cubic Hermite interpolant through keyframes on [0, 1]; with
/// periodic ends it wraps, with rest ends it is held at the end values outside [0, 1].
#[derive(Clone, Debug)]
pub struct Pchip {
    x: Vec<f64>,
    y: Vec<f64>,
    d: Vec<f64>,
    ends: Ends,
}

impl Pchip {
    /// Builds the interpolant. Interior slopes are Fritsch–Carlson's weighted harmonic means
    /// (zero at local extrema); end slopes wrap for periodic curves, otherwise they are the
    /// one-sided three-point estimates, limited so as not to overshoot (Moler, *Numerical
    /// Computing with MATLAB*, SIAM 2004, §3.4).
    pub fn new(x: &[f64], y: &[f64], ends: Ends) -> std::result::Result<Pchip, String> {
        check_keyframes(x, y)?;
        let n = x.len();
        let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
        let s: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
        let slope = |h0: f64, s0: f64, h1: f64, s1: f64| {
            if s0 * s1 <= 0.0 {
                0.0
            } else {
                let w1 = 2.0 * h1 + h0;
                let w2 = h1 + 2.0 * h0;
                (w1 + w2) / (w1 / s0 + w2 / s1)
            }
        };
        let mut d = vec![0.0; n];
        for i in 1..n - 1 {
            d[i] = slope(h[i - 1], s[i - 1], h[i], s[i]);
        }
        if n == 2 {
            d = vec![s[0], s[0]];
        } else if ends == Ends::Periodic {
            d[0] = slope(h[n - 2], s[n - 2], h[0], s[0]);
            d[n - 1] = d[0];
        } else {
            let end = |h0: f64, h1: f64, s0: f64, s1: f64| {
                let e = ((2.0 * h0 + h1) * s0 - h0 * s1) / (h0 + h1);
                if e * s0 <= 0.0 {
                    0.0
                } else if s0 * s1 <= 0.0 && e.abs() > 3.0 * s0.abs() {
                    3.0 * s0
                } else {
                    e
                }
            };
            d[0] = end(h[0], h[1], s[0], s[1]);
            d[n - 1] = end(h[n - 2], h[n - 3], s[n - 2], s[n - 3]);
        }
        Ok(Pchip {
            x: x.to_vec(),
            y: y.to_vec(),
            d,
            ends,
        })
    }

    /// Value at φ.
    pub fn eval(&self, phi: f64) -> f64 {
        let t = wrap(phi, self.ends);
        let i = interval(&self.x, t);
        let h = self.x[i + 1] - self.x[i];
        let u = (t - self.x[i]) / h;
        let (u2, u3) = (u * u, u * u * u);
        let h00 = 2.0 * u3 - 3.0 * u2 + 1.0;
        let h10 = u3 - 2.0 * u2 + u;
        let h01 = -2.0 * u3 + 3.0 * u2;
        let h11 = u3 - u2;
        h00 * self.y[i] + h10 * h * self.d[i] + h01 * self.y[i + 1] + h11 * h * self.d[i + 1]
    }
}

/// A truncated Fourier series in the cycle phase.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fourier {
    /// a₀, the mean over the cycle.
    pub mean: f64,
    /// aₖ, k = 1…H.
    #[serde(default)]
    pub cos: Vec<f64>,
    /// bₖ, k = 1…H (as many as `cos`).
    #[serde(default)]
    pub sin: Vec<f64>,
}

impl Fourier {
    /// Value, first and second derivative with respect to φ.
    pub fn eval(&self, phi: f64) -> [f64; 3] {
        let mut out = [self.mean, 0.0, 0.0];
        for (k, (a, b)) in self.cos.iter().zip(&self.sin).enumerate() {
            let w = TAU * (k + 1) as f64;
            let (s, c) = (w * phi).sin_cos();
            out[0] += a * c + b * s;
            out[1] += w * (-a * s + b * c);
            out[2] -= w * w * (a * c + b * s);
        }
        out
    }

    /// The least-squares fit with `harmonics` harmonics to `y` sampled at φⱼ = j/N,
    /// j = 0…N−1 (one period, the end point left out). On such a grid the harmonics are
    /// orthogonal, so the fit is the discrete Fourier transform truncated at H < N/2.
    pub fn fit(y: &[f64], harmonics: usize) -> Fourier {
        let n = y.len();
        let h = harmonics.min(n.saturating_sub(1) / 2);
        let nf = n as f64;
        let mean = y.iter().sum::<f64>() / nf;
        let mut cos = Vec::with_capacity(h);
        let mut sin = Vec::with_capacity(h);
        for k in 1..=h {
            let (mut a, mut b) = (0.0, 0.0);
            for (j, v) in y.iter().enumerate() {
                let (s, c) = (TAU * (k * j) as f64 / nf).sin_cos();
                a += v * c;
                b += v * s;
            }
            cos.push(2.0 * a / nf);
            sin.push(2.0 * b / nf);
        }
        Fourier { mean, cos, sin }
    }

    /// The series plus `other` times `w`, harmonic by harmonic.
    pub fn add_scaled(&self, other: &Fourier, w: f64) -> Fourier {
        let h = self.cos.len().max(other.cos.len());
        let get = |v: &[f64], k: usize| v.get(k).copied().unwrap_or(0.0);
        Fourier {
            mean: self.mean + w * other.mean,
            cos: (0..h)
                .map(|k| get(&self.cos, k) + w * get(&other.cos, k))
                .collect(),
            sin: (0..h)
                .map(|k| get(&self.sin, k) + w * get(&other.sin, k))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periodic_spline_reproduces_a_sine_and_its_derivatives() {
        let n = 41;
        let x: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
        let mut y: Vec<f64> = x.iter().map(|p| (TAU * p).sin()).collect();
        y[n - 1] = y[0];
        let s = Spline::new(&x, &y, Ends::Periodic).unwrap();
        for k in 0..200 {
            let p = k as f64 / 200.0 + 0.0013;
            let [v, d, dd] = s.eval(p);
            // Cubic spline error bounds with h = 1/40: value O(h⁴ y⁗) ≈ 1e-5,
            // slope O(h³) ≈ 1e-3 of 2π, curvature O(h²) ≈ 2e-2 of 4π².
            assert!((v - (TAU * p).sin()).abs() < 2e-5, "{p}: {v}");
            assert!((d - TAU * (TAU * p).cos()).abs() < 2e-3 * TAU, "{p}: {d}");
            assert!((dd + TAU * TAU * (TAU * p).sin()).abs() < 2e-2 * TAU * TAU);
        }
        // Continuity across the wrap.
        let (a, b) = (s.eval(1.0 - 1e-9), s.eval(1e-9));
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < 1e-5 * (1.0 + a[i].abs()), "{i}");
        }
    }

    #[test]
    fn rest_spline_starts_and_ends_still_and_derivatives_match_differences() {
        let x = [0.0, 0.3, 0.6, 1.0];
        let y = [0.0, 40.0, 90.0, 100.0];
        let s = Spline::new(&x, &y, Ends::Rest).unwrap();
        // Still at both ends: no slope and no curvature.
        for p in [0.0, 1.0] {
            let e = s.eval(p);
            assert!(e[1].abs() < 1e-9 && e[2].abs() < 1e-9, "{p}: {e:?}");
        }
        // C² through the inner knots, where the end pieces meet the cubic.
        for k in [0.3, 0.6] {
            let (a, b) = (s.eval(k - 1e-9), s.eval(k + 1e-9));
            for i in 0..3 {
                assert!((a[i] - b[i]).abs() < 1e-5 * (1.0 + a[i].abs()), "{k} {i}");
            }
        }
        for &p in &[0.1, 0.45, 0.8] {
            let e = 1e-5;
            let fd = (s.eval(p + e)[0] - s.eval(p - e)[0]) / (2.0 * e);
            let fdd = (s.eval(p + e)[1] - s.eval(p - e)[1]) / (2.0 * e);
            // Central differences: error O(e²·y‴) plus rounding O(ε y / e) ≈ 1e-9.
            assert!((fd - s.eval(p)[1]).abs() < 1e-5 * (1.0 + fd.abs()));
            assert!((fdd - s.eval(p)[2]).abs() < 1e-4 * (1.0 + fdd.abs()));
        }
        assert!((s.eval(0.3)[0] - 40.0).abs() < 1e-12);
    }

    #[test]
    fn periodic_spline_rejects_open_curves_and_bad_keyframes() {
        assert!(Spline::new(&[0.0, 0.5, 1.0], &[0.0, 1.0, 0.5], Ends::Periodic).is_err());
        assert!(Spline::new(&[0.0, 0.5, 0.5, 1.0], &[0.0; 4], Ends::Rest).is_err());
        assert!(Spline::new(&[0.1, 1.0], &[0.0; 2], Ends::Rest).is_err());
        assert!(Spline::new(&[0.0, 1.0], &[0.0, f64::NAN], Ends::Rest).is_err());
    }

    #[test]
    fn pchip_does_not_overshoot() {
        let x = [0.0, 0.1, 0.2, 0.5, 0.6, 1.0];
        let y = [0.0, 0.0, 1.0, 1.0, 0.0, 0.0];
        let p = Pchip::new(&x, &y, Ends::Periodic).unwrap();
        for k in 0..=1000 {
            let v = p.eval(k as f64 / 1000.0);
            assert!((-1e-12..=1.0 + 1e-12).contains(&v), "{v}");
        }
        assert!((p.eval(0.2) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn fourier_fit_recovers_coefficients_and_derivatives() {
        let f = Fourier {
            mean: 3.0,
            cos: vec![1.0, 0.0, -0.5],
            sin: vec![0.25, 2.0, 0.0],
        };
        let y: Vec<f64> = (0..100).map(|j| f.eval(j as f64 / 100.0)[0]).collect();
        let g = Fourier::fit(&y, 5);
        assert!((g.mean - 3.0).abs() < 1e-12);
        for k in 0..3 {
            assert!((g.cos[k] - f.cos[k]).abs() < 1e-12 && (g.sin[k] - f.sin[k]).abs() < 1e-12);
        }
        assert!(g.cos[3].abs() < 1e-12 && g.sin[4].abs() < 1e-12);
        let e = 1e-5;
        let p = 0.37;
        let fd = (f.eval(p + e)[0] - f.eval(p - e)[0]) / (2.0 * e);
        let fdd = (f.eval(p + e)[1] - f.eval(p - e)[1]) / (2.0 * e);
        assert!((fd - f.eval(p)[1]).abs() < 1e-6 * fd.abs().max(1.0));
        assert!((fdd - f.eval(p)[2]).abs() < 1e-6 * fdd.abs().max(1.0));
    }
}
