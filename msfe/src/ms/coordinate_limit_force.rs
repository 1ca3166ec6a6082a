//! OpenSim `CoordinateLimitForce`: a passive generalized force that resists a coordinate
//! leaving its range, with a smooth onset of stiffness and damping.
//!
//! With w = π/180 for rotational coordinates (1 otherwise), limits q_up = w·upper_limit,
//! q_lo = w·lower_limit, stiffnesses K_up = upper_stiffness/w, K_lo = lower_stiffness/w,
//! damping c = damping/w and transition δ = w·transition:
//!
//! ```text
//! k_up(q) = K_up · S((q − q_up)/δ)          k_lo(q) = K_lo · S((q_lo − q)/δ)
//! S(x)    = 0 (x ≤ 0), x³(10 − 15x + 6x²) (0 < x < 1), 1 (x ≥ 1)
//! τ       = −k_up (q − q_up) + k_lo (q_lo − q) − c (k_up/K_up + k_lo/K_lo) q̇
//! ```
//!
//! The potential energy reported beside the force is OpenSim's: with K and Δ the active
//! stiffness and penetration, E = K(−δ²/7 + Δ²/2) for Δ ≥ δ and K x³(2 − 2.5x + 6x²/7) Δ²
//! with x = Δ/δ below it.
//!
//! # Departures from OpenSim
//! The dissipated-energy state is not kept (only quasi-static analyses use this model here).

use serde::{Deserialize, Serialize};

use crate::{MsfeError, Result};

/// Parameters, in the file's units (degrees for rotational coordinates).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct CoordinateLimitParams {
    /// Stiffness beyond the upper limit [N·m/deg or N/m]. Default 1. Bounds [0, ∞).
    pub upper_stiffness: f64,
    /// Upper limit [deg or m]. Default 0.
    pub upper_limit: f64,
    /// Stiffness beyond the lower limit [N·m/deg or N/m]. Default 1. Bounds [0, ∞).
    pub lower_stiffness: f64,
    /// Lower limit [deg or m]. Default 0. Must not exceed `upper_limit`.
    pub lower_limit: f64,
    /// Damping beyond the limits [N·m·s/deg or N·s/m]. Default 0.001. Bounds [0, ∞).
    pub damping: f64,
    /// Width of the stiffness onset [deg or m]. Default 0.1. Bounds (0, ∞).
    pub transition: f64,
    /// Whether the coordinate is rotational (set by the reader from the coordinate).
    pub rotational: bool,
}

impl Default for CoordinateLimitParams {
    fn default() -> Self {
        CoordinateLimitParams {
            upper_stiffness: 1.0,
            upper_limit: 0.0,
            lower_stiffness: 1.0,
            lower_limit: 0.0,
            damping: 0.001,
            transition: 0.1,
            rotational: true,
        }
    }
}

/// The law, prepared in SI units.
#[derive(Clone, Debug)]
pub struct CoordinateLimitForce {
    q_up: f64,
    q_lo: f64,
    k_up: f64,
    k_lo: f64,
    damping: f64,
    transition: f64,
}

fn step(x: f64) -> f64 {
    if x <= 0.0 {
        0.0
    } else if x >= 1.0 {
        1.0
    } else {
        x * x * x * (10.0 + x * (6.0 * x - 15.0))
    }
}

