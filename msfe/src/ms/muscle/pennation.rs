//! OpenSim's fixed-width (constant-thickness) pennation model
//! (`MuscleFixedWidthPennationModel`).
//!
//! # Equations
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | l_opt | optimal fibre length | m |
//! | α_opt | pennation angle at optimal fibre length | rad |
//! | α_max | maximum pennation angle | rad |
//! | h | parallelogram height (muscle thickness) | m |
//! | l_ce | fibre length | m |
//! | l_mt, l_t | muscle-tendon and tendon length | m |
//!
//! ```text
//! h          = l_opt · sin α_opt
//! l_ce,min   = h / sin α_max            (α_max > SignificantReal, else 0.01 · l_opt)
//! l_ceAT,min = l_ce,min · cos α_max
//! l_ce       = sqrt(h² + (l_mt − l_t)²)  if l_mt − l_t ≥ l_ceAT,min, else l_ce,min
//! α          = asin(h / l_ce)            (α_max where h/l_ce ≥ sin α_max or l_ce ≤ l_ce,min;
//!                                         0 when α_opt ≤ ε)
//! v_ce       = (v_mt − v_t) · cos α      (rigid tendon: v_t = 0)
//! ```

use crate::{MsfeError, Result};

/// `SimTK::SignificantReal` (ε^(7/8)).
pub(crate) const SIGNIFICANT_REAL: f64 = 1.938_644_951_122_218_4e-14;

/// A prepared fixed-width pennation model.
#[derive(Clone, Debug)]
pub struct FixedWidthPennation {
    optimal_fiber_length: f64,
    pennation_angle_at_optimal: f64,
    maximum_pennation_angle: f64,
    height: f64,
    max_sin_pennation: f64,
    min_fiber_length: f64,
    min_fiber_length_along_tendon: f64,
}

impl FixedWidthPennation {
    /// Builds the model. `component` names the muscle in errors.
    ///
    /// * `optimal_fiber_length` [m] > 0
    /// * `pennation_angle_at_optimal` [rad] in [0, π/2 − SignificantReal]
    /// * `maximum_pennation_angle` [rad] in [0, π/2]
    pub fn new(
        component: &str,
        optimal_fiber_length: f64,
        pennation_angle_at_optimal: f64,
        maximum_pennation_angle: f64,
    ) -> Result<FixedWidthPennation> {
        let err = |parameter, value, expected: &str| MsfeError::InvalidParameter {
            component: component.to_string(),
            parameter,
            value,
            expected: expected.to_string(),
        };
        if optimal_fiber_length.is_nan()
            || optimal_fiber_length <= 0.0
            || optimal_fiber_length.is_infinite()
        {
            return Err(err("optimal_fiber_length", optimal_fiber_length, "> 0"));
        }
        let half_pi = std::f64::consts::FRAC_PI_2;
        if !(0.0..=half_pi - SIGNIFICANT_REAL).contains(&pennation_angle_at_optimal) {
            return Err(err(
                "pennation_angle_at_optimal",
                pennation_angle_at_optimal,
                "in [0, pi/2)",
            ));
        }
        if !(0.0..=half_pi).contains(&maximum_pennation_angle) {
            return Err(err(
                "maximum_pennation_angle",
                maximum_pennation_angle,
                "in [0, pi/2]",
            ));
        }
        let height = optimal_fiber_length * pennation_angle_at_optimal.sin();
        let max_sin_pennation = maximum_pennation_angle.sin();
        let min_fiber_length = if maximum_pennation_angle > SIGNIFICANT_REAL {
            height / max_sin_pennation
        } else {
            optimal_fiber_length * 0.01
        };
        Ok(FixedWidthPennation {
            optimal_fiber_length,
            pennation_angle_at_optimal,
            maximum_pennation_angle,
            height,
            max_sin_pennation,
            min_fiber_length,
            min_fiber_length_along_tendon: min_fiber_length * maximum_pennation_angle.cos(),
        })
    }

    /// Optimal fibre length l_opt [m].
    pub fn optimal_fiber_length(&self) -> f64 {
        self.optimal_fiber_length
    }

    /// Parallelogram height h = l_opt sin α_opt [m].
    pub fn height(&self) -> f64 {
        self.height
    }

    /// Minimum fibre length l_ce,min [m].
    pub fn min_fiber_length(&self) -> f64 {
        self.min_fiber_length
    }

    /// Minimum fibre length projected on the tendon, l_ce,min cos α_max [m].
    pub fn min_fiber_length_along_tendon(&self) -> f64 {
        self.min_fiber_length_along_tendon
    }

    /// Maximum pennation angle α_max [rad].
    pub fn maximum_pennation_angle(&self) -> f64 {
        self.maximum_pennation_angle
    }

