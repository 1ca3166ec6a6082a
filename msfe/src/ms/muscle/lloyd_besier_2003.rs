//! The Hill-type muscle-tendon unit of CEINMS (Lloyd & Besier 2003), with a stiff tendon.
//!
//! With activation a, muscle-tendon length l_mt and lengthening speed v_mt:
//!
//! ```text
//! l_opt(a) = l_opt (1 + γ (1 − a))                 (optimal length shifts with activation)
//! h        = l_opt sin φ₀                           (constant-thickness pennation)
//! l_m      = √(h² + (l_mt − l_ts)²),  sin φ = h / l_m
//! v_m      = v_mt cos φ,  ṽ = v_m / (10 l_opt)      (v_max = 10 optimal lengths per second)
//! F        = s F_max (a f_A(l_m / l_opt(a)) f_V(ṽ) + f_P(l_m / l_opt) + d ṽ) cos φ
//! ```
//!
//! Symbols: l_opt optimal fibre length [m], l_ts tendon slack length [m], φ₀ pennation at
//! optimal length [rad], F_max maximum isometric force [N], s strength coefficient [-],
//! γ `percentage_change` [-], d damping [-]; f_A, f_P, f_V the subject's active and passive
//! force–length and force–velocity curves, interpolated by natural cubic splines through
//! their points and held constant beyond them.
//!
//! # Departures from the publication
//! The tendon is stiff (l_t = l_ts), as CEINMS's stiff-tendon ("rigid") MTU option; an
//! elastic tendon in equilibrium is not solved here.
//!
//! Lloyd DG, Besier TF. *J Biomech* 36(6):765–776, 2003.

use serde::{Deserialize, Serialize};

use crate::io::ceinms::{CeinmsMuscleDefault, CurvePoints};
use crate::ms::function::{CubicSpline, SplineEnds};
use crate::{MsfeError, Result};

/// Parameters of one unit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LloydMtuParams {
    /// Optimal fibre length [m]. Bounds (0, ∞).
    pub optimal_fiber_length_m: f64,
    /// Tendon slack length [m]. Bounds (0, ∞).
    pub tendon_slack_length_m: f64,
    /// Pennation at optimal length [rad]. Bounds [0, π/2).
    pub pennation_angle_rad: f64,
    /// Maximum isometric force [N]. Bounds (0, ∞).
    pub max_isometric_force_n: f64,
    /// Strength coefficient [-]. Bounds (0, ∞).
    pub strength_coefficient: f64,
}

impl LloydMtuParams {
    pub fn validate(&self, name: &str) -> Result<()> {
        let bad =
            |parameter: &'static str, value: f64, expected: &str| MsfeError::InvalidParameter {
                component: name.to_string(),
                parameter,
                value,
                expected: expected.to_string(),
            };
        let positive = [
            ("optimal_fiber_length_m", self.optimal_fiber_length_m),
            ("tendon_slack_length_m", self.tendon_slack_length_m),
            ("max_isometric_force_n", self.max_isometric_force_n),
            ("strength_coefficient", self.strength_coefficient),
        ];
        for (p, v) in positive {
            if v.is_nan() || v <= 0.0 {
                return Err(bad(p, v, "> 0"));
            }
        }
        if !(0.0..std::f64::consts::FRAC_PI_2).contains(&self.pennation_angle_rad) {
            return Err(bad(
                "pennation_angle_rad",
                self.pennation_angle_rad,
                "in [0, π/2)",
            ));
        }
        Ok(())
    }
}

/// The subject's curves, prepared.
#[derive(Clone, Debug)]
pub struct LloydCurves {
    active: CubicSpline,
    passive: CubicSpline,
    velocity: CubicSpline,
    x_ranges: [(f64, f64); 3],
    /// γ.
    pub percentage_change: f64,
    /// d.
    pub damping: f64,
}

fn spline(c: &CurvePoints, what: &str) -> Result<CubicSpline> {
    CubicSpline::new(c.x.clone(), c.y.clone(), SplineEnds::Natural).ok_or_else(|| {
        MsfeError::Invalid(format!(
            "curve {what}: needs two or more increasing x points"
        ))
    })
}

impl LloydCurves {
    pub fn new(d: &CeinmsMuscleDefault) -> Result<LloydCurves> {
        let r = |c: &CurvePoints| (c.x[0], c.x[c.x.len() - 1]);
        Ok(LloydCurves {
            active: spline(&d.active_force_length, "activeForceLength")?,
            passive: spline(&d.passive_force_length, "passiveForceLength")?,
            velocity: spline(&d.force_velocity, "forceVelocity")?,
            x_ranges: [
                r(&d.active_force_length),
                r(&d.passive_force_length),
                r(&d.force_velocity),
            ],
            percentage_change: d.percentage_change,
            damping: d.damping,
        })
    }

    fn at(s: &CubicSpline, (a, b): (f64, f64), x: f64) -> f64 {
        s.eval(x.clamp(a, b))[0]
    }
}