impl CoordinateLimitForce {
    pub fn new(name: &str, p: &CoordinateLimitParams) -> Result<Self> {
        let bad = |parameter: &'static str, value: f64, expected: &str| {
            Err(MsfeError::InvalidParameter {
                component: name.to_string(),
                parameter,
                value,
                expected: expected.to_string(),
            })
        };
        if p.upper_stiffness.is_nan() || p.upper_stiffness < 0.0 {
            return bad("upper_stiffness", p.upper_stiffness, ">= 0");
        }
        if p.lower_stiffness.is_nan() || p.lower_stiffness < 0.0 {
            return bad("lower_stiffness", p.lower_stiffness, ">= 0");
        }
        if p.damping.is_nan() || p.damping < 0.0 {
            return bad("damping", p.damping, ">= 0");
        }
        if p.transition.is_nan() || p.transition <= 0.0 {
            return bad("transition", p.transition, "> 0");
        }
        if p.lower_limit.is_nan() || p.upper_limit.is_nan() || p.lower_limit > p.upper_limit {
            return bad("lower_limit", p.lower_limit, "<= upper_limit");
        }
        let w = if p.rotational {
            std::f64::consts::PI / 180.0
        } else {
            1.0
        };
        Ok(CoordinateLimitForce {
            q_up: w * p.upper_limit,
            q_lo: w * p.lower_limit,
            k_up: p.upper_stiffness / w,
            k_lo: p.lower_stiffness / w,
            damping: p.damping / w,
            transition: w * p.transition,
        })
    }

    /// Generalized force [N·m or N] at q [rad or m] and q̇.
    pub fn force(&self, q: f64, qdot: f64) -> f64 {
        let ku = self.k_up * step((q - self.q_up) / self.transition);
        let kl = self.k_lo * step((self.q_lo - q) / self.transition);
        let ratio = |k: f64, kmax: f64| if kmax > 0.0 { k / kmax } else { 0.0 };
        -ku * (q - self.q_up) + kl * (self.q_lo - q)
            - self.damping * (ratio(ku, self.k_up) + ratio(kl, self.k_lo)) * qdot
    }

    /// Potential energy [J], as OpenSim reports it.
    pub fn potential_energy(&self, q: f64) -> f64 {
        let (k, delta) = if q > self.q_up {
            (self.k_up, q - self.q_up)
        } else if q < self.q_lo {
            (self.k_lo, self.q_lo - q)
        } else {
            return 0.0;
        };
        let t = self.transition;
        if delta >= t {
            k * (-2.0 / 14.0 * t * t + 0.5 * delta * delta)
        } else {
            let x = delta / t;
            k * x * x * x * (2.0 - 2.5 * x + 6.0 / 7.0 * x * x) * delta * delta
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ankle_spring() -> CoordinateLimitForce {
        // The ankle spring of OpenSim's static-optimisation test model.
        CoordinateLimitForce::new(
            "spring",
            &CoordinateLimitParams {
                upper_stiffness: 30.0,
                upper_limit: 5.0,
                lower_stiffness: 1.0,
                lower_limit: -90.0,
                damping: 0.01,
                transition: 2.0,
                rotational: true,
            },
        )
        .unwrap()
    }

    #[test]
    fn zero_inside_the_range_linear_beyond_the_transition() {
        let f = ankle_spring();
        let deg = std::f64::consts::PI / 180.0;
        assert!(f.force(0.0, 1.0).abs() < 1e-15);
        // 10° past the upper limit, beyond the transition: -30 N·m/deg · 10°.
        assert!((f.force(15.0 * deg, 0.0) + 300.0).abs() < 1e-9);
        // Damping at full stiffness: -0.01 N·m·s/deg · (1 rad/s in deg/s).
        let d = f.force(15.0 * deg, 1.0) - f.force(15.0 * deg, 0.0);
        assert!((d + 0.01 / deg).abs() < 1e-9);
    }

    #[test]
    fn force_is_minus_the_energy_gradient_beyond_the_transition() {
        let f = ankle_spring();
        let deg = std::f64::consts::PI / 180.0;
        let h = 1e-6;
        for &q in &[8.0 * deg, 20.0 * deg, -95.0 * deg] {
            let fd = -(f.potential_energy(q + h) - f.potential_energy(q - h)) / (2.0 * h);
            // Central difference of a quadratic: round-off only (energies of order 1 J).
            assert!(
                (fd - f.force(q, 0.0)).abs() < 1e-5,
                "{q}: {fd} vs {}",
                f.force(q, 0.0)
            );
        }
    }

    #[test]
    fn bounds_are_checked() {
        let mut p = CoordinateLimitParams {
            transition: 0.0,
            ..Default::default()
        };
        assert!(CoordinateLimitForce::new("x", &p).is_err());
        p.transition = 1.0;
        p.upper_stiffness = -1.0;
        assert!(CoordinateLimitForce::new("x", &p).is_err());
        p.upper_stiffness = 1.0;
        p.lower_limit = 2.0;
        assert!(CoordinateLimitForce::new("x", &p).is_err());
        p.lower_limit = 0.0;
        p.damping = -1.0;
        assert!(CoordinateLimitForce::new("x", &p).is_err());
    }
}
