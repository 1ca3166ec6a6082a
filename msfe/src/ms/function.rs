//! Scalar functions of one variable as OpenSim defines them, used by joints (transform axes),
//! moving path points and coordinate couplers.
//!
//! | OpenSim class | here | definition |
//! |---|---|---|
//! | `Constant` | [`Function::Constant`] | f(x) = c |
//! | `LinearFunction` | [`Function::Linear`] | f(x) = a·x + b (`coefficients` = "a b") |
//! | `PolynomialFunction` | [`Function::Polynomial`] | f(x) = Σ cᵢ xⁿ⁻ⁱ (highest order first, as SimTK) |
//! | `SimmSpline` | [`Function::SimmSpline`] | cubic spline with end third derivatives from divided differences (Forsythe, Malcolm & Moler 1977) |
//! | `NaturalCubicSpline` | [`Function::NaturalCubicSpline`] | cubic spline with zero end curvature |
//! | `PiecewiseLinearFunction` | [`Function::PiecewiseLinear`] | linear interpolation, linear extrapolation |
//! | `MultiplierFunction` | [`Function::Multiplier`] | f(x) = s·g(x) |
//!
//! Splines extrapolate linearly with the end slope, as OpenSim does.

use serde::{Deserialize, Serialize};

/// A function of one variable, with first and second derivatives.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case")]
pub enum Function {
    Constant {
        value: f64,
    },
    Linear {
        slope: f64,
        intercept: f64,
    },
    Polynomial {
        /// Highest order first.
        coefficients: Vec<f64>,
    },
    SimmSpline(CubicSpline),
    NaturalCubicSpline(CubicSpline),
    PiecewiseLinear {
        x: Vec<f64>,
        y: Vec<f64>,
    },
    Multiplier {
        scale: f64,
        function: Box<Function>,
    },
}

/// Piecewise cubic y = yᵢ + bᵢ·dx + cᵢ·dx² + dᵢ·dx³ on [xᵢ, xᵢ₊₁].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CubicSpline {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
}

/// Which end conditions a cubic spline uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SplineEnds {
    /// Third derivatives at the ends matched to those of the cubic through the first (last)
    /// four points, as SIMM and OpenSim's `SimmSpline` do.
    DividedDifferences,
    /// Zero second derivative at the ends.
    Natural,
}

impl CubicSpline {
    /// Builds the spline through the knots `x` (strictly increasing) and values `y`.
    /// Returns `None` when there are fewer than two knots or they do not increase.
    pub fn new(x: Vec<f64>, y: Vec<f64>, ends: SplineEnds) -> Option<CubicSpline> {
        let n = x.len();
        if n < 2 || y.len() != n || x.windows(2).any(|w| w[1] <= w[0]) {
            return None;
        }
        let mut b = vec![0.0; n];
        let mut c = vec![0.0; n];
        let mut d = vec![0.0; n];
        if n == 2 {
            let s = (y[1] - y[0]) / (x[1] - x[0]);
            return Some(CubicSpline {
                x,
                y,
                b: vec![s, s],
                c,
                d,
            });
        }
        // Solve for sigma_i = y''_i / 6 (scaled), tridiagonal with h_i = x_{i+1}-x_i.
        let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
        let slope: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
        let mut diag = vec![0.0; n];
        let mut rhs = vec![0.0; n];
        let mut off = h.clone(); // off[i] couples i and i+1
        for i in 1..n - 1 {
            diag[i] = 2.0 * (h[i - 1] + h[i]);
            rhs[i] = slope[i] - slope[i - 1];
        }
        match ends {
            SplineEnds::DividedDifferences => {
                diag[0] = -h[0];
                diag[n - 1] = -h[n - 2];
                if n > 3 {
                    let dd3_start = (rhs[2] / (x[3] - x[1]) - rhs[1] / (x[2] - x[0])) * h[0] * h[0]
                        / (x[3] - x[0]);
                    let dd3_end = -(rhs[n - 2] / (x[n - 1] - x[n - 3])
                        - rhs[n - 3] / (x[n - 2] - x[n - 4]))
                        * h[n - 2]
                        * h[n - 2]
                        / (x[n - 1] - x[n - 4]);
                    rhs[0] = dd3_start;
                    rhs[n - 1] = dd3_end;
                }
            }
            SplineEnds::Natural => {
                diag[0] = 1.0;
                diag[n - 1] = 1.0;
                off[0] = 0.0;
                rhs[0] = 0.0;
                rhs[n - 1] = 0.0;
            }
        }
        // The lower off-diagonal equals the upper except for the natural end row.
        let lower: Vec<f64> = match ends {
            SplineEnds::Natural => {
                let mut l = h.clone();
                l[n - 2] = 0.0;
                l
            }
            SplineEnds::DividedDifferences => h.clone(),
        };
        // Thomas algorithm: row i has lower[i-1], diag[i], off[i].
        let mut dg = diag.clone();
        let mut r = rhs.clone();
        for i in 1..n {
            let t = lower[i - 1] / dg[i - 1];
            dg[i] -= t * off[i - 1];
            r[i] -= t * r[i - 1];
        }
        let mut sigma = vec![0.0; n];
        sigma[n - 1] = r[n - 1] / dg[n - 1];
        for i in (0..n - 1).rev() {
            sigma[i] = (r[i] - off[i] * sigma[i + 1]) / dg[i];
        }
        for i in 0..n - 1 {
            b[i] = slope[i] - h[i] * (sigma[i + 1] + 2.0 * sigma[i]);
            d[i] = (sigma[i + 1] - sigma[i]) / h[i];
            c[i] = 3.0 * sigma[i];
        }
        b[n - 1] = slope[n - 2] + h[n - 2] * (sigma[n - 2] + 2.0 * sigma[n - 1]);
        c[n - 1] = 3.0 * sigma[n - 1];
        d[n - 1] = d[n - 2];
        Some(CubicSpline { x, y, b, c, d })
    }

