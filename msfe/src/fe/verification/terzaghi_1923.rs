//! Terzaghi's one-dimensional consolidation: a saturated layer 0 < z < h on an impermeable
//! base, drained at z = h, under a compressive total stress σ₀ applied at t = 0 (or ramped
//! linearly over t_r, by Duhamel's integral). The excess pore pressure obeys
//!
//! ```text
//! ∂p/∂t = c_v ∂²p/∂z²,   c_v = H_A k,   p(h, t) = 0,   ∂p/∂z(0, t) = 0,   p(z, 0⁺) = σ₀,
//! ```
//!
//! (incompressible constituents: Skempton's B = 1; in soil mechanics' terms c_v = k_h M/γ_w
//! with k = k_h/γ_w), whence with M = (2n + 1)π/2, τ = c_v t/h², τ_m = min(τ, τ_r):
//!
//! ```text
//! step:  p(z, t) = σ₀ Σₙ₌₀^∞ (−1)ⁿ (2/M) cos(M z/h) exp(−M²τ)
//! ramp:  p(z, t) = (σ₀/τ_r) Σₙ (−1)ⁿ (2/M³) cos(M z/h) [exp(−M²(τ − τ_m)) − exp(−M²τ)]
//! ```
//!
//! ((−1)ⁿ cos(M z/h) = sin(M z′/h) with z′ = h − z from the drained face, Terzaghi's form),
//! summed until the terms' envelope falls below 1e-16 σ₀ (the step series at τ → 0 needs
//! M ≈ √(37/τ)).
//!
//! Terzaghi K. Die Berechnung der Durchlässigkeitsziffer des Tones aus dem Verlauf der
//! hydrodynamischen Spannungserscheinungen. *Sitzungsber Akad Wiss Wien, Math-Naturwiss Kl,
//! Abt IIa* 132:125–138, 1923; Terzaghi K. *Theoretical Soil Mechanics*, Wiley 1943 (the series
//! solution).

use serde::{Deserialize, Serialize};

/// A consolidating layer.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConsolidatingLayer {
    /// Constrained (aggregate) modulus H_A [MPa].
    pub aggregate_modulus: f64,
    /// Permeability k [mm⁴/(N·s)].
    pub permeability: f64,
    /// Thickness h [mm], drained at z = h.
    pub thickness: f64,
}

impl ConsolidatingLayer {
    /// The excess pore pressure [MPa] at height `z` (0 at the base) and time `t` under a
    /// compressive stress `stress` [MPa] ramped over `t_ramp` (a step for 0).
    pub fn pressure(&self, z: f64, t: f64, stress: f64, t_ramp: f64) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        let cv = self.aggregate_modulus * self.permeability;
        let h = self.thickness;
        let tau = cv * t / (h * h);
        let step = t_ramp <= 0.0;
        let tau_r = cv * t_ramp / (h * h);
        let tau_m = tau.min(tau_r);
        let mut s = 0.0;
        for n in 0..10_000_000u64 {
            let m = (2 * n + 1) as f64 * std::f64::consts::FRAC_PI_2;
            let m2 = m * m;
            let (term, envelope) = if step {
                let e = 2.0 / m * (-m2 * tau).exp();
                (e * (m * z / h).cos(), e)
            } else {
                let e = 2.0 / (m * m2) * ((-m2 * (tau - tau_m)).exp() - (-m2 * tau).exp());
                (e * (m * z / h).cos(), e / tau_r)
            };
            s += if n % 2 == 0 { term } else { -term };
            if envelope.abs() < 1e-16 {
                break;
            }
        }
        if step {
            stress * s
        } else {
            stress * s / tau_r
        }
    }

    /// The degree of consolidation U = 1 − (mean excess pressure)/σ₀ after a step,
    /// 1 − Σ (2/M²) exp(−M²τ).
    pub fn degree_of_consolidation(&self, t: f64) -> f64 {
        let tau = self.aggregate_modulus * self.permeability * t.max(0.0) / self.thickness.powi(2);
        let mut s = 0.0;
        for n in 0..10_000_000u64 {
            let m = (2 * n + 1) as f64 * std::f64::consts::FRAC_PI_2;
            let e = 2.0 / (m * m) * (-m * m * tau).exp();
            s += e;
            if e < 1e-16 {
                break;
            }
        }
        1.0 - s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_and_classical_values() {
        let l = ConsolidatingLayer {
            aggregate_modulus: 2.0,
            permeability: 1e-3,
            thickness: 2.0,
        };
        let t_of = |tv: f64| tv * 4.0 / (2.0 * 1e-3);
        // Just after loading the fluid carries the load: p(0) = σ₀ up to e^(−1/(4T)) and the
        // round-off of the ~1000 terms summed.
        assert!((l.pressure(0.0, t_of(1e-6), 0.1, 0.0) - 0.1).abs() < 1e-12);
        // Drained top.
        assert!(l.pressure(2.0, t_of(0.1), 0.1, 0.0).abs() < 1e-12);
        // Terzaghi's tabulated degrees of consolidation: U = 50 % at T_v = 0.197, 90 % at
        // 0.848 (to the table's three digits).
        assert!((l.degree_of_consolidation(t_of(0.197)) - 0.5).abs() < 1e-3);
        assert!((l.degree_of_consolidation(t_of(0.848)) - 0.9).abs() < 1e-3);
        // Base pressure for T_v ≥ 0.2: the first term 4/π e^{−π²T/4} dominates (next
        // term's relative size e^{−2π²T} < 2 %).
        let tv = 0.5;
        let p0 =
            0.1 * 4.0 / std::f64::consts::PI * (-std::f64::consts::PI.powi(2) * tv / 4.0).exp();
        assert!((l.pressure(0.0, t_of(tv), 0.1, 0.0) - p0).abs() < 2e-4 * 0.1);
        // A ramp's response after the ramp tends to the step's.
        let a = l.pressure(0.5, t_of(0.6), 0.1, 1e-3);
        let b = l.pressure(0.5, t_of(0.6), 0.1, 0.0);
        assert!((a - b).abs() < 1e-6);
    }
}
