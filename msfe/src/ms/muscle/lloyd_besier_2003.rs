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
//! With an elastic tendon ([`TendonModel::Elastic`]) the fibre length is instead the one
//! where the tendon force s F_max f_T((l_t − l_ts)/l_ts) with l_t = l_mt − l_m cos φ equals the
//! fibre force along the tendon (Zajac's tendon curve, [`tendon_force_length`]).
//!
//! # Departures from the publication
//! In the elastic case the fibre shares the muscle-tendon lengthening speed as a stiff tendon
//! would (v_m = v_mt cos φ): each frame is solved in static equilibrium, not integrated.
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

/// How the tendon is modelled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TendonModel {
    /// l_t = l_ts.
    #[default]
    Stiff,
    /// Fibre–tendon force equilibrium with Zajac's tendon curve ([`tendon_force_length`]).
    Elastic,
}

/// Tendon strain at the end of the toe region [-] (Zajac 1989).
pub const TENDON_TOE_STRAIN: f64 = 0.0127;
/// Tendon strain at F_max [-] (Zajac 1989).
pub const TENDON_STRAIN_AT_FMAX: f64 = 0.033;

/// Normalised tendon force of Zajac (1989), made C¹: f_T = c ε² below the toe strain ε_t and
/// c ε_t (2ε − ε_t) above it, with c = 1/(ε_t (2ε₀ − ε_t)) so that f_T(ε₀) = 1 (c ≈ 1477,
/// Lloyd & Besier's 1480.3).
pub fn tendon_force_length(strain: f64) -> f64 {
    let (et, e0) = (TENDON_TOE_STRAIN, TENDON_STRAIN_AT_FMAX);
    let c = 1.0 / (et * (2.0 * e0 - et));
    if strain <= 0.0 {
        0.0
    } else if strain < et {
        c * strain * strain
    } else {
        c * et * (2.0 * strain - et)
    }
}

impl LloydBesier2003Mtu {
    /// Fibre force along the tendon [N] at fibre length `lm`, with the lengthening speed
    /// shared as the stiff tendon shares it.
    fn fiber_force(p: &LloydMtuParams, c: &LloydCurves, a: f64, lm: f64, vmt: f64) -> (f64, f64) {
        let lopt = p.optimal_fiber_length_m;
        let h = lopt * p.pennation_angle_rad.sin();
        let lm = lm.max(h + 1e-9);
        let cos_phi = ((lm * lm - h * h).max(0.0)).sqrt() / lm;
        let v = vmt * cos_phi / (10.0 * lopt);
        let lopt_a = lopt * (1.0 + c.percentage_change * (1.0 - a.clamp(0.0, 1.0)));
        let fa = LloydCurves::at(&c.active, c.x_ranges[0], lm / lopt_a).max(0.0);
        let fp = LloydCurves::at(&c.passive, c.x_ranges[1], lm / lopt).max(0.0);
        let fv = LloydCurves::at(&c.velocity, c.x_ranges[2], v).max(0.0);
        let fmax = p.strength_coefficient * p.max_isometric_force_n;
        (
            fmax * fa * fv * cos_phi,
            (fmax * (fp + c.damping * v) * cos_phi).max(0.0),
        )
    }

    /// Force at activation `a` (and, for the active part's optimal length, reference
    /// activation `a_ref`), stiff tendon.
    pub fn force(
        p: &LloydMtuParams,
        c: &LloydCurves,
        a_ref: f64,
        lmt: f64,
        vmt: f64,
    ) -> LloydForce {
        let h = p.optimal_fiber_length_m * p.pennation_angle_rad.sin();
        let along = (lmt - p.tendon_slack_length_m).max(1e-6);
        let (per_activation, passive) =
            Self::fiber_force(p, c, a_ref, (h * h + along * along).sqrt(), vmt);
        LloydForce {
            per_activation,
            passive,
        }
    }

    /// Tendon force [N] at activation `a` with an elastic tendon: the fibre length where
    /// the tendon force s F_max f_T((l_t − l_ts)/l_ts), l_t = l_mt − l_m cos φ, equals the
    /// fibre force along the tendon, found by bisection to 1e-9 of l_opt.
    pub fn force_elastic(p: &LloydMtuParams, c: &LloydCurves, a: f64, lmt: f64, vmt: f64) -> f64 {
        let lopt = p.optimal_fiber_length_m;
        let h = lopt * p.pennation_angle_rad.sin();
        let f0 = p.strength_coefficient * p.max_isometric_force_n;
        let residual = |lm: f64| {
            let cos_phi = ((lm * lm - h * h).max(0.0)).sqrt() / lm;
            let lt = lmt - lm * cos_phi;
            let (act, pas) = Self::fiber_force(p, c, a, lm, vmt);
            (
                f0 * tendon_force_length((lt - p.tendon_slack_length_m) / p.tendon_slack_length_m)
                    - (a * act + pas),
                lt,
            )
        };
        // The fibre is shortest when the tendon carries the most it can; longest with the
        // tendon at slack, where the residual is ≤ 0.
        let along = (lmt - p.tendon_slack_length_m).max(1e-6);
        let mut hi = (h * h + along * along).sqrt();
        let mut lo = (h + 1e-6 * lopt).max(0.2 * lopt).min(hi);
        if residual(lo).0 < 0.0 {
            // Even the shortest fibre is too weak for any tendon stretch: fibre force rules.
            let (act, pas) = Self::fiber_force(p, c, a, lo, vmt);
            return a * act + pas;
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if residual(mid).0 > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi - lo < 1e-9 * lopt {
                break;
            }
        }
        let (_, lt) = residual(0.5 * (lo + hi));
        f0 * tendon_force_length((lt - p.tendon_slack_length_m) / p.tendon_slack_length_m)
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
    fn tendon_curve_is_c1_and_reaches_one() {
        assert!((tendon_force_length(TENDON_STRAIN_AT_FMAX) - 1.0).abs() < 1e-12);
        assert!(tendon_force_length(-0.01).abs() < 1e-15);
        let e = TENDON_TOE_STRAIN;
        let h = 1e-7;
        let left = (tendon_force_length(e) - tendon_force_length(e - h)) / h;
        let right = (tendon_force_length(e + h) - tendon_force_length(e)) / h;
        // One-sided differences of a C¹ function: slopes agree to O(h·f″) ≈ 3e-4.
        assert!((left - right).abs() < 1e-3, "{left} {right}");
    }

    #[test]
    fn elastic_tendon_balances_fibre_and_tendon() {
        let p = LloydMtuParams {
            optimal_fiber_length_m: 0.1,
            tendon_slack_length_m: 0.2,
            pennation_angle_rad: 0.1,
            max_isometric_force_n: 1000.0,
            strength_coefficient: 1.0,
        };
        let c = curves();
        for &a in &[0.1, 0.5, 1.0] {
            let f = LloydBesier2003Mtu::force_elastic(&p, &c, a, 0.29, 0.0);
            // The tendon stretches, so the fibre is shorter than with a stiff tendon and the
            // force lies between zero and the stiff-tendon force on the ascending limb.
            let stiff = LloydBesier2003Mtu::force(&p, &c, a, 0.29, 0.0);
            let fs = a * stiff.per_activation + stiff.passive;
            assert!(f > 0.0 && f <= fs * (1.0 + 1e-9) + 1.0, "{a}: {f} vs {fs}");
            // Equilibrium: the tendon strain implied by the force is under ε₀ for F ≤ F_max.
            assert!(f < 1000.0 + 1e-6);
        }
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