/// The force of a unit split as F = a·F_active + F_passive at a reference activation (the
/// active part is linear in a once l_opt(a) is fixed at the reference).
#[derive(Clone, Copy, Debug, Default)]
pub struct LloydForce {
    /// Force per unit activation along the tendon [N].
    pub per_activation: f64,
    /// Passive and damping force along the tendon [N].
    pub passive: f64,
}

/// The law.
pub struct LloydBesier2003Mtu;

impl LloydBesier2003Mtu {
    /// Force at activation `a` (and, for the active part's optimal length, reference
    /// activation `a_ref`).
    pub fn force(
        p: &LloydMtuParams,
        c: &LloydCurves,
        a_ref: f64,
        lmt: f64,
        vmt: f64,
    ) -> LloydForce {
        let lopt = p.optimal_fiber_length_m;
        let h = lopt * p.pennation_angle_rad.sin();
        let along = (lmt - p.tendon_slack_length_m).max(1e-6);
        let lm = (h * h + along * along).sqrt();
        let cos_phi = along / lm;
        let v = vmt * cos_phi / (10.0 * lopt);
        let lopt_a = lopt * (1.0 + c.percentage_change * (1.0 - a_ref.clamp(0.0, 1.0)));
        let fa = LloydCurves::at(&c.active, c.x_ranges[0], lm / lopt_a).max(0.0);
        let fp = LloydCurves::at(&c.passive, c.x_ranges[1], lm / lopt).max(0.0);
        let fv = LloydCurves::at(&c.velocity, c.x_ranges[2], v).max(0.0);
        let fmax = p.strength_coefficient * p.max_isometric_force_n;
        LloydForce {
            per_activation: fmax * fa * fv * cos_phi,
            passive: (fmax * (fp + c.damping * v) * cos_phi).max(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curves() -> LloydCurves {
        LloydCurves::new(&CeinmsMuscleDefault {
            percentage_change: 0.15,
            damping: 0.0,
            active_force_length: CurvePoints {
                x: vec![0.4, 0.7, 1.0, 1.3, 1.6],
                y: vec![0.0, 0.6, 1.0, 0.6, 0.0],
            },
            passive_force_length: CurvePoints {
                x: vec![1.0, 1.3, 1.6],
                y: vec![0.0, 0.3, 1.0],
            },
            force_velocity: CurvePoints {
                x: vec![-1.0, 0.0, 1.0],
                y: vec![0.0, 1.0, 1.5],
            },
        })
        .unwrap()
    }

    #[test]
    fn isometric_at_optimal_length_gives_full_strength() {
        // Unpennated, l_mt = l_ts + l_opt, a = 1: F = s F_max.
        let p = LloydMtuParams {
            optimal_fiber_length_m: 0.1,
            tendon_slack_length_m: 0.2,
            pennation_angle_rad: 0.0,
            max_isometric_force_n: 1000.0,
            strength_coefficient: 0.8,
        };
        let f = LloydBesier2003Mtu::force(&p, &curves(), 1.0, 0.3, 0.0);
        assert!(
            (f.per_activation - 800.0).abs() < 1e-9 && f.passive.abs() < 1e-12,
            "{f:?}"
        );
        // Shortening lowers the active force, lengthening raises it (f_V).
        let s = LloydBesier2003Mtu::force(&p, &curves(), 1.0, 0.3, -0.5);
        let l = LloydBesier2003Mtu::force(&p, &curves(), 1.0, 0.3, 0.5);
        assert!(s.per_activation < 800.0 && l.per_activation > 800.0);
    }

    #[test]
    fn optimal_length_shifts_with_activation() {
        // At a = 0 the optimum is at 1.15 l_opt: a fibre there develops the peak force.
        let p = LloydMtuParams {
            optimal_fiber_length_m: 0.1,
            tendon_slack_length_m: 0.2,
            pennation_angle_rad: 0.0,
            max_isometric_force_n: 1000.0,
            strength_coefficient: 1.0,
        };
        let f = LloydBesier2003Mtu::force(&p, &curves(), 0.0, 0.2 + 0.115, 0.0);
        assert!((f.per_activation - 1000.0).abs() < 1e-9);
    }

    #[test]
    fn bounds_are_checked() {
        let mut p = LloydMtuParams {
            optimal_fiber_length_m: 0.1,
            tendon_slack_length_m: 0.2,
            pennation_angle_rad: 0.0,
            max_isometric_force_n: 1000.0,
            strength_coefficient: 1.0,
        };
        assert!(p.validate("m").is_ok());
        p.pennation_angle_rad = 2.0;
        assert!(p
            .validate("m")
            .unwrap_err()
            .to_string()
            .contains("pennation"));
        p.pennation_angle_rad = 0.0;
        p.strength_coefficient = -1.0;
        assert!(p.validate("m").is_err());
    }
}