    /// Value and the first two derivatives at `t`.
    pub fn eval(&self, t: f64) -> [f64; 3] {
        let n = self.x.len();
        if t <= self.x[0] {
            let dx = t - self.x[0];
            return [self.y[0] + dx * self.b[0], self.b[0], 0.0];
        }
        if t >= self.x[n - 1] {
            let dx = t - self.x[n - 1];
            return [self.y[n - 1] + dx * self.b[n - 1], self.b[n - 1], 0.0];
        }
        let k = self
            .x
            .partition_point(|&xi| xi <= t)
            .saturating_sub(1)
            .min(n - 2);
        let dx = t - self.x[k];
        let (b, c, d) = (self.b[k], self.c[k], self.d[k]);
        [
            self.y[k] + dx * (b + dx * (c + dx * d)),
            b + dx * (2.0 * c + 3.0 * dx * d),
            2.0 * c + 6.0 * dx * d,
        ]
    }
}

impl Function {
    /// f(x).
    pub fn value(&self, x: f64) -> f64 {
        self.eval(x)[0]
    }

    /// f'(x).
    pub fn derivative(&self, x: f64) -> f64 {
        self.eval(x)[1]
    }

    /// [f(x), f'(x), f''(x)].
    pub fn eval(&self, x: f64) -> [f64; 3] {
        match self {
            Function::Constant { value } => [*value, 0.0, 0.0],
            Function::Linear { slope, intercept } => [slope * x + intercept, *slope, 0.0],
            Function::Polynomial { coefficients } => {
                let (mut f, mut df, mut ddf) = (0.0, 0.0, 0.0);
                for &c in coefficients {
                    ddf = ddf * x + 2.0 * df;
                    df = df * x + f;
                    f = f * x + c;
                }
                [f, df, ddf]
            }
            Function::SimmSpline(s) | Function::NaturalCubicSpline(s) => s.eval(x),
            Function::PiecewiseLinear { x: xs, y: ys } => {
                let n = xs.len();
                if n == 1 {
                    return [ys[0], 0.0, 0.0];
                }
                let k = xs
                    .partition_point(|&xi| xi <= x)
                    .saturating_sub(1)
                    .min(n - 2);
                let s = (ys[k + 1] - ys[k]) / (xs[k + 1] - xs[k]);
                [ys[k] + s * (x - xs[k]), s, 0.0]
            }
            Function::Multiplier { scale, function } => {
                let [f, df, ddf] = function.eval(x);
                [scale * f, scale * df, scale * ddf]
            }
        }
    }

