//! OpenSim's `SmoothSegmentedFunction`: a C²-continuous curve made of quintic Bézier
//! segments, with the factory that builds the Millard 2012 muscle curves from corner
//! points and a curviness (`SmoothSegmentedFunctionFactory`,
//! `SegmentedQuinticBezierToolkit`).
//!
//! # Equations
//!
//! Each segment *s* is a pair of quintic Bézier polynomials in the parameter u ∈ [0, 1]
//!
//! ```text
//! x(u) = Σᵢ₌₀⁵ C(5,i) uⁱ (1−u)⁵⁻ⁱ Pxᵢ ,   y(u) = Σᵢ₌₀⁵ C(5,i) uⁱ (1−u)⁵⁻ⁱ Pyᵢ
//! ```
//!
//! y(x) is evaluated by finding the segment whose x-range holds x, solving x(u) = x for
//! u, and evaluating y(u). Derivatives follow from the chain rule:
//!
//! ```text
//! dy/dx   = y'(u) / x'(u)
//! d²y/dx² = (y''(u) x'(u) − y'(u) x''(u)) / x'(u)³
//! ```
//!
//! A *corner* between the points (x₀, y₀) with slope m₀ and (x₁, y₁) with slope m₁ uses the
//! intersection (x_c, y_c) of the two tangent lines and the curviness c ∈ [0, 1]:
//! Px = [x₀, x₀+c(x_c−x₀), x₀+c(x_c−x₀), x₁+c(x_c−x₁), x₁+c(x_c−x₁), x₁] (same for y).
//! The factory maps the user curviness κ to c = 0.1 + 0.8 κ.
//!
//! Outside [x_min, x_max] the curve is extended linearly with the end slopes, as OpenSim
//! does (second derivative 0 there).
//!
//! All quantities are dimensionless (normalised lengths, velocities and forces).
//!
//! # Departures from OpenSim's implementation
//!
//! OpenSim seeds the Newton solve for u with a cubic spline fitted to 100 samples of
//! u(x) per segment. Here the seed is a linear interpolation in the same 100 samples,
//! followed by the same Newton iteration (tolerance 100·ε on x, at most 20 steps, u
//! clamped to [0, 1]) and, should Newton fail, a bisection inside the bracketing
//! sample interval. Both converge to the same root within 100·ε in x, so values agree
//! to rounding. The integral of the curve is not implemented (not needed).

use super::pennation::SIGNIFICANT_REAL;
use crate::{MsfeError, Result};

/// Tolerance on |x(u) − x| in the Newton solve for u (OpenSim's `UTOL`).
const UTOL: f64 = f64::EPSILON * 1e2;
/// Maximum number of Newton iterations (OpenSim's `MAXITER`).
const MAXITER: usize = 20;
/// Samples of x(u) per segment used to seed the solve (OpenSim's `NUM_SAMPLE_PTS`).
const NUM_SAMPLES: usize = 100;
/// `sqrt(SimTK::Eps)`.
const ROOT_EPS: f64 = 1.490_116_119_384_765_6e-8;

/// One quintic Bézier segment with its x(u) samples.
#[derive(Clone, Debug)]
struct Segment {
    px: [f64; 6],
    py: [f64; 6],
    /// x(uᵢ) at uᵢ = i/(NUM_SAMPLES−1); monotone increasing for a valid curve.
    x_samples: Vec<f64>,
}

/// Value and derivatives of degree-5 Bernstein polynomial with control points `p` at `u`:
/// returns (f, f', f'').
fn bezier_eval(p: &[f64; 6], u: f64) -> (f64, f64, f64) {
    let v = 1.0 - u;
    // Bernstein basis of degree 5, 4 and 3.
    let b5 = [
        v.powi(5),
        5.0 * u * v.powi(4),
        10.0 * u * u * v.powi(3),
        10.0 * u.powi(3) * v * v,
        5.0 * u.powi(4) * v,
        u.powi(5),
    ];
    let b4 = [
        v.powi(4),
        4.0 * u * v.powi(3),
        6.0 * u * u * v * v,
        4.0 * u.powi(3) * v,
        u.powi(4),
    ];
    let b3 = [v.powi(3), 3.0 * u * v * v, 3.0 * u * u * v, u.powi(3)];
    let f: f64 = (0..6).map(|i| b5[i] * p[i]).sum();
    let d1: f64 = 5.0 * (0..5).map(|i| b4[i] * (p[i + 1] - p[i])).sum::<f64>();
    let d2: f64 = 20.0
        * (0..4)
            .map(|i| b3[i] * (p[i + 2] - 2.0 * p[i + 1] + p[i]))
            .sum::<f64>();
    (f, d1, d2)
}

