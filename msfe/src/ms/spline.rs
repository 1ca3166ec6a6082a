//! Natural interpolating splines of odd degree 2m − 1 (cubic, quintic), the splines that
//! OpenSim's `GCVSpline` reduces to when its error variance is zero, as every tool that
//! differentiates coordinates (inverse dynamics, analyses) uses it.
//!
//! The natural spline of degree 2m − 1 through (xᵢ, yᵢ) is a piecewise polynomial with knots
//! at the data, 2m − 2 continuous derivatives, and derivatives m … 2m − 2 zero at both ends
//! (it minimises ∫ (f⁽ᵐ⁾)² dx; Woltring 1986, the GCVSPL package). It is built here in the
//! B-spline basis of degree 2m − 1 with the data abscissae as knots, from n interpolation
//! conditions and 2(m − 1) end conditions, by banded Gaussian elimination with partial
//! pivoting.
//!
//! # Departures from GCVSPL
//! Only the interpolating case (smoothing parameter zero) is provided.

/// An interpolating natural spline.
#[derive(Clone, Debug)]
pub struct NaturalSpline {
    degree: usize,
    knots: Vec<f64>,
    coef: Vec<f64>,
    x0: f64,
    x1: f64,
}

/// Highest supported degree.
const MAX_P: usize = 7;
type Tab = [[f64; MAX_P + 1]; MAX_P + 1];

/// Values and derivatives 0..=`nd` of all degree-`p` B-splines nonzero at `x` in span `span`
/// (The NURBS Book, algorithm A2.3). Returns `ders[k][j]` for basis `span − p + j`.
fn basis_derivs(knots: &[f64], span: usize, x: f64, p: usize, nd: usize) -> Tab {
    let mut ndu: Tab = [[0.0; MAX_P + 1]; MAX_P + 1];
    let mut left = [0.0; MAX_P + 1];
    let mut right = [0.0; MAX_P + 1];
    ndu[0][0] = 1.0;
    for j in 1..=p {
        left[j] = x - knots[span + 1 - j];
        right[j] = knots[span + j] - x;
        let mut saved = 0.0;
        for r in 0..j {
            ndu[j][r] = right[r + 1] + left[j - r];
            let temp = ndu[r][j - 1] / ndu[j][r];
            ndu[r][j] = saved + right[r + 1] * temp;
            saved = left[j - r] * temp;
        }
        ndu[j][j] = saved;
    }
    let mut ders: Tab = [[0.0; MAX_P + 1]; MAX_P + 1];
    for j in 0..=p {
        ders[0][j] = ndu[j][p];
    }
    let mut a = [[0.0; MAX_P + 1]; 2];
    for r in 0..=p {
        let (mut s1, mut s2) = (0usize, 1usize);
        a[0][0] = 1.0;
        for k in 1..=nd {
            let mut d = 0.0;
            let rk = r as isize - k as isize;
            let pk = p - k;
            if r >= k {
                a[s2][0] = a[s1][0] / ndu[pk + 1][rk as usize];
                d = a[s2][0] * ndu[rk as usize][pk];
            }
            let j1 = if rk >= -1 { 1 } else { (-rk) as usize };
            let j2 = if (r as isize - 1) <= pk as isize {
                k - 1
            } else {
                p - r
            };
            for j in j1..=j2 {
                let idx = (rk + j as isize) as usize;
                a[s2][j] = (a[s1][j] - a[s1][j - 1]) / ndu[pk + 1][idx];
                d += a[s2][j] * ndu[idx][pk];
            }
            if r <= pk {
                a[s2][k] = -a[s1][k - 1] / ndu[pk + 1][r];
                d += a[s2][k] * ndu[r][pk];
            }
            ders[k][r] = d;
            std::mem::swap(&mut s1, &mut s2);
        }
    }
    let mut fac = p as f64;
    for (k, row) in ders.iter_mut().enumerate().take(nd + 1).skip(1) {
        for v in row.iter_mut() {
            *v *= fac;
        }
        fac *= (p - k) as f64;
    }
    ders
}

