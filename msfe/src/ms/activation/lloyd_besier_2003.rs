//! Activation dynamics of Lloyd & Besier (2003), as CEINMS computes them.
//!
//! Neural activation u from excitation e (sampled at a fixed interval), a second-order
//! recursive filter with an electromechanical delay of d samples:
//!
//! ```text
//! u(t) = α e(t − d) − β₁ u(t − 1) − β₂ u(t − 2),
//! β₁ = C₁ + C₂,  β₂ = C₁ C₂,  α = 1 + β₁ + β₂          (unit gain at DC)
//! ```
//!
//! then the non-linear muscle activation with shape factor A:
//!
//! ```text
//! a = (e^{A u} − 1) / (e^{A} − 1)        (a = u in the limit A → 0)
//! ```
//!
//! Symbols: C₁, C₂ ∈ (−1, 1) are the poles of the filter (stable when both lie inside the
//! unit circle), A ∈ (−3, 0.12] as CEINMS bounds it, d the delay [s].
//!
//! # Departures from the publication
//! The delay is rounded to whole samples, as CEINMS does; CEINMS's defaults are kept
//! (C₁ = C₂ = −0.5, A = −1, d = 0.01 s).
//!
//! Lloyd DG, Besier TF. An EMG-driven musculoskeletal model to estimate muscle forces and
//! knee joint moments in vivo. *J Biomech* 36(6):765–776, 2003.

use serde::{Deserialize, Serialize};

use crate::{MsfeError, Result};

/// Parameters of the activation dynamics.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ActivationParams {
    /// First filter pole [-]. Default −0.5. Bounds (−1, 1).
    pub c1: f64,
    /// Second filter pole [-]. Default −0.5. Bounds (−1, 1).
    pub c2: f64,
    /// Shape factor [-]. Default −1. Bounds [−3, 0.12].
    pub shape_factor: f64,
    /// Electromechanical delay [s]. Default 0.01. Bounds [0, 0.2].
    pub delay_s: f64,
}

impl Default for ActivationParams {
    fn default() -> Self {
        ActivationParams {
            c1: -0.5,
            c2: -0.5,
            shape_factor: -1.0,
            delay_s: 0.01,
        }
    }
}

impl ActivationParams {
    /// Checks the bounds; the error names the component and the parameter.
    pub fn validate(&self, component: &str) -> Result<()> {
        let bad =
            |parameter: &'static str, value: f64, expected: &str| MsfeError::InvalidParameter {
                component: component.to_string(),
                parameter,
                value,
                expected: expected.to_string(),
            };
        if self.c1.is_nan() || self.c1.abs() >= 1.0 {
            return Err(bad("c1", self.c1, "in (-1, 1), a stable filter pole"));
        }
        if self.c2.is_nan() || self.c2.abs() >= 1.0 {
            return Err(bad("c2", self.c2, "in (-1, 1), a stable filter pole"));
        }
        if !(-3.0..=0.12).contains(&self.shape_factor) {
            return Err(bad("shape_factor", self.shape_factor, "in [-3, 0.12]"));
        }
        if !(0.0..=0.2).contains(&self.delay_s) {
            return Err(bad("delay_s", self.delay_s, "in [0, 0.2] s"));
        }
        Ok(())
    }
}

/// The law.
pub struct LloydBesier2003;

impl LloydBesier2003 {
    /// Filter coefficients (α, β₁, β₂).
    pub fn coefficients(p: &ActivationParams) -> (f64, f64, f64) {
        let b1 = p.c1 + p.c2;
        let b2 = p.c1 * p.c2;
        (1.0 + b1 + b2, b1, b2)
    }

    /// Non-linear activation of a neural activation u.
    pub fn nonlinear(u: f64, shape: f64) -> f64 {
        if shape.abs() < 1e-9 {
            u
        } else {
            ((shape * u).exp() - 1.0) / (shape.exp() - 1.0)
        }
    }