impl Segment {
    fn new(px: [f64; 6], py: [f64; 6]) -> Segment {
        let x_samples = (0..NUM_SAMPLES)
            .map(|i| bezier_eval(&px, i as f64 / (NUM_SAMPLES - 1) as f64).0)
            .collect();
        Segment { px, py, x_samples }
    }

    /// Solves x(u) = x for u ∈ [0, 1] (x within the segment's range).
    fn solve_u(&self, x: f64) -> f64 {
        let n = NUM_SAMPLES - 1;
        // Bracketing sample interval [k, k+1].
        let k = match self
            .x_samples
            .binary_search_by(|s| s.partial_cmp(&x).unwrap_or(std::cmp::Ordering::Less))
        {
            Ok(i) => return i as f64 / n as f64,
            Err(i) => i.clamp(1, n) - 1,
        };
        let (xa, xb) = (self.x_samples[k], self.x_samples[k + 1]);
        let (ua, ub) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
        let mut u = if xb > xa {
            ua + (x - xa) / (xb - xa) * (ub - ua)
        } else {
            ua
        };
        // Newton, as OpenSim's SegmentedQuinticBezierToolkit::calcU.
        let mut f = bezier_eval(&self.px, u).0 - x;
        let mut iter = 0;
        while f.abs() > UTOL && iter < MAXITER {
            let df = bezier_eval(&self.px, u).1;
            if df.abs() == 0.0 {
                break;
            }
            u = (u - f / df).clamp(0.0, 1.0);
            f = bezier_eval(&self.px, u).0 - x;
            iter += 1;
        }
        if f.abs() <= UTOL {
            return u;
        }
        // Bisection fallback inside the bracket.
        let (mut lo, mut hi) = (ua, ub);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            let fm = bezier_eval(&self.px, mid).0 - x;
            if fm.abs() <= UTOL || hi - lo <= f64::EPSILON {
                return mid;
            }
            if fm < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }
}

/// Value, first and second derivative of a curve at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurveEval {
    /// y(x).
    pub value: f64,
    /// dy/dx.
    pub d1: f64,
    /// d²y/dx².
    pub d2: f64,
}

/// A smooth curve of quintic Bézier segments with linear extrapolation.
#[derive(Clone, Debug)]
pub struct SmoothSegmentedFunction {
    segments: Vec<Segment>,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    dydx0: f64,
    dydx1: f64,
}

impl SmoothSegmentedFunction {
    /// Builds the curve from per-segment control points, the domain [x0, x1], the
    /// values y0, y1 and slopes dydx0, dydx1 used for extrapolation beyond the domain.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctrl_x: &[[f64; 6]],
        ctrl_y: &[[f64; 6]],
        x0: f64,
        x1: f64,
        y0: f64,
        y1: f64,
        dydx0: f64,
        dydx1: f64,
    ) -> SmoothSegmentedFunction {
        let segments = ctrl_x
            .iter()
            .zip(ctrl_y)
            .map(|(px, py)| Segment::new(*px, *py))
            .collect();
        SmoothSegmentedFunction {
            segments,
            x0,
            x1,
            y0,
            y1,
            dydx0,
            dydx1,
        }
    }

    /// The domain [x_min, x_max] covered by the Bézier segments.
    pub fn domain(&self) -> (f64, f64) {
        (self.x0, self.x1)
    }

    /// Value, slope and curvature at `x` (linear extrapolation outside the domain).
    pub fn eval(&self, x: f64) -> CurveEval {
        if x < self.x0 {
            return CurveEval {
                value: self.y0 + self.dydx0 * (x - self.x0),
                d1: self.dydx0,
                d2: 0.0,
            };
        }
        if x > self.x1 {
            return CurveEval {
                value: self.y1 + self.dydx1 * (x - self.x1),
                d1: self.dydx1,
                d2: 0.0,
            };
        }
        if x.is_nan() {
            return CurveEval {
                value: f64::NAN,
                d1: f64::NAN,
                d2: f64::NAN,
            };
        }
        // First segment whose [x_start, x_end) holds x, else the last one (x == x_max).
        let seg = self
            .segments
            .iter()
            .find(|s| x >= s.px[0] && x < s.px[5])
            .unwrap_or_else(|| &self.segments[self.segments.len() - 1]);
        let u = seg.solve_u(x);
        let (_, xd1, xd2) = bezier_eval(&seg.px, u);
        let (y, yd1, yd2) = bezier_eval(&seg.py, u);
        CurveEval {
            value: y,
            d1: yd1 / xd1,
            d2: (yd2 * xd1 - yd1 * xd2) / (xd1 * xd1 * xd1),
        }
    }

    /// y(x).
    pub fn value(&self, x: f64) -> f64 {
        self.eval(x).value
    }

    /// dy/dx.
    pub fn slope(&self, x: f64) -> f64 {
        self.eval(x).d1
    }

    /// d²y/dx².
    pub fn curvature(&self, x: f64) -> f64 {
        self.eval(x).d2
    }

    /// Control points of every segment, (Px, Py).
    pub fn control_points(&self) -> Vec<([f64; 6], [f64; 6])> {
        self.segments.iter().map(|s| (s.px, s.py)).collect()
    }
}