/// Solves a banded system by Gaussian elimination with partial pivoting, in LAPACK's band
/// storage (`dgbsv`): with kl sub- and ku super-diagonals, A(i, j) sits at
/// `ab[j * ld + kl + ku + i − j]`, and pivoting fills up to kl + ku super-diagonals.
/// `rows[i]` holds (first column, values); returns `None` if singular.
fn solve_banded(n: usize, rows: Vec<(usize, Vec<f64>)>, mut rhs: Vec<f64>) -> Option<Vec<f64>> {
    let kl = rows
        .iter()
        .enumerate()
        .map(|(i, (c, _))| i.saturating_sub(*c))
        .max()
        .unwrap_or(0);
    let ku = rows
        .iter()
        .enumerate()
        .map(|(i, (c, v))| (c + v.len()).saturating_sub(i + 1))
        .max()
        .unwrap_or(0);
    let ld = 2 * kl + ku + 1;
    let mut ab = vec![0.0; ld * n];
    let idx = |i: usize, j: usize| j * ld + kl + ku + i - j;
    for (i, (c0, vals)) in rows.iter().enumerate() {
        for (k, v) in vals.iter().enumerate() {
            ab[idx(i, c0 + k)] = *v;
        }
    }
    for k in 0..n {
        let last = (k + kl).min(n - 1);
        let mut piv = k;
        for i in k + 1..=last {
            if ab[idx(i, k)].abs() > ab[idx(piv, k)].abs() {
                piv = i;
            }
        }
        if ab[idx(piv, k)].abs() < 1e-300 {
            return None;
        }
        let jend = (k + kl + ku).min(n - 1);
        if piv != k {
            for j in k..=jend {
                ab.swap(idx(k, j), idx(piv, j));
            }
            rhs.swap(k, piv);
        }
        let pivot = ab[idx(k, k)];
        for i in k + 1..=last {
            let f = ab[idx(i, k)] / pivot;
            if f == 0.0 {
                continue;
            }
            for j in k..=jend {
                ab[idx(i, j)] -= f * ab[idx(k, j)];
            }
            rhs[i] -= f * rhs[k];
        }
    }
    let mut x = vec![0.0; n];
    for k in (0..n).rev() {
        let jend = (k + kl + ku).min(n - 1);
        let mut s = rhs[k];
        for (j, xj) in x.iter().enumerate().take(jend + 1).skip(k + 1) {
            s -= ab[idx(k, j)] * xj;
        }
        x[k] = s / ab[idx(k, k)];
    }
    Some(x)
}

impl NaturalSpline {
    /// The natural interpolating spline of odd `degree` (1, 3, 5, 7) through (x, y). `None`
    /// when x is not strictly increasing, there are fewer than (degree + 1)/2 points, or the
    /// degree is even.
    pub fn new(degree: usize, x: &[f64], y: &[f64]) -> Option<NaturalSpline> {
        let n = x.len();
        let m = degree.div_ceil(2);
        if degree.is_multiple_of(2)
            || degree > MAX_P
            || n != y.len()
            || n < m.max(2)
            || x.windows(2).any(|w| w[1] <= w[0])
        {
            return None;
        }
        let p = degree;
        // With few points, fall back to the lowest degree that the points allow.
        if n < p + 1 && p > 1 {
            return NaturalSpline::new(p - 2, x, y);
        }
        let mut knots = Vec::with_capacity(n + 2 * p);
        knots.extend(std::iter::repeat_n(x[0], p + 1));
        knots.extend_from_slice(&x[1..n - 1]);
        knots.extend(std::iter::repeat_n(x[n - 1], p + 1));
        let nb = knots.len() - p - 1; // = n + p - 1
        let span_of = |t: f64| -> usize {
            if t >= x[n - 1] {
                return nb - 1;
            }
            let k = knots.partition_point(|&v| v <= t) - 1;
            k.clamp(p, nb - 1)
        };
        let mut rows: Vec<(usize, Vec<f64>)> = Vec::with_capacity(nb);
        let mut rhs = Vec::with_capacity(nb);
        let nd = p - 1;
        // End conditions at x0: derivatives m..=2m-2 vanish.
        let s0 = span_of(x[0]);
        let d0 = basis_derivs(&knots, s0, x[0], p, nd);
        for row in &d0[m..=(2 * m - 2)] {
            rows.push((s0 - p, row[..=p].to_vec()));
            rhs.push(0.0);
        }
        for (&xi, &yi) in x.iter().zip(y) {
            let s = span_of(xi);
            let d = basis_derivs(&knots, s, xi, p, 0);
            rows.push((s - p, d[0][..=p].to_vec()));
            rhs.push(yi);
        }
        let s1 = span_of(x[n - 1]);
        let d1 = basis_derivs(&knots, s1, x[n - 1], p, nd);
        for row in &d1[m..=(2 * m - 2)] {
            rows.push((s1 - p, row[..=p].to_vec()));
            rhs.push(0.0);
        }
        debug_assert_eq!(rows.len(), nb);
        let coef = solve_banded(nb, rows, rhs)?;
        Some(NaturalSpline {
            degree: p,
            knots,
            coef,
            x0: x[0],
            x1: x[n - 1],
        })
    }

