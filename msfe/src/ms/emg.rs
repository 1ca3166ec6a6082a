//! EMG processing, from raw EMG to the normalised linear envelopes that drive the muscles:
//! band-pass (default 30–450 Hz, second-order Butterworth sections run forward and
//! backward), full-wave rectification, zero-phase low-pass (default 6 Hz, the third-order
//! Butterworth of [`crate::ms::filter`] run both ways), normalisation to maximum voluntary
//! contractions or to the peak over all of a subject's trials, and resampling onto the
//! kinematics time base.
//!
//! A second-order Butterworth section by the bilinear transform with prewarping,
//! K = tan(π f_c / f_s), Q = 1/√2, N = 1 + K/Q + K²:
//!
//! ```text
//! low-pass:  b = [K², 2K², K²]/N,   high-pass: b = [1, −2, 1]/N,
//! a = [1, 2(K² − 1)/N, (1 − K/Q + K²)/N]
//! ```

use serde::{Deserialize, Serialize};

use super::filter::lowpass_iir;
use crate::io::sto::{interp_linear, Table};
use crate::{MsfeError, Result};

/// Settings of the envelope.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct EmgProcessing {
    /// Band-pass corners [Hz]. Default [30, 450]; the upper corner is skipped at or above
    /// half the sampling rate.
    pub band_hz: [f64; 2],
    /// Envelope low-pass cut-off [Hz]. Default 6.
    pub envelope_hz: f64,
}

impl Default for EmgProcessing {
    fn default() -> Self {
        EmgProcessing {
            band_hz: [30.0, 450.0],
            envelope_hz: 6.0,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 3],
}

fn butterworth2(fc: f64, fs: f64, high: bool) -> Biquad {
    let k = (std::f64::consts::PI * fc / fs).tan();
    let q = std::f64::consts::FRAC_1_SQRT_2;
    let n = 1.0 + k / q + k * k;
    let b = if high {
        [1.0 / n, -2.0 / n, 1.0 / n]
    } else {
        [k * k / n, 2.0 * k * k / n, k * k / n]
    };
    Biquad {
        b,
        a: [1.0, 2.0 * (k * k - 1.0) / n, (1.0 - k / q + k * k) / n],
    }
}

fn run(f: &Biquad, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; x.len()];
    // Start from the steady state of the first sample (low-pass) or zero (high-pass).
    let dc = (f.b[0] + f.b[1] + f.b[2]) / (f.a[0] + f.a[1] + f.a[2]);
    let x0 = x.first().copied().unwrap_or(0.0);
    let (mut x1, mut x2, mut y1, mut y2) = (x0, x0, dc * x0, dc * x0);
    for (i, &xi) in x.iter().enumerate() {
        let yi = f.b[0] * xi + f.b[1] * x1 + f.b[2] * x2 - f.a[1] * y1 - f.a[2] * y2;
        y[i] = yi;
        x2 = x1;
        x1 = xi;
        y2 = y1;
        y1 = yi;
    }
    y
}

/// Runs a section forward and backward (zero phase).
fn filtfilt(f: &Biquad, x: &[f64]) -> Vec<f64> {
    let mut y = run(f, x);
    y.reverse();
    let mut z = run(f, &y);
    z.reverse();
    z
}

/// The linear envelope of one raw channel sampled at `fs` [Hz] (not normalised).
pub fn envelope(raw: &[f64], fs: f64, p: &EmgProcessing) -> Vec<f64> {
    let mut x = filtfilt(&butterworth2(p.band_hz[0], fs, true), raw);
    if p.band_hz[1] < 0.5 * fs {
        x = filtfilt(&butterworth2(p.band_hz[1], fs, false), &x);
    }
    for v in x.iter_mut() {
        *v = v.abs();
    }
    lowpass_iir(1.0 / fs, p.envelope_hz, &x)
        .into_iter()
        .map(|v| v.max(0.0))
        .collect()
}

/// Envelopes of every channel of a raw EMG table (uniformly sampled).
pub fn envelopes(raw: &Table, p: &EmgProcessing) -> Result<Table> {
    let n = raw.nrows();
    if n < 8 {
        return Err(MsfeError::Invalid(format!(
            "{}: too few EMG samples ({n})",
            raw.path.display()
        )));
    }
    let dt = (raw.time[n - 1] - raw.time[0]) / (n - 1) as f64;
    if raw
        .time
        .windows(2)
        .any(|w| ((w[1] - w[0]) - dt).abs() > 1e-3 * dt)
    {
        return Err(MsfeError::Invalid(format!(
            "{}: raw EMG must be uniformly sampled",
            raw.path.display()
        )));
    }
    let mut out = Table::new("EMG linear envelopes", raw.labels.clone());
    out.path = raw.path.clone();
    let cols: Vec<Vec<f64>> = raw
        .columns
        .iter()
        .map(|c| envelope(c, 1.0 / dt, p))
        .collect();
    out.time = raw.time.clone();
    out.columns = cols;
    Ok(out)
}

