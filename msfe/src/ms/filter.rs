//! The signal processing OpenSim applies to coordinates before differentiating them:
//! odd-reflection padding and a zero-lag third-order Butterworth low-pass filter
//! (`Storage::pad` + `Storage::lowpassIIR`, i.e. `Signal::Pad` and `Signal::LowpassIIR`).
//!
//! The filter is the bilinear-transform third-order Butterworth with prewarped
//! ω_a = tan(π f_c T):
//!
//! ```text
//! a = ω_a³/D · [1, 3, 3, 1]
//! b = [1, (3ω_a³ + 2ω_a² − 2ω_a − 3)/D, (3ω_a³ − 2ω_a² − 2ω_a + 3)/D, (ω_a − 1)(ω_a² − ω_a + 1)/D]
//! D = (ω_a + 1)(ω_a² + ω_a + 1)
//! ```
//!
//! run forward, then backward (zero phase, sixth order overall), with the first four samples
//! of each pass copied from its input, as OpenSim does. A cut-off at or above half the
//! sampling rate is lowered to 0.49 f_s, as OpenSim does.

/// Pads `s` with `pad` points at each end by odd reflection about the end values, which
/// keeps value and slope continuous. A pad longer than the signal is applied repeatedly.
pub fn pad_odd(s: &[f64], pad: usize) -> Vec<f64> {
    if pad == 0 || s.is_empty() {
        return s.to_vec();
    }
    let n = s.len();
    if pad >= n {
        let mut cur = s.to_vec();
        let target = n + 2 * pad;
        while cur.len() < target {
            let p = ((target - cur.len()) / 2).clamp(1, cur.len() - 1);
            cur = pad_odd(&cur, p);
        }
        return cur;
    }
    let mut out = Vec::with_capacity(n + 2 * pad);
    for i in 0..pad {
        out.push(2.0 * s[0] - s[pad - i]);
    }
    out.extend_from_slice(s);
    for i in 0..pad {
        out.push(2.0 * s[n - 1] - s[n - 2 - i]);
    }
    out
}

/// Pads a time vector the same way (uniform extension for uniform samples).
pub fn pad_time(t: &[f64], pad: usize) -> Vec<f64> {
    pad_odd(t, pad)
}

/// Zero-lag Butterworth low-pass of a uniformly sampled signal, sample interval `dt` [s],
/// cut-off `fc` [Hz].
pub fn lowpass_iir(dt: f64, fc: f64, sig: &[f64]) -> Vec<f64> {
    let n = sig.len();
    if n < 4 || dt <= 0.0 {
        return sig.to_vec();
    }
    let fs = 1.0 / dt;
    let fc = if fc >= 0.5 * fs { 0.49 * fs } else { fc };
    let wa = (std::f64::consts::PI * fc * dt).tan();
    let (wa2, wa3) = (wa * wa, wa * wa * wa);
    let d = (wa + 1.0) * (wa2 + wa + 1.0);
    let a = [wa3 / d, 3.0 * wa3 / d, 3.0 * wa3 / d, wa3 / d];
    let b = [
        1.0,
        (3.0 * wa3 + 2.0 * wa2 - 2.0 * wa - 3.0) / d,
        (3.0 * wa3 - 2.0 * wa2 - 2.0 * wa + 3.0) / d,
        (wa - 1.0) * (wa2 - wa + 1.0) / d,
    ];
    let pass = |x: &[f64]| -> Vec<f64> {
        let mut y = vec![0.0; n];
        y[..4].copy_from_slice(&x[..4]);
        for i in 3..n {
            y[i] = a[0] * x[i] + a[1] * x[i - 1] + a[2] * x[i - 2] + a[3] * x[i - 3]
                - b[1] * y[i - 1]
                - b[2] * y[i - 2]
                - b[3] * y[i - 3];
        }
        y
    };
    let mut f = pass(sig);
    f.reverse();
    let mut g = pass(&f);
    g.reverse();
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padding_keeps_value_and_slope() {
        let s: Vec<f64> = (0..10).map(|i| 2.0 + 0.5 * i as f64).collect();
        let p = pad_odd(&s, 4);
        assert_eq!(p.len(), 18);
        // A straight line stays a straight line under odd reflection.
        for w in p.windows(2) {
            assert!((w[1] - w[0] - 0.5).abs() < 1e-12);
        }
        assert_eq!(pad_odd(&s, 25).len(), 60);
    }

    #[test]
    fn passes_dc_and_slow_signals_and_stops_fast_ones() {
        let dt = 0.001;
        let n = 4000;
        let dc = vec![3.0; n];
        let f = lowpass_iir(dt, 6.0, &dc);
        assert!(f.iter().all(|v| (v - 3.0).abs() < 1e-9));
        let fast: Vec<f64> = (0..n)
            .map(|i| (std::f64::consts::TAU * 100.0 * i as f64 * dt).sin())
            .collect();
        let g = lowpass_iir(dt, 6.0, &fast);
        // |H|² of the zero-phase pass at 100 Hz with fc 6 Hz: (6/100)^6 ≈ 5e-8.
        let peak = g[1000..3000].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(peak < 1e-4, "{peak}");
        let slow: Vec<f64> = (0..n)
            .map(|i| (std::f64::consts::TAU * 0.5 * i as f64 * dt).sin())
            .collect();
        let h = lowpass_iir(dt, 6.0, &slow);
        // Gain at 0.5 Hz: 1/(1 + (0.5/6)^6) ≈ 1 − 3e-7, zero phase.
        for i in 1000..3000 {
            assert!((h[i] - slow[i]).abs() < 1e-4);
        }
    }
}