    /// Value and derivatives 0..=nd at t. Outside the data the natural spline continues as
    /// its end polynomial of degree m − 1 (Taylor expansion from the end).
    pub fn eval(&self, t: f64, nd: usize) -> Vec<f64> {
        let p = self.degree;
        let tc = t.clamp(self.x0, self.x1);
        let nb = self.coef.len();
        let span = if tc >= self.x1 {
            nb - 1
        } else {
            (self.knots.partition_point(|&v| v <= tc) - 1).clamp(p, nb - 1)
        };
        // Inside the data only the requested derivatives are needed; outside, all of them for
        // the Taylor continuation.
        let nmax = if t == tc { nd } else { nd.max(p) };
        let d = basis_derivs(&self.knots, span, tc, p, nmax.min(p));
        let mut at = vec![0.0; nmax + 1];
        for (k, row) in d.iter().enumerate().take(nmax.min(p) + 1) {
            at[k] = row[..=p]
                .iter()
                .enumerate()
                .map(|(j, b)| b * self.coef[span - p + j])
                .sum();
        }
        if t == tc {
            at.truncate(nd + 1);
            return at;
        }
        // Taylor continuation.
        let h = t - tc;
        let mut out = vec![0.0; nd + 1];
        for (k, o) in out.iter_mut().enumerate() {
            let mut s = 0.0;
            let mut fact = 1.0;
            for (j, aj) in at.iter().enumerate().take(nmax.min(p) + 1).skip(k) {
                if j > k {
                    fact *= (j - k) as f64;
                }
                s += aj * h.powi((j - k) as i32) / fact;
            }
            *o = s;
        }
        out
    }

    /// f(t).
    pub fn value(&self, t: f64) -> f64 {
        self.eval(t, 0)[0]
    }

    /// f'(t).
    pub fn derivative(&self, t: f64) -> f64 {
        self.eval(t, 1)[1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quintic_reproduces_quadratics_and_interpolates() {
        // A natural quintic reproduces polynomials of degree ≤ m − 1 = 2 exactly.
        let x: Vec<f64> = (0..30)
            .map(|i| 0.01 * i as f64 + 0.001 * ((i * 7) % 5) as f64)
            .collect();
        let f = |t: f64| 1.0 - 2.0 * t + 3.0 * t * t;
        let y: Vec<f64> = x.iter().map(|&t| f(t)).collect();
        let s = NaturalSpline::new(5, &x, &y).unwrap();
        for k in 0..100 {
            let t = x[0] + (x[29] - x[0]) * k as f64 / 99.0;
            let e = s.eval(t, 2);
            // Round-off of the banded solve: values of order 1, derivatives scaled by 1/dx².
            assert!((e[0] - f(t)).abs() < 1e-9, "{t}: {} vs {}", e[0], f(t));
            assert!((e[1] - (-2.0 + 6.0 * t)).abs() < 1e-6);
            assert!((e[2] - 6.0).abs() < 1e-3);
        }
    }

    #[test]
    fn natural_end_conditions_hold() {
        let x: Vec<f64> = (0..12).map(|i| i as f64 * 0.1).collect();
        let y: Vec<f64> = x.iter().map(|t| (3.0 * t).sin()).collect();
        let s = NaturalSpline::new(5, &x, &y).unwrap();
        for (xi, yi) in x.iter().zip(&y) {
            assert!((s.value(*xi) - yi).abs() < 1e-12);
        }
        for &t in &[x[0], x[11]] {
            let e = s.eval(t, 4);
            // Third and fourth derivatives vanish at the ends (relative to their scale, ~30).
            assert!(e[3].abs() < 1e-6 && e[4].abs() < 1e-6, "{e:?}");
        }
        // Cubic natural spline: zero curvature at the ends.
        let c = NaturalSpline::new(3, &x, &y).unwrap();
        assert!(c.eval(x[0], 2)[2].abs() < 1e-9);
    }

    #[test]
    fn derivative_of_a_smooth_signal_is_accurate() {
        // 1 kHz samples of sin(2πt): interior derivative error is tiny for a quintic.
        let x: Vec<f64> = (0..201).map(|i| i as f64 * 1e-3).collect();
        let y: Vec<f64> = x
            .iter()
            .map(|t| (std::f64::consts::TAU * t).sin())
            .collect();
        let s = NaturalSpline::new(5, &x, &y).unwrap();
        let t = 0.1005;
        let exact = std::f64::consts::TAU * (std::f64::consts::TAU * t).cos();
        assert!((s.derivative(t) - exact).abs() < 1e-8);
    }

    #[test]
    fn refuses_bad_input() {
        assert!(NaturalSpline::new(5, &[0.0, 0.0, 1.0], &[0.0; 3]).is_none());
        assert!(NaturalSpline::new(4, &[0.0, 1.0, 2.0], &[0.0; 3]).is_none());
    }
}
