//! Mow et al.'s linear biphasic confined compression: a layer 0 < z < h on an impermeable
//! base, confined laterally, loaded through a free-draining porous platen at z = h. The
//! axial solid displacement obeys the diffusion equation
//!
//! ```text
//! ∂u/∂t = H_A k ∂²u/∂z²,   τ = H_A k t / h²,   H_A = λ + 2μ (aggregate modulus),
//! ```
//!
//! and the total axial stress, uniform through the depth, is H_A ∂u/∂z at the top.
//!
//! Stress relaxation under a ramp to compressive strain ε₀ at t₀ (τ₀ = H_A k t₀/h²;
//! Duhamel's integral of the step response σ = −H_A ε₀ [1 + 2 Σₙ exp(−n²π²τ)]), compression
//! negative, with S(τ) = Σₙ₌₁^∞ exp(−n²π²τ)/(n²π²) and Σₙ 1/(n²π²) = 1/6:
//!
//! ```text
//! τ ≤ τ₀:  σ = −H_A ε₀ [τ + 2 (1/6 − S(τ))] / τ₀
//! τ > τ₀:  σ = −H_A ε₀ [1 + 2 (S(τ − τ₀) − S(τ)) / τ₀]
//! ```
//!
//! Creep under a compressive stress σ₀ ramped over t_r (step for t_r = 0) with
//! M = (2n + 1)π/2, τ_m = min(τ, τ_r), the top displacement (downwards negative):
//!
//! ```text
//! step:  u(h, t) = −(σ₀ h/H_A) [1 − Σₙ₌₀^∞ (2/M²) exp(−M²τ)]
//! ramp:  u(h, t) = −(σ₀ h/H_A) [τ_m − Σₙ (2/M⁴)(exp(−M²(τ − τ_m)) − exp(−M²τ))] / τ_r
//! ```
//!
//! The series are summed until their terms fall below 1e-17 of the sum; S at τ < 1/40 is
//! its Poisson-summed form 1/6 − √(τ/π) + τ/2 (remainder below e^(−1/τ)).
//!
//! Mow VC, Kuei SC, Lai WM, Armstrong CG. Biphasic creep and stress relaxation of articular
//! cartilage in compression: theory and experiments. *J Biomech Eng* 102:73–84, 1980.

use serde::{Deserialize, Serialize};

/// A confined layer.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConfinedLayer {
    /// Aggregate modulus H_A [MPa].
    pub aggregate_modulus: f64,
    /// Permeability k [mm⁴/(N·s)].
    pub permeability: f64,
    /// Thickness h [mm].
    pub thickness: f64,
}

/// Σₙ₌₁^∞ exp(−n²π²τ)/(n²π²), τ ≥ 0. Below τ = 1/40 its Poisson-summed form
/// 1/6 − √(τ/π) + τ/2 (the remainder is below e^(−1/τ) < 1e-17) replaces the slowly
/// converging series.
fn s_relax(tau: f64) -> f64 {
    if tau < 0.025 {
        return 1.0 / 6.0 - (tau / std::f64::consts::PI).sqrt() + 0.5 * tau;
    }
    let pi2 = std::f64::consts::PI.powi(2);
    let mut s = 0.0;
    for n in 1..2_000_000u64 {
        let a = (n * n) as f64 * pi2;
        let term = (-a * tau).exp() / a;
        s += term;
        if term < 1e-17 * s || (a * tau > 40.0) {
            break;
        }
    }
    s
}

impl ConfinedLayer {
    fn tau(&self, t: f64) -> f64 {
        self.aggregate_modulus * self.permeability * t / self.thickness.powi(2)
    }

    /// The gel time h²/(H_A k) [s].
    pub fn gel_time(&self) -> f64 {
        self.thickness.powi(2) / (self.aggregate_modulus * self.permeability)
    }