    /// Activations for excitations `e` sampled every `dt` seconds, written into `out`.
    /// The filter starts at rest on the first sample (u = e₀ before the start).
    pub fn activations(p: &ActivationParams, e: &[f64], dt: f64, out: &mut Vec<f64>) {
        out.clear();
        if e.is_empty() {
            return;
        }
        let (alpha, b1, b2) = Self::coefficients(p);
        let d = (p.delay_s / dt).round() as usize;
        let (mut u1, mut u2) = (e[0], e[0]);
        for t in 0..e.len() {
            let ed = e[t.saturating_sub(d)];
            let u = alpha * ed - b1 * u1 - b2 * u2;
            u2 = u1;
            u1 = u;
            out.push(Self::nonlinear(u.clamp(0.0, 1.0), p.shape_factor));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_gain_at_dc() {
        // A constant excitation passes unchanged through the linear filter (α − β₁... = 1).
        let p = ActivationParams {
            c1: 0.3,
            c2: -0.6,
            shape_factor: -1e-12,
            delay_s: 0.0,
        };
        let mut a = Vec::new();
        LloydBesier2003::activations(&p, &[0.4; 200], 0.01, &mut a);
        assert!(a.iter().all(|v| (v - 0.4).abs() < 1e-12));
    }

    #[test]
    fn step_response_is_the_two_pole_closed_form() {
        // The recursion's poles are −C₁ and −C₂; a unit step from rest at n = 1 gives
        // u(n) = 1 + k₁ p₁ⁿ + k₂ p₂ⁿ with u(−1) = u(0) = 0 fixing k₁ and k₂.
        let p = ActivationParams {
            c1: -0.6,
            c2: -0.3,
            shape_factor: 0.0,
            delay_s: 0.0,
        };
        let (p1, p2) = (-p.c1, -p.c2);
        // 1 + k₁ + k₂ = 0 and 1 + k₁/p₁ + k₂/p₂ = 0.
        let k1 = (1.0 / p2 - 1.0) / (1.0 / p1 - 1.0 / p2);
        let k2 = -1.0 - k1;
        let mut e = vec![0.0];
        e.extend(std::iter::repeat_n(1.0, 60));
        let mut a = Vec::new();
        LloydBesier2003::activations(&p, &e, 0.01, &mut a);
        for (n, an) in a.iter().enumerate() {
            let expect = 1.0 + k1 * p1.powi(n as i32) + k2 * p2.powi(n as i32);
            // The recursion against its closed form: round-off only.
            assert!((an - expect).abs() < 1e-12, "{n}: {an} vs {expect}");
        }
    }

    #[test]
    fn delay_shifts_by_whole_samples() {
        let p = ActivationParams {
            c1: 0.0,
            c2: 0.0,
            shape_factor: 0.0,
            delay_s: 0.03,
        };
        let e: Vec<f64> = (0..10).map(|i| if i >= 2 { 1.0 } else { 0.0 }).collect();
        let mut a = Vec::new();
        LloydBesier2003::activations(&p, &e, 0.01, &mut a);
        // Poles at 0: u(n) = e(n − 3).
        assert!(a[4].abs() < 1e-15 && (a[5] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn nonlinear_activation_keeps_its_ends() {
        for &s in &[-3.0, -1.0, 0.1] {
            assert!(LloydBesier2003::nonlinear(0.0, s).abs() < 1e-15);
            assert!((LloydBesier2003::nonlinear(1.0, s) - 1.0).abs() < 1e-12);
        }
        // A < 0 lifts small excitations.
        assert!(LloydBesier2003::nonlinear(0.2, -2.0) > 0.2);
    }

    #[test]
    fn unstable_poles_are_refused() {
        let p = ActivationParams {
            c1: 1.2,
            ..Default::default()
        };
        let e = p.validate("m").unwrap_err().to_string();
        assert!(e.contains("c1") && e.contains("stable"), "{e}");
        assert!(ActivationParams {
            c2: -1.0,
            ..Default::default()
        }
        .validate("m")
        .is_err());
        assert!(ActivationParams {
            shape_factor: -4.0,
            ..Default::default()
        }
        .validate("m")
        .is_err());
        assert!(ActivationParams {
            delay_s: 0.5,
            ..Default::default()
        }
        .validate("m")
        .is_err());
        assert!(ActivationParams::default().validate("m").is_ok());
    }
}