    /// Whether the function is constant (its derivative is zero everywhere).
    pub fn is_constant(&self) -> bool {
        match self {
            Function::Constant { .. } => true,
            Function::Multiplier { scale, function } => *scale == 0.0 || function.is_constant(),
            Function::Linear { slope, .. } => *slope == 0.0,
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Splines reproduce the cubic they sample when their end conditions hold for it.
    #[test]
    fn simm_spline_reproduces_a_cubic() {
        let f = |x: f64| 0.5 * x * x * x - x * x + 2.0 * x - 1.0;
        let xs: Vec<f64> = (0..9)
            .map(|i| -1.0 + 0.37 * i as f64 + 0.01 * (i * i) as f64)
            .collect();
        let ys: Vec<f64> = xs.iter().map(|&x| f(x)).collect();
        let s = CubicSpline::new(xs.clone(), ys, SplineEnds::DividedDifferences).unwrap();
        // Interior points: at and beyond the end knots the spline extrapolates linearly.
        for k in 1..49 {
            let x = xs[0] + (xs[8] - xs[0]) * k as f64 / 49.0;
            let [v, d1, d2] = s.eval(x);
            // Exact for cubics up to round-off (values of order 10).
            assert!((v - f(x)).abs() < 1e-10, "{x}: {v} vs {}", f(x));
            assert!((d1 - (1.5 * x * x - 2.0 * x + 2.0)).abs() < 1e-9);
            // Curvature from a tridiagonal solve: round-off amplified by 1/h² (h ≈ 0.4).
            assert!(
                (d2 - (3.0 * x - 2.0)).abs() < 1e-6,
                "{x}: {d2} vs {}",
                3.0 * x - 2.0
            );
        }
    }

    #[test]
    fn natural_spline_has_zero_end_curvature_and_interpolates() {
        let xs = vec![0.0, 0.5, 1.2, 2.0, 3.0];
        let ys = vec![0.0, 0.3, -0.2, 0.8, 1.0];
        let s = CubicSpline::new(xs.clone(), ys.clone(), SplineEnds::Natural).unwrap();
        for (x, y) in xs.iter().zip(&ys) {
            assert!((s.eval(*x)[0] - y).abs() < 1e-12);
        }
        assert!(s.eval(1e-12)[2].abs() < 1e-9);
        assert!(s.eval(3.0 - 1e-12)[2].abs() < 1e-9);
        // Linear extrapolation with the end slope.
        let [v, d, _] = s.eval(4.0);
        assert!((v - (1.0 + s.eval(3.0)[1])).abs() < 1e-12 && (d - s.eval(3.0)[1]).abs() < 1e-12);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let fns = vec![
            Function::Polynomial {
                coefficients: vec![0.3, -1.0, 2.0, 0.5],
            },
            Function::Multiplier {
                scale: -2.0,
                function: Box::new(Function::SimmSpline(
                    CubicSpline::new(
                        vec![-2.0, -1.0, 0.0, 1.0, 2.5],
                        vec![0.0, 0.4, 0.1, -0.3, 0.2],
                        SplineEnds::DividedDifferences,
                    )
                    .unwrap(),
                )),
            },
        ];
        let h = 1e-5;
        for f in &fns {
            for &x in &[-1.7, -0.3, 0.2, 1.9] {
                let [_, d1, d2] = f.eval(x);
                let fd1 = (f.value(x + h) - f.value(x - h)) / (2.0 * h);
                let fd2 = (f.derivative(x + h) - f.derivative(x - h)) / (2.0 * h);
                // Central differences: O(h²) truncation, O(eps/h) round-off, both < 1e-8.
                assert!((d1 - fd1).abs() < 1e-7, "{d1} vs {fd1}");
                assert!((d2 - fd2).abs() < 1e-6, "{d2} vs {fd2}");
            }
        }
    }

    #[test]
    fn constant_has_no_slope() {
        let c = Function::Constant { value: 0.25 };
        let [v, d1, d2] = c.eval(-3.0);
        assert!((v - 0.25).abs() < 1e-15 && d1.abs() < 1e-15 && d2.abs() < 1e-15);
        assert!(c.is_constant());
    }

    #[test]
    fn piecewise_linear_and_linear() {
        let f = Function::PiecewiseLinear {
            x: vec![0.0, 1.0, 2.0],
            y: vec![0.0, 2.0, 1.0],
        };
        assert!((f.value(0.5) - 1.0).abs() < 1e-15);
        assert!((f.value(3.0) - 0.0).abs() < 1e-15);
        let l = Function::Linear {
            slope: 2.0,
            intercept: 1.0,
        };
        assert!((l.value(2.0) - 5.0).abs() < 1e-15);
    }

    #[test]
    fn bad_knots_are_refused() {
        assert!(CubicSpline::new(vec![0.0, 0.0, 1.0], vec![0.0; 3], SplineEnds::Natural).is_none());
        assert!(CubicSpline::new(vec![0.0], vec![0.0], SplineEnds::Natural).is_none());
    }
}