    /// Total axial stress [MPa] at time `t` under a ramp to compressive strain `strain` at
    /// `t_ramp` > 0 (compression negative).
    pub fn relaxation_stress(&self, t: f64, strain: f64, t_ramp: f64) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        let (tau, tau0) = (self.tau(t), self.tau(t_ramp));
        let f = if tau <= tau0 {
            (tau + 2.0 * (1.0 / 6.0 - s_relax(tau))) / tau0
        } else {
            1.0 + 2.0 * (s_relax(tau - tau0) - s_relax(tau)) / tau0
        };
        -self.aggregate_modulus * strain * f
    }

    /// Top displacement [mm] at time `t` under a compressive stress `stress` [MPa] > 0 ramped
    /// over `t_ramp` (a step for 0).
    pub fn creep_displacement(&self, t: f64, stress: f64, t_ramp: f64) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        let tau = self.tau(t);
        let scale = -stress * self.thickness / self.aggregate_modulus;
        let mut s = 0.0;
        if t_ramp <= 0.0 {
            for n in 0..2_000_000u64 {
                let m = (2 * n + 1) as f64 * std::f64::consts::FRAC_PI_2;
                let term = 2.0 / (m * m) * (-m * m * tau).exp();
                s += term;
                if term < 1e-17 || m * m * tau > 40.0 {
                    break;
                }
            }
            return scale * (1.0 - s);
        }
        let tau_r = self.tau(t_ramp);
        let tau_m = tau.min(tau_r);
        for n in 0..2_000_000u64 {
            let m = (2 * n + 1) as f64 * std::f64::consts::FRAC_PI_2;
            let m2 = m * m;
            let term = 2.0 / (m2 * m2) * ((-m2 * (tau - tau_m)).exp() - (-m2 * tau).exp());
            s += term;
            if term.abs() < 1e-17 * s.abs().max(1e-300) || m2 * (tau - tau_m) > 40.0 {
                break;
            }
        }
        scale * (tau_m - s) / tau_r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layer() -> ConfinedLayer {
        ConfinedLayer {
            aggregate_modulus: 1.0,
            permeability: 1e-3,
            thickness: 1.0,
        }
    }

    #[test]
    fn relaxation_limits_and_continuity() {
        let l = layer();
        // Equilibrium: H_A ε₀ once the transients (e^{−π²τ}, τ = 10) are gone.
        assert!((l.relaxation_stress(1e4, 0.1, 100.0) + 0.1).abs() < 1e-15);
        // Continuous at the end of the ramp, where the stress relaxes as √(t − t₀): over
        // 1e-12 s it moves by 2 H_A ε₀ √(Δτ/π)/τ₀ ≈ 3.6e-8 MPa.
        let a = l.relaxation_stress(100.0 - 1e-12, 0.1, 100.0);
        let b = l.relaxation_stress(100.0 + 1e-12, 0.1, 100.0);
        assert!((a - b).abs() < 1e-7);
        // Both forms of S agree where they meet (τ = 1/40): remainder e^(−40).
        assert!((s_relax(0.025 - 1e-15) - s_relax(0.025)).abs() < 1e-14);
        // Early in the ramp the layer is stiffer than its equilibrium (the fluid carries
        // load): σ(t) ≤ H_A ε(t).
        let t = 10.0;
        assert!(-l.relaxation_stress(t, 0.1, 100.0) > 0.1 * t / 100.0);
        // The same series evaluated independently (febio-peer/RESULTS.md, linear theory:
        // 0.3568161 N at 100 s and 0.1000176 N at 1000 s on 1 mm², printed to 7 digits). Its
        // ramp sum stops at N = 20000 terms, short by the tail Σₙ>N 1/(n²π²) ≈ 1/(π²N):
        // 2 H_A ε₀ /(π² N τ₀) = 1.013e-5 MPa at the peak.
        let tail = 2.0 * 0.1 / (std::f64::consts::PI.powi(2) * 20000.0 * 0.1);
        assert!((-l.relaxation_stress(100.0, 0.1, 100.0) - (0.3568161 + tail)).abs() < 1e-7);
        assert!((-l.relaxation_stress(1000.0, 0.1, 100.0) - 0.1000176).abs() < 1e-7);
    }

    #[test]
    fn creep_limits_and_ramp_converges_to_step() {
        let l = layer();
        assert!((l.creep_displacement(0.0, 0.01, 0.0)).abs() < 1e-15);
        assert!((l.creep_displacement(1e5, 0.01, 0.0) + 0.01).abs() < 1e-15);
        // Early creep: u ≈ −(σ₀ h/H_A) 2 √(τ/π) (the semi-infinite layer).
        let tau = 1e-4 * 1e-3;
        let u = l.creep_displacement(1e-4, 0.01, 0.0);
        assert!((u + 0.01 * 2.0 * (tau / std::f64::consts::PI).sqrt()).abs() < 1e-6 * u.abs());
        // A very short ramp is the step, late on.
        let a = l.creep_displacement(300.0, 0.01, 1e-6);
        let b = l.creep_displacement(300.0, 0.01, 0.0);
        assert!((a - b).abs() < 1e-9);
        // Both forms of S agree where they meet (τ = 1/40): remainder e^(−40).
        assert!((s_relax(0.025 - 1e-15) - s_relax(0.025)).abs() < 1e-14);
        // After the ramp, the ramp response lags the step.
        assert!(
            l.creep_displacement(50.0, 0.01, 10.0).abs()
                < l.creep_displacement(50.0, 0.01, 0.0).abs()
        );
    }
}