/// Normalises envelopes in place: each channel divided by its MVC value (`mvc`, by label),
/// or by its peak over all the tables given.
pub fn normalise(tables: &mut [Table], mvc: Option<&[(String, f64)]>) -> Result<()> {
    let Some(first) = tables.first() else {
        return Ok(());
    };
    let labels = first.labels.clone();
    let first_path = first.path.clone();
    for label in &labels {
        let scale = match mvc {
            Some(m) => m
                .iter()
                .find(|(l, _)| l == label)
                .map(|x| x.1)
                .ok_or_else(|| MsfeError::NotFound {
                    path: first_path.clone(),
                    what: "MVC value for channel",
                    name: label.clone(),
                    context: String::new(),
                })?,
            None => tables
                .iter()
                .map(|t| {
                    t.column(label)
                        .map(|col| col.iter().fold(0.0f64, |a, b| a.max(*b)))
                })
                .collect::<Result<Vec<f64>>>()?
                .into_iter()
                .fold(0.0, f64::max),
        };
        if scale.is_nan() || scale <= 0.0 {
            return Err(MsfeError::Invalid(format!(
                "EMG channel '{label}': normalisation value {scale} must be positive"
            )));
        }
        for t in tables.iter_mut() {
            if let Some(i) = t.column_index(label) {
                for v in t.columns[i].iter_mut() {
                    *v /= scale;
                }
            } else {
                return Err(MsfeError::NotFound {
                    path: t.path.clone(),
                    what: "EMG channel",
                    name: label.clone(),
                    context: String::new(),
                });
            }
        }
    }
    Ok(())
}

/// The table resampled (linearly) onto `times`.
pub fn resample(t: &Table, times: &[f64]) -> Table {
    let mut out = Table::new(&t.name, t.labels.clone());
    out.path = t.path.clone();
    out.time = times.to_vec();
    out.columns = t
        .columns
        .iter()
        .map(|c| {
            times
                .iter()
                .map(|&x| interp_linear(&t.time, c, x))
                .collect()
        })
        .collect();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// |H(e^{jω})| of a section at frequency f.
    fn gain(s: &Biquad, f: f64, fs: f64) -> f64 {
        let w = std::f64::consts::TAU * f / fs;
        let poly = |c: &[f64; 3]| {
            let re = c[0] + c[1] * w.cos() + c[2] * (2.0 * w).cos();
            let im = -c[1] * w.sin() - c[2] * (2.0 * w).sin();
            re.hypot(im)
        };
        poly(&s.b) / poly(&s.a)
    }

    #[test]
    fn sections_have_the_butterworth_gains() {
        let fs = 1000.0;
        let lp = butterworth2(50.0, fs, false);
        let hp = butterworth2(50.0, fs, true);
        // Unit gain at DC (low-pass) and none (high-pass); 1/√2 at the corner; round-off only.
        assert!((gain(&lp, 0.0, fs) - 1.0).abs() < 1e-12);
        assert!(gain(&hp, 0.0, fs).abs() < 1e-12);
        assert!((gain(&hp, 500.0, fs) - 1.0).abs() < 1e-12);
        assert!((gain(&lp, 50.0, fs) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9);
        assert!((gain(&hp, 50.0, fs) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9);
    }

    #[test]
    fn envelope_of_a_modulated_carrier() {
        // Raw = (1 + 0.5 sin 2π·1 t) sin 2π·100 t on a DC offset: the envelope is the mean of
        // the rectified carrier, (2/π)(1 + 0.5 sin 2π t), once the offset is removed.
        let fs = 2000.0;
        let n = 8000;
        let raw: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                0.3 + (1.0 + 0.5 * (std::f64::consts::TAU * t).sin())
                    * (std::f64::consts::TAU * 100.0 * t).sin()
            })
            .collect();
        let e = envelope(&raw, fs, &EmgProcessing::default());
        for i in (2000..6000).step_by(250) {
            let t = i as f64 / fs;
            let expect =
                2.0 / std::f64::consts::PI * (1.0 + 0.5 * (std::f64::consts::TAU * t).sin());
            // The 6 Hz envelope filter passes the 1 Hz modulation with a gain error below
            // 1e-4 and leaves a 200 Hz ripple of a few per cent after rectification.
            assert!(
                (e[i] - expect).abs() < 0.03 * expect,
                "{t}: {} vs {expect}",
                e[i]
            );
        }
    }

    #[test]
    fn normalisation_to_peak_and_to_mvc() {
        let mut a = Table::new("a", vec!["x".into()]);
        a.push_row(0.0, &[1.0]);
        a.push_row(1.0, &[2.0]);
        let mut b = a.clone();
        b.columns[0][1] = 4.0;
        let mut ts = vec![a.clone(), b];
        normalise(&mut ts, None).unwrap();
        assert!(
            (ts[1].columns[0][1] - 1.0).abs() < 1e-15 && (ts[0].columns[0][1] - 0.5).abs() < 1e-15
        );
        let mut ts = vec![a];
        normalise(&mut ts, Some(&[("x".into(), 4.0)])).unwrap();
        assert!((ts[0].columns[0][1] - 0.5).abs() < 1e-15);
        assert!(normalise(&mut ts, Some(&[("y".into(), 4.0)])).is_err());
        let r = resample(&ts[0], &[0.5]);
        assert!((r.columns[0][0] - 0.375).abs() < 1e-15);
    }
}
