//! Coordinates over time, with the speeds and accelerations OpenSim's tools derive from them.
//!
//! From a coordinates table, as OpenSim's tools do:
//! 1. columns are matched to coordinates by name (or by their state path
//!    `/jointset/<joint>/<coordinate>/value`) and converted to rad where `inDegrees=yes`;
//! 2. with a cut-off ≥ 0, each column is padded by odd reflection (half its length at each
//!    end), resampled to uniform steps if needed and low-pass filtered
//!    ([`crate::ms::filter`]);
//! 3. each coordinate is fitted with a natural quintic interpolating spline
//!    ([`crate::ms::spline`]); speeds are its first derivative;
//! 4. accelerations are either the second derivative of that spline
//!    (`InverseDynamicsTool`) or the derivative of a second quintic spline through the speeds
//!    (`AnalyzeTool`, whose analyses spline the states again).
//!
//! Coupled coordinates are then set from their independent coordinate, with their rates.

use crate::io::sto::Table;
use crate::ms::filter::{lowpass_iir, pad_odd};
use crate::ms::model::Model;
use crate::ms::spline::NaturalSpline;
use crate::{MsfeError, Result};

/// Samples beyond the analysed window over which splines are still fitted. The influence
/// of a sample on a natural quintic interpolant decays by a factor of about 0.43 per knot
/// (the dominant root of the quintic Euler–Frobenius polynomial), so 60 samples change the
/// window's values by less than 1e-21 of the data: the same as fitting the whole file, as
/// OpenSim does, at a fraction of the cost.
pub const SPLINE_MARGIN: usize = 60;

/// How accelerations are obtained from coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AccelerationMethod {
    /// q̈ = S_q″ (OpenSim's `InverseDynamicsTool`).
    SecondDerivative,
    /// q̈ = S_u′ with S_u the spline through u = S_q′ at the samples (OpenSim's
    /// `AnalyzeTool` analyses).
    SplineOfSpeeds,
}

/// Coordinates, speeds and accelerations at a list of times, for every model coordinate.
#[derive(Clone, Debug)]
pub struct Motion {
    pub time: Vec<f64>,
    /// Index of each row among the samples of the (resampled) data: OpenSim's step number.
    pub step: Vec<usize>,
    /// `q[row][coordinate]` [rad or m].
    pub q: Vec<Vec<f64>>,
    pub u: Vec<Vec<f64>>,
    pub udot: Vec<Vec<f64>>,
}

/// Settings for [`Motion::from_table`].
#[derive(Clone, Copy, Debug)]
pub struct MotionSettings {
    /// Low-pass cut-off [Hz]; negative for none.
    pub lowpass_hz: f64,
    /// Only rows in this time window are needed (splines are still fitted well beyond it,
    /// see [`SPLINE_MARGIN`]).
    pub window: Option<(f64, f64)>,
    pub acceleration: AccelerationMethod,
}

fn column_for(table: &Table, model: &Model, c: usize) -> Option<usize> {
    let name = &model.coordinates[c].name;
    if let Some(i) = table.column_index(name) {
        return Some(i);
    }
    let joint = &model.joints[model.coordinates[c].joint].name;
    let path = format!("/jointset/{joint}/{name}/value");
    table.column_index(&path)
}