    /// Pennation angle α [rad] at fibre length `fiber_length` [m].
    pub fn pennation_angle(&self, fiber_length: f64) -> f64 {
        if self.pennation_angle_at_optimal <= f64::EPSILON {
            return 0.0;
        }
        if fiber_length > self.min_fiber_length {
            let s = self.height / fiber_length;
            if s < self.max_sin_pennation {
                s.asin()
            } else {
                self.maximum_pennation_angle
            }
        } else {
            self.maximum_pennation_angle
        }
    }

    /// Fibre length l_ce [m] from muscle-tendon length `lmt` [m] and tendon length `lt` [m].
    pub fn fiber_length(&self, lmt: f64, lt: f64) -> f64 {
        let along = lmt - lt;
        if along >= self.min_fiber_length_along_tendon {
            (self.height * self.height + along * along).sqrt()
        } else {
            self.min_fiber_length
        }
    }

    /// Fibre velocity v_ce = (v_mt − v_t) cos α [m/s].
    pub fn fiber_velocity(&self, cos_pennation: f64, vmt: f64, vt: f64) -> f64 {
        (vmt - vt) * cos_pennation
    }

    /// Clamps a fibre length to at least l_ce,min [m].
    pub fn clamp_fiber_length(&self, fiber_length: f64) -> f64 {
        fiber_length.max(self.min_fiber_length)
    }

    /// dα/dl_ce [rad/m] = −(h/l²)/sqrt(1 − (h/l)²) (valid for l_ce > h).
    pub fn d_pennation_d_fiber_length(&self, fiber_length: f64) -> f64 {
        let r = self.height / fiber_length;
        (-r / fiber_length) / (1.0 - r * r).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> FixedWidthPennation {
        FixedWidthPennation::new("m", 0.1, 0.3, (0.1f64).acos()).unwrap()
    }

    #[test]
    fn geometry_known_values() {
        let p = model();
        let h = 0.1 * 0.3f64.sin();
        assert!((p.height() - h).abs() < 1e-15);
        assert!((p.min_fiber_length() - h / (1.0 - 0.01f64).sqrt()).abs() < 1e-15);
        // At l_mt - l_t = l_opt cos α_opt the fibre is at optimal length and angle.
        let l = p.fiber_length(0.2 + 0.1 * 0.3f64.cos(), 0.2);
        assert!((l - 0.1).abs() < 1e-14);
        assert!((p.pennation_angle(l) - 0.3).abs() < 1e-12);
        // Below the minimum along the tendon: clamped to the minimum length.
        assert!((p.fiber_length(0.2, 0.2) - p.min_fiber_length()).abs() < 1e-15);
        assert!((p.pennation_angle(p.min_fiber_length()) - (0.1f64).acos()).abs() < 1e-15);
        let v = p.fiber_velocity(0.3f64.cos(), -0.5, 0.0);
        assert!((v + 0.5 * 0.3f64.cos()).abs() < 1e-15);
        // No pennation: angle 0 and minimum length 1 % of optimal when α_max = 0.
        let q = FixedWidthPennation::new("m", 0.1, 0.0, 0.0).unwrap();
        assert!((q.min_fiber_length() - 0.001).abs() < 1e-15);
        assert_eq!(q.pennation_angle(0.05), 0.0);
    }

    #[test]
    fn pennation_derivative_matches_finite_difference() {
        // Central difference with h = 1e-8 m on l ≈ 0.1 m: error O(h²α''') ≈ 1e-14 and
        // rounding ≈ ε/h ≈ 1e-8 relative, so 1e-6 relative tolerance.
        let p = model();
        for l in [0.05, 0.08, 0.1, 0.15] {
            let h = 1e-8;
            let fd = (p.pennation_angle(l + h) - p.pennation_angle(l - h)) / (2.0 * h);
            let an = p.d_pennation_d_fiber_length(l);
            assert!((fd - an).abs() < 1e-6 * an.abs(), "{fd} vs {an}");
        }
    }

    #[test]
    fn bounds() {
        assert!(FixedWidthPennation::new("m", 0.0, 0.1, 1.0).is_err());
        assert!(FixedWidthPennation::new("m", 0.1, -0.1, 1.0).is_err());
        assert!(FixedWidthPennation::new("m", 0.1, 1.6, 1.0).is_err());
        assert!(FixedWidthPennation::new("m", 0.1, 0.1, -0.1).is_err());
        assert!(FixedWidthPennation::new("m", 0.1, 0.1, 1.6).is_err());
        match FixedWidthPennation::new("vastus", 0.1, 0.1, 1.6) {
            Err(MsfeError::InvalidParameter {
                component,
                parameter,
                ..
            }) => {
                assert_eq!(component, "vastus");
                assert_eq!(parameter, "maximum_pennation_angle");
            }
            other => panic!("unexpected {other:?}"),
        }
    }
}