/// OpenSim's `scaleCurviness`: c = 0.1 + 0.8 κ.
pub fn scale_curviness(curviness: f64) -> f64 {
    0.1 + 0.8 * curviness
}

/// Control points of a chain of corners, (Px per segment, Py per segment).
type ControlPoints = (Vec<[f64; 6]>, Vec<[f64; 6]>);

/// Fails with `InvalidParameter` unless `ok` (NaN comparisons are not ok).
fn require(
    ok: bool,
    component: &str,
    parameter: &'static str,
    value: f64,
    expected: String,
) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(invalid(component, parameter, value, expected))
    }
}

fn invalid(component: &str, parameter: &'static str, value: f64, expected: String) -> MsfeError {
    MsfeError::InvalidParameter {
        component: component.to_string(),
        parameter,
        value,
        expected,
    }
}

/// Control points of a quintic Bézier corner from (x0, y0, dydx0) to (x1, y1, dydx1)
/// with scaled curviness `c` ∈ [0, 1] (OpenSim's `calcQuinticBezierCornerControlPoints`).
/// Fails when the two tangents do not form a C-shaped corner.
#[allow(clippy::too_many_arguments)]
pub fn corner_control_points(
    component: &str,
    x0: f64,
    y0: f64,
    dydx0: f64,
    x1: f64,
    y1: f64,
    dydx1: f64,
    c: f64,
) -> Result<([f64; 6], [f64; 6])> {
    require(
        (0.0..=1.0).contains(&c),
        component,
        "curviness",
        c,
        "in [0, 1]".into(),
    )?;
    let xc = if (dydx0 - dydx1).abs() > ROOT_EPS {
        (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
    } else {
        0.5 * (x1 + x0)
    };
    let yc = (xc - x1) * dydx1 + y1;
    let a = (xc - x0).powi(2) + (yc - y0).powi(2);
    let b = (xc - x1).powi(2) + (yc - y1).powi(2);
    let d = (x1 - x0).powi(2) + (y1 - y0).powi(2);
    require(
        d > a && d > b,
        component,
        "corner slopes",
        dydx0,
        format!(
            "tangents at ({x0}, {y0}) slope {dydx0} and ({x1}, {y1}) slope {dydx1} \
                 forming a C-shaped corner"
        ),
    )?;
    let x0m = x0 + c * (xc - x0);
    let y0m = y0 + c * (yc - y0);
    let x1m = x1 + c * (xc - x1);
    let y1m = y1 + c * (yc - y1);
    Ok(([x0, x0m, x0m, x1m, x1m, x1], [y0, y0m, y0m, y1m, y1m, y1]))
}

/// Builds the curve through a chain of corner points (x, y, slope), all with curviness `c`.
fn chain(component: &str, pts: &[(f64, f64, f64)], c: f64) -> Result<ControlPoints> {
    let mut cx = Vec::with_capacity(pts.len() - 1);
    let mut cy = Vec::with_capacity(pts.len() - 1);
    for w in pts.windows(2) {
        let (px, py) =
            corner_control_points(component, w[0].0, w[0].1, w[0].2, w[1].0, w[1].1, w[1].2, c)?;
        cx.push(px);
        cy.push(py);
    }
    Ok((cx, cy))
}

/// Millard's active force-length curve (`createFiberActiveForceLengthCurve`).
///
/// x0 < x1 < x2 < x3: the normalised fibre lengths where the curve leaves `ylow`, ends the
/// shallow ascending limb, peaks (value 1) and returns to `ylow`; `dydx` the shallow
/// ascending slope; `curviness` ∈ [0, 1].
#[allow(clippy::too_many_arguments)]
pub fn fiber_active_force_length_curve(
    component: &str,
    x0: f64,
    x1: f64,
    x2: f64,
    x3: f64,
    ylow: f64,
    dydx: f64,
    curviness: f64,
) -> Result<SmoothSegmentedFunction> {
    require(
        x0 >= 0.0,
        component,
        "min_norm_active_fiber_length",
        x0,
        ">= 0".into(),
    )?;
    require(
        x1 > x0 + ROOT_EPS,
        component,
        "transition_norm_fiber_length",
        x1,
        format!("> min_norm_active_fiber_length ({x0})"),
    )?;
    require(
        x2 > x1 + ROOT_EPS,
        component,
        "transition_norm_fiber_length",
        x1,
        format!("< {x2}"),
    )?;
    require(
        x3 > x2 + ROOT_EPS,
        component,
        "max_norm_active_fiber_length",
        x3,
        format!("> {x2}"),
    )?;
    require(ylow >= 0.0, component, "minimum_value", ylow, ">= 0".into())?;
    let upper = (1.0 - ylow) / (x2 - x1);
    require(
        (0.0..upper).contains(&dydx),
        component,
        "shallow_ascending_slope",
        dydx,
        format!("in [0, {upper})"),
    )?;
    require(
        (0.0..=1.0).contains(&curviness),
        component,
        "curviness",
        curviness,
        "in [0, 1]".into(),
    )?;
    let c = scale_curviness(curviness);
    let x_delta = 0.05 * x2;
    let xs = x2 - x_delta;
    let y0 = 0.0;
    let y1 = 1.0 - dydx * (xs - x1);
    let dydx01 = 1.25 * (y1 - y0) / (x1 - x0);
    let x01 = x0 + 0.5 * (x1 - x0);
    let y01 = y0 + 0.5 * (y1 - y0);
    let x1s = x1 + 0.5 * (xs - x1);
    let y1s = y1 + 0.5 * (1.0 - y1);
    let (y2, y3) = (1.0, 0.0);
    let x23 = (x2 + x_delta) + 0.5 * (x3 - (x2 + x_delta));
    let y23 = y2 + 0.5 * (y3 - y2);
    let dydx23 = (y3 - y2) / ((x3 - x_delta) - (x2 + x_delta));
    let (cx, cy) = chain(
        component,
        &[
            (x0, ylow, 0.0),
            (x01, y01, dydx01),
            (x1s, y1s, dydx),
            (x2, y2, 0.0),
            (x23, y23, dydx23),
            (x3, ylow, 0.0),
        ],
        c,
    )?;
    Ok(SmoothSegmentedFunction::new(
        &cx, &cy, x0, x3, ylow, ylow, 0.0, 0.0,
    ))
}

/// Corner points of the force-velocity curve shared by the curve and its inverse.
#[allow(clippy::too_many_arguments)]
fn fv_corners(
    component: &str,
    fmax_e: f64,
    dydx_c: f64,
    dydx_near_c: f64,
    dydx_iso: f64,
    dydx_e: f64,
    dydx_near_e: f64,
    conc_curviness: f64,
    ecc_curviness: f64,
) -> Result<ControlPoints> {
    require(
        (0.0..=1.0).contains(&conc_curviness),
        component,
        "concentric_curviness",
        conc_curviness,
        "in [0, 1]".into(),
    )?;
    require(
        (0.0..=1.0).contains(&ecc_curviness),
        component,
        "eccentric_curviness",
        ecc_curviness,
        "in [0, 1]".into(),
    )?;
    let cc = scale_curviness(conc_curviness);
    let ce = scale_curviness(ecc_curviness);
    let (xc, yc) = (-1.0, 0.0);
    let x_near_c = -0.9;
    let y_near_c = yc + 0.5 * dydx_near_c * (x_near_c - xc) + 0.5 * dydx_c * (x_near_c - xc);
    let (x_iso, y_iso) = (0.0, 1.0);
    let (xe, ye) = (1.0, fmax_e);
    let x_near_e = 0.9;
    let y_near_e = ye + 0.5 * dydx_near_e * (x_near_e - xe) + 0.5 * dydx_e * (x_near_e - xe);
    let (mut cx, mut cy) = chain(
        component,
        &[
            (xc, yc, dydx_c),
            (x_near_c, y_near_c, dydx_near_c),
            (x_iso, y_iso, dydx_iso),
        ],
        cc,
    )?;
    let (ex, ey) = chain(
        component,
        &[
            (x_iso, y_iso, dydx_iso),
            (x_near_e, y_near_e, dydx_near_e),
            (xe, ye, dydx_e),
        ],
        ce,
    )?;
    cx.extend(ex);
    cy.extend(ey);
    Ok((cx, cy))
}

/// Millard's force-velocity curve (`createFiberForceVelocityCurve`) over normalised fibre
/// velocity [−1, 1] (negative = shortening).
#[allow(clippy::too_many_arguments)]
pub fn fiber_force_velocity_curve(
    component: &str,
    fmax_e: f64,
    dydx_c: f64,
    dydx_near_c: f64,
    dydx_iso: f64,
    dydx_e: f64,
    dydx_near_e: f64,
    conc_curviness: f64,
    ecc_curviness: f64,
) -> Result<SmoothSegmentedFunction> {
    require(
        fmax_e > 1.0,
        component,
        "max_eccentric_velocity_force_multiplier",
        fmax_e,
        "> 1".into(),
    )?;
    require(
        (0.0..1.0).contains(&dydx_c),
        component,
        "concentric_slope_at_vmax",
        dydx_c,
        "in [0, 1)".into(),
    )?;
    require(
        dydx_near_c > dydx_c && dydx_near_c <= 1.0,
        component,
        "concentric_slope_near_vmax",
        dydx_near_c,
        format!("in ({dydx_c}, 1]"),
    )?;
    require(
        dydx_iso > 1.0,
        component,
        "isometric_slope",
        dydx_iso,
        "> 1".into(),
    )?;
    require(
        (0.0..fmax_e - 1.0).contains(&dydx_e),
        component,
        "eccentric_slope_at_vmax",
        dydx_e,
        format!("in [0, {})", fmax_e - 1.0),
    )?;
    require(
        (dydx_e..fmax_e - 1.0).contains(&dydx_near_e),
        component,
        "eccentric_slope_near_vmax",
        dydx_near_e,
        format!("in [{dydx_e}, {})", fmax_e - 1.0),
    )?;
    let (cx, cy) = fv_corners(
        component,
        fmax_e,
        dydx_c,
        dydx_near_c,
        dydx_iso,
        dydx_e,
        dydx_near_e,
        conc_curviness,
        ecc_curviness,
    )?;
    Ok(SmoothSegmentedFunction::new(
        &cx, &cy, -1.0, 1.0, 0.0, fmax_e, dydx_c, dydx_e,
    ))
}

/// Inverse of Millard's force-velocity curve (`createFiberForceVelocityInverseCurve`):
/// normalised fibre velocity as a function of the force-velocity multiplier. The end
/// slopes must be strictly positive so that the inverse has finite end slopes.
#[allow(clippy::too_many_arguments)]
pub fn fiber_force_velocity_inverse_curve(
    component: &str,
    fmax_e: f64,
    dydx_c: f64,
    dydx_near_c: f64,
    dydx_iso: f64,
    dydx_e: f64,
    dydx_near_e: f64,
    conc_curviness: f64,
    ecc_curviness: f64,
) -> Result<SmoothSegmentedFunction> {
    require(
        fmax_e > 1.0,
        component,
        "max_eccentric_velocity_force_multiplier",
        fmax_e,
        "> 1".into(),
    )?;
    require(
        dydx_c > SIGNIFICANT_REAL && dydx_c < 1.0,
        component,
        "concentric_slope_at_vmax",
        dydx_c,
        "in (0, 1)".into(),
    )?;
    require(
        dydx_near_c > dydx_c && dydx_near_c < 1.0,
        component,
        "concentric_slope_near_vmax",
        dydx_near_c,
        format!("in ({dydx_c}, 1)"),
    )?;
    require(
        dydx_iso > 1.0,
        component,
        "isometric_slope",
        dydx_iso,
        "> 1".into(),
    )?;
    require(
        dydx_e > SIGNIFICANT_REAL && dydx_e < fmax_e - 1.0,
        component,
        "eccentric_slope_at_vmax",
        dydx_e,
        format!("in (0, {})", fmax_e - 1.0),
    )?;
    require(
        (dydx_e..fmax_e - 1.0).contains(&dydx_near_e),
        component,
        "eccentric_slope_near_vmax",
        dydx_near_e,
        format!("in [{dydx_e}, {})", fmax_e - 1.0),
    )?;
    let (cx, cy) = fv_corners(
        component,
        fmax_e,
        dydx_c,
        dydx_near_c,
        dydx_iso,
        dydx_e,
        dydx_near_e,
        conc_curviness,
        ecc_curviness,
    )?;
    Ok(SmoothSegmentedFunction::new(
        &cy,
        &cx,
        0.0,
        fmax_e,
        -1.0,
        1.0,
        1.0 / dydx_c,
        1.0 / dydx_e,
    ))
}

/// Millard's passive fibre force-length curve (`createFiberForceLengthCurve`): zero at
/// strain `e_zero`, one at strain `e_iso`, slope `k_low` near the foot and `k_iso` at one
/// normalised force.
pub fn fiber_force_length_curve(
    component: &str,
    e_zero: f64,
    e_iso: f64,
    k_low: f64,
    k_iso: f64,
    curviness: f64,
) -> Result<SmoothSegmentedFunction> {
    require(
        e_iso > e_zero,
        component,
        "strain_at_one_norm_force",
        e_iso,
        format!("> strain_at_zero_force ({e_zero})"),
    )?;
    let k_min = 1.0 / (e_iso - e_zero);
    require(
        k_iso > k_min,
        component,
        "stiffness_at_one_norm_force",
        k_iso,
        format!("> 1/(strain_at_one_norm_force - strain_at_zero_force) = {k_min}"),
    )?;
    require(
        k_low > 0.0 && k_low < k_min,
        component,
        "stiffness_at_low_force",
        k_low,
        format!("in (0, {k_min})"),
    )?;
    require(
        (0.0..=1.0).contains(&curviness),
        component,
        "curviness",
        curviness,
        "in [0, 1]".into(),
    )?;
    let c = scale_curviness(curviness);
    let x_zero = 1.0 + e_zero;
    let x_iso = 1.0 + e_iso;
    let delta_x = (0.1 / k_iso).min(0.1 * (x_iso - x_zero));
    let x_low = x_zero + delta_x;
    let x_foot = x_zero + 0.5 * (x_low - x_zero);
    let y_low = k_low * (x_low - x_foot);
    let (cx, cy) = chain(
        component,
        &[
            (x_zero, 0.0, 0.0),
            (x_low, y_low, k_low),
            (x_iso, 1.0, k_iso),
        ],
        c,
    )?;
    Ok(SmoothSegmentedFunction::new(
        &cx, &cy, x_zero, x_iso, 0.0, 1.0, 0.0, k_iso,
    ))
}

/// Millard's tendon force-length curve (`createTendonForceLengthCurve`): zero at
/// normalised length 1, one at 1 + `e_iso` with slope `k_iso`; the toe ends at
/// normalised force `f_toe`.
pub fn tendon_force_length_curve(
    component: &str,
    e_iso: f64,
    k_iso: f64,
    f_toe: f64,
    curviness: f64,
) -> Result<SmoothSegmentedFunction> {
    require(
        e_iso > 0.0,
        component,
        "strain_at_one_norm_force",
        e_iso,
        "> 0".into(),
    )?;
    require(
        f_toe > 0.0 && f_toe < 1.0,
        component,
        "norm_force_at_toe_end",
        f_toe,
        "in (0, 1)".into(),
    )?;
    require(
        k_iso > 1.0 / e_iso,
        component,
        "stiffness_at_one_norm_force",
        k_iso,
        format!("> 1/strain_at_one_norm_force = {}", 1.0 / e_iso),
    )?;
    require(
        (0.0..=1.0).contains(&curviness),
        component,
        "curviness",
        curviness,
        "in [0, 1]".into(),
    )?;
    let c = scale_curviness(curviness);
    let x_iso = 1.0 + e_iso;
    let x_toe = (f_toe - 1.0) / k_iso + x_iso;
    let x_foot = 1.0 + (x_toe - 1.0) / 10.0;
    let y_foot = 0.0;
    let y_toe_mid = f_toe * 0.5;
    let x_toe_mid = (y_toe_mid - 1.0) / k_iso + x_iso;
    let dydx_toe_mid = (y_toe_mid - y_foot) / (x_toe_mid - x_foot);
    let x_toe_ctrl = x_foot + 0.5 * (x_toe_mid - x_foot);
    let y_toe_ctrl = y_foot + dydx_toe_mid * (x_toe_ctrl - x_foot);
    let (cx, cy) = chain(
        component,
        &[
            (1.0, 0.0, 0.0),
            (x_toe_ctrl, y_toe_ctrl, dydx_toe_mid),
            (x_toe, f_toe, k_iso),
        ],
        c,
    )?;
    Ok(SmoothSegmentedFunction::new(
        &cx, &cy, 1.0, x_toe, 0.0, f_toe, 0.0, k_iso,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central-difference check of d1 and d2. Step 1e-6 on O(1) abscissae: truncation
    /// error O(h²·y''') ≈ 1e-12 and rounding O(ε/h) ≈ 1e-10 for d1, O(ε/h²) ≈ 1e-4
    /// relative to |y| for d2, hence the tolerances 1e-6 (d1) and 1e-3 (d2, with h=1e-5).
    fn check_derivatives(f: &SmoothSegmentedFunction, xs: &[f64]) {
        for &x in xs {
            let h = 1e-6;
            let e = f.eval(x);
            let fd1 = (f.value(x + h) - f.value(x - h)) / (2.0 * h);
            assert!(
                (fd1 - e.d1).abs() <= 1e-6 * (1.0 + e.d1.abs()),
                "d1 at {x}: {fd1} vs {}",
                e.d1
            );
            let h2 = 1e-5;
            let fd2 = (f.slope(x + h2) - f.slope(x - h2)) / (2.0 * h2);
            assert!(
                (fd2 - e.d2).abs() <= 1e-3 * (1.0 + e.d2.abs()),
                "d2 at {x}: {fd2} vs {}",
                e.d2
            );
        }
    }

    fn joins(f: &SmoothSegmentedFunction) -> Vec<f64> {
        f.control_points()
            .iter()
            .skip(1)
            .map(|(px, _)| px[0])
            .collect()
    }

    #[test]
    fn bezier_endpoints_and_corner() {
        let (px, py) = corner_control_points("t", 0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 0.5).unwrap();
        // Tangents y = 0 and y = 1 + 2(x - 1) meet at (0.5, 0).
        assert!((px[1] - 0.25).abs() < 1e-15 && (py[1]).abs() < 1e-15);
        assert!((px[3] - 0.75).abs() < 1e-15 && (py[3] - 0.5).abs() < 1e-15);
        let (x, dx, _) = bezier_eval(&px, 0.0);
        assert!(x.abs() < 1e-15 && dx > 0.0);
        let (y1, _, _) = bezier_eval(&py, 1.0);
        assert!((y1 - 1.0).abs() < 1e-15);
    }

    #[test]
    fn s_shaped_corner_is_rejected() {
        // Slopes 0.5 at (0,0) and 0.4 at (1,1): the tangents meet at (6, 3), far beyond
        // the two points, so the corner would be S-shaped.
        assert!(corner_control_points("t", 0.0, 0.0, 0.5, 1.0, 1.0, 0.4, 0.5).is_err());
        assert!(corner_control_points("t", 0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 1.5).is_err());
    }

    #[test]
    fn active_force_length_known_values() {
        let f = fiber_active_force_length_curve("t", 0.4441, 0.73, 1.0, 1.8123, 0.1, 0.8616, 1.0)
            .unwrap();
        assert!((f.value(1.0) - 1.0).abs() < 1e-12);
        assert!(f.slope(1.0).abs() < 1e-10);
        assert!((f.value(0.4441) - 0.1).abs() < 1e-12);
        assert!((f.value(1.8123) - 0.1).abs() < 1e-12);
        // Linear extrapolation with zero slope outside.
        assert!((f.value(0.2) - 0.1).abs() < 1e-15 && (f.value(2.5) - 0.1).abs() < 1e-15);
        let xs: Vec<f64> = (1..60).map(|i| 0.45 + i as f64 * 0.0225).collect();
        check_derivatives(&f, &xs);
        // C² continuity at segment joins: values and slopes from both sides agree.
        for xj in joins(&f) {
            let (l, r) = (f.eval(xj - 1e-9), f.eval(xj + 1e-9));
            assert!((l.value - r.value).abs() < 1e-7);
            assert!((l.d1 - r.d1).abs() < 1e-5 * (1.0 + l.d1.abs()));
        }
    }

    #[test]
    fn force_velocity_and_inverse() {
        let fv = fiber_force_velocity_curve("t", 1.4, 0.0, 0.25, 5.0, 0.0, 0.15, 0.6, 0.9).unwrap();
        assert!((fv.value(0.0) - 1.0).abs() < 1e-12);
        assert!((fv.slope(0.0) - 5.0).abs() < 1e-9);
        assert!(fv.value(-1.0).abs() < 1e-12);
        assert!((fv.value(1.0) - 1.4).abs() < 1e-12);
        assert!((fv.value(-1.5)).abs() < 1e-15);
        let xs: Vec<f64> = (1..40).map(|i| -0.975 + i as f64 * 0.049).collect();
        check_derivatives(&fv, &xs);
        let inv =
            fiber_force_velocity_inverse_curve("t", 1.4, 0.125, 0.25, 5.0, 0.075, 0.15, 0.6, 0.9)
                .unwrap();
        let fv2 =
            fiber_force_velocity_curve("t", 1.4, 0.125, 0.25, 5.0, 0.075, 0.15, 0.6, 0.9).unwrap();
        for v in [-0.95, -0.5, -0.1, 0.0, 0.2, 0.7, 0.95] {
            let back = inv.value(fv2.value(v));
            assert!((back - v).abs() < 1e-10, "{v} -> {back}");
        }
        assert!(fiber_force_velocity_inverse_curve(
            "t", 1.4, 0.0, 0.25, 5.0, 0.075, 0.15, 0.6, 0.9
        )
        .is_err());
    }

    #[test]
    fn passive_and_tendon_known_values() {
        let fpe = fiber_force_length_curve("t", 0.0, 0.7, 0.2, 2.0 / 0.7, 0.75).unwrap();
        assert!(fpe.value(1.0).abs() < 1e-15);
        assert!((fpe.value(1.7) - 1.0).abs() < 1e-12);
        assert!((fpe.slope(1.7) - 2.0 / 0.7).abs() < 1e-9);
        assert!(fpe.value(0.8).abs() < 1e-15);
        let xs: Vec<f64> = (1..50).map(|i| 1.0 + i as f64 * 0.0139).collect();
        check_derivatives(&fpe, &xs);
        let e0 = 0.049;
        let fse = tendon_force_length_curve("t", e0, 1.375 / e0, 2.0 / 3.0, 0.5).unwrap();
        assert!(fse.value(1.0).abs() < 1e-15);
        assert!((fse.value(1.0 + e0) - 1.0).abs() < 1e-12);
        assert!((fse.slope(1.0 + e0) - 1.375 / e0).abs() < 1e-9);
        let xs: Vec<f64> = (1..50).map(|i| 1.0 + i as f64 * 0.00098).collect();
        check_derivatives(&fse, &xs);
    }

    #[test]
    fn factory_bounds() {
        let afl = |x0, x1, x3, yl, s, c| {
            fiber_active_force_length_curve("t", x0, x1, 1.0, x3, yl, s, c).is_err()
        };
        assert!(afl(-0.1, 0.73, 1.8, 0.1, 0.8, 1.0));
        assert!(afl(0.8, 0.73, 1.8, 0.1, 0.8, 1.0));
        assert!(afl(0.44, 1.2, 1.8, 0.1, 0.8, 1.0));
        assert!(afl(0.44, 0.73, 0.9, 0.1, 0.8, 1.0));
        assert!(afl(0.44, 0.73, 1.8, -0.1, 0.8, 1.0));
        assert!(afl(0.44, 0.73, 1.8, 0.1, 4.0, 1.0));
        assert!(afl(0.44, 0.73, 1.8, 0.1, 0.8, 1.1));
        let fv = |fe, c, nc, iso, e, ne| {
            fiber_force_velocity_curve("t", fe, c, nc, iso, e, ne, 0.6, 0.9).is_err()
        };
        assert!(fv(1.0, 0.0, 0.25, 5.0, 0.0, 0.15));
        assert!(fv(1.4, 1.0, 0.25, 5.0, 0.0, 0.15));
        assert!(fv(1.4, 0.3, 0.25, 5.0, 0.0, 0.15));
        assert!(fv(1.4, 0.0, 0.25, 1.0, 0.0, 0.15));
        assert!(fv(1.4, 0.0, 0.25, 5.0, 0.5, 0.6));
        assert!(fv(1.4, 0.0, 0.25, 5.0, 0.1, 0.05));
        assert!(fiber_force_velocity_curve("t", 1.4, 0.0, 0.25, 5.0, 0.0, 0.15, 1.2, 0.9).is_err());
        assert!(
            fiber_force_velocity_curve("t", 1.4, 0.0, 0.25, 5.0, 0.0, 0.15, 0.6, -0.1).is_err()
        );
        assert!(fiber_force_length_curve("t", 0.7, 0.7, 0.2, 3.0, 0.75).is_err());
        assert!(fiber_force_length_curve("t", 0.0, 0.7, 0.2, 1.0, 0.75).is_err());
        assert!(fiber_force_length_curve("t", 0.0, 0.7, 0.0, 3.0, 0.75).is_err());
        assert!(fiber_force_length_curve("t", 0.0, 0.7, 0.2, 3.0, 2.0).is_err());
        assert!(tendon_force_length_curve("t", 0.0, 30.0, 0.6, 0.5).is_err());
        assert!(tendon_force_length_curve("t", 0.049, 30.0, 1.0, 0.5).is_err());
        assert!(tendon_force_length_curve("t", 0.049, 10.0, 0.6, 0.5).is_err());
        assert!(tendon_force_length_curve("t", 0.049, 30.0, 0.6, -0.5).is_err());
    }

    #[test]
    fn hand_computed_control_points_of_passive_curve() {
        // e0 = 0, e1 = 0.7, kLow = 0.2, kIso = 2/0.7, c = 0.1 + 0.8*0.75 = 0.7.
        // deltaX = min(0.1*0.35, 0.07) = 0.035; xLow = 1.035; xFoot = 1.0175;
        // yLow = 0.2*0.0175 = 0.0035. First corner tangents: y = 0 and
        // y = 0.0035 + 0.2(x - 1.035) meet at x = 1.0175, so Px1 = 1 + 0.7*0.0175.
        let f = fiber_force_length_curve("t", 0.0, 0.7, 0.2, 2.0 / 0.7, 0.75).unwrap();
        let cp = f.control_points();
        assert!((cp[0].0[1] - (1.0 + 0.7 * 0.0175)).abs() < 1e-14);
        assert!((cp[0].1[5] - 0.0035).abs() < 1e-15);
        assert!((cp[1].0[0] - 1.035).abs() < 1e-15);
    }
}