impl Motion {
    /// Builds the motion for all rows of `table` (padding rows are fitted but not kept).
    pub fn from_table(model: &Model, table: &Table, settings: MotionSettings) -> Result<Motion> {
        let nq = model.nq();
        let n = table.nrows();
        if n < 2 {
            return Err(MsfeError::Parse {
                path: table.path.clone(),
                line: 1,
                message: "need at least two rows of coordinates".into(),
            });
        }
        // 1. Columns in model units.
        let mut cols: Vec<Vec<f64>> = Vec::with_capacity(nq);
        for c in 0..nq {
            let coord = &model.coordinates[c];
            match column_for(table, model, c) {
                Some(i) => {
                    let scale = if table.in_degrees && coord.motion_type.in_degrees_in_files() {
                        std::f64::consts::PI / 180.0
                    } else {
                        1.0
                    };
                    cols.push(table.columns[i].iter().map(|v| v * scale).collect());
                }
                None if coord.locked || model.is_dependent(crate::ms::model::CoordId(c as u32)) => {
                    cols.push(vec![coord.default_value; n]);
                }
                None => {
                    return Err(MsfeError::NotFound {
                        path: table.path.clone(),
                        what: "coordinate column",
                        name: coord.name.clone(),
                        context: " (the model's coordinate has no column)".into(),
                    })
                }
            }
        }
        // 2. Filtering.
        let mut time = table.time.clone();
        let mut pad_rows = 0;
        if settings.lowpass_hz >= 0.0 {
            let (t_u, cols_u) = uniform(&time, &cols);
            let pad = t_u.len() / 2;
            pad_rows = pad;
            let tp = pad_odd(&t_u, pad);
            let dt = (t_u[t_u.len() - 1] - t_u[0]) / (t_u.len() - 1) as f64;
            cols = cols_u
                .iter()
                .map(|c| lowpass_iir(dt, settings.lowpass_hz, &pad_odd(c, pad)))
                .collect();
            time = tp;
        }
        // Repeated time stamps (a duplicated last row is common) keep their first row.
        if time.windows(2).any(|w| w[1] == w[0]) {
            let keep: Vec<usize> = (0..time.len())
                .filter(|&i| i == 0 || time[i] != time[i - 1])
                .collect();
            time = keep.iter().map(|&i| time[i]).collect();
            for c in cols.iter_mut() {
                *c = keep.iter().map(|&i| c[i]).collect();
            }
        }
        if time.windows(2).any(|w| w[1] <= w[0]) {
            return Err(MsfeError::Parse {
                path: table.path.clone(),
                line: 1,
                message: "times must increase strictly".into(),
            });
        }
        // Splines are fitted over the window and SPLINE_MARGIN samples either side.
        let (w0, w1) = settings
            .window
            .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
        let first = time
            .partition_point(|&t| t < w0 - 1e-9)
            .saturating_sub(SPLINE_MARGIN);
        let last = (time.partition_point(|&t| t <= w1 + 1e-9) + SPLINE_MARGIN).min(time.len());
        if first > 0 || last < time.len() {
            time = time[first..last].to_vec();
            for c in cols.iter_mut() {
                *c = c[first..last].to_vec();
            }
        }
        // 3.–4. Splines.
        let lo = table.time[0].max(w0);
        let hi = table.time[n - 1].min(w1);
        let keep: Vec<usize> = (0..time.len())
            .filter(|&i| time[i] >= lo - 1e-9 && time[i] <= hi + 1e-9)
            .collect();
        let out_t: Vec<f64> = keep.iter().map(|&i| time[i]).collect();
        let nr = out_t.len();
        let mut q = vec![vec![0.0; nq]; nr];
        let mut u = vec![vec![0.0; nq]; nr];
        let mut udot = vec![vec![0.0; nq]; nr];
        for c in 0..nq {
            let s = NaturalSpline::new(5, &time, &cols[c]).ok_or_else(|| {
                MsfeError::Invalid(format!(
                    "{}: cannot fit a spline to coordinate '{}'",
                    table.path.display(),
                    model.coordinates[c].name
                ))
            })?;
            match settings.acceleration {
                AccelerationMethod::SecondDerivative => {
                    for (r, &t) in out_t.iter().enumerate() {
                        let e = s.eval(t, 2);
                        q[r][c] = e[0];
                        u[r][c] = e[1];
                        udot[r][c] = e[2];
                    }
                }
                AccelerationMethod::SplineOfSpeeds => {
                    let speeds: Vec<f64> = time.iter().map(|&t| s.derivative(t)).collect();
                    let su = NaturalSpline::new(5, &time, &speeds).ok_or_else(|| {
                        MsfeError::Invalid(format!(
                            "cannot fit a spline to the speed of '{}'",
                            model.coordinates[c].name
                        ))
                    })?;
                    for (r, &t) in out_t.iter().enumerate() {
                        q[r][c] = s.value(t);
                        u[r][c] = speeds[keep[r]];
                        udot[r][c] = su.derivative(t);
                    }
                }
            }
        }
        for r in 0..nr {
            model.enforce_couplers(&mut q[r]);
            let (ur, ar) = (&mut u[r], &mut udot[r]);
            model.enforce_coupler_rates(&q[r], ur, ar);
            for (c, coord) in model.coordinates.iter().enumerate() {
                if coord.locked {
                    u[r][c] = 0.0;
                    udot[r][c] = 0.0;
                }
            }
        }
        let pad_offset = if settings.lowpass_hz >= 0.0 {
            pad_rows
        } else {
            0
        };
        Ok(Motion {
            step: keep.iter().map(|&i| i + first - pad_offset).collect(),
            time: out_t,
            q,
            u,
            udot,
        })
    }

    /// Rows whose times lie in [t0, t1] (1e-9 s tolerance).
    pub fn rows_in(&self, t0: f64, t1: f64) -> Vec<usize> {
        (0..self.time.len())
            .filter(|&i| self.time[i] >= t0 - 1e-9 && self.time[i] <= t1 + 1e-9)
            .collect()
    }
}

/// Resamples to uniform steps (the smallest step, as OpenSim does) with a natural quintic
/// spline when the samples are not already uniform.
fn uniform(t: &[f64], cols: &[Vec<f64>]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let n = t.len();
    let dtmin = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min);
    let avg = (t[n - 1] - t[0]) / (n - 1) as f64;
    if avg - dtmin <= 1e-9 * avg.abs().max(1.0) || dtmin <= 0.0 {
        return (t.to_vec(), cols.to_vec());
    }
    let m = ((t[n - 1] - t[0]) / dtmin).floor() as usize + 1;
    let tu: Vec<f64> = (0..m).map(|i| t[0] + i as f64 * dtmin).collect();
    let cu = cols
        .iter()
        .map(|c| match NaturalSpline::new(5, t, c) {
            Some(s) => tu.iter().map(|&x| s.value(x)).collect(),
            None => tu
                .iter()
                .map(|&x| crate::io::sto::interp_linear(t, c, x))
                .collect(),
        })
        .collect();
    (tu, cu)
}
