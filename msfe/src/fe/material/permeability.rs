//! Isotropic permeabilities of a porous solid.
//!
//! * [`ConstantPermeability`]: k = k₀.
//! * [`StrainDependentPermeability`]: Lai & Mow's exponential dependence on the void ratio in
//!   the form of the Kuopio fibril-reinforced models (Wilson et al. 2005; equation number not
//!   checked):
//!   k = k₀ ((1 + e)/(1 + e₀))^M, with void ratio e = φᶠ/φˢ. Since the solid's volume is
//!   conserved, φˢ = φ₀ˢ/J, so (1 + e)/(1 + e₀) = J and k = k₀ J^M exactly.
//!
//! Wilson W, van Donkelaar CC, van Rietbergen B, Huiskes R. A fibril-reinforced poroviscoelastic
//! swelling model for articular cartilage. *J Biomech* 38:1195–1204, 2005 (the permeability
//! law); Lai WM, Mow VC. Drag-induced compression of articular cartilage during a
//! permeation experiment. *Biorheology* 17:111–123, 1980.

use serde::{Deserialize, Serialize};

use crate::fe::material::{Permeability, PointFrame};
use crate::{MsfeError, Result};

/// k = k₀.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConstantPermeability {
    /// k₀ [mm⁴/(N·s)], > 0.
    pub k0: f64,
}

impl Permeability for ConstantPermeability {
    fn evaluate(&self, _j: f64, _point: &PointFrame) -> (f64, f64) {
        (self.k0, 0.0)
    }
}

/// k = k₀ J^M.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StrainDependentPermeability {
    /// Permeability of the undeformed tissue k₀ [mm⁴/(N·s)], > 0 (1 m⁴/(N·s) = 1e12
    /// mm⁴/(N·s); published values are in the parameter files).
    pub k0: f64,
    /// Exponent M [-], ≥ 0.
    pub exponent: f64,
}

impl StrainDependentPermeability {
    /// The law with its bounds checked.
    pub fn new(k0: f64, exponent: f64) -> Result<Self> {
        let bad = |parameter, value, expected: &str| MsfeError::InvalidParameter {
            component: "StrainDependentPermeability".into(),
            parameter,
            value,
            expected: expected.into(),
        };
        if !(k0.is_finite() && k0 > 0.0) {
            return Err(bad("k0", k0, "> 0 mm⁴/(N·s)"));
        }
        if !(exponent.is_finite() && exponent >= 0.0) {
            return Err(bad("exponent", exponent, ">= 0"));
        }
        Ok(StrainDependentPermeability { k0, exponent })
    }
}

impl Permeability for StrainDependentPermeability {
    fn evaluate(&self, j: f64, _point: &PointFrame) -> (f64, f64) {
        let j = j.max(f64::MIN_POSITIVE);
        let k = self.k0 * j.powf(self.exponent);
        (k, self.exponent * k / j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn void_ratio_form_equals_volume_ratio_form() {
        // k₀((1+e)/(1+e₀))^M with e from the current solid fraction φ₀ˢ/J.
        let law = StrainDependentPermeability::new(6e-3, 5.09).unwrap();
        let point = PointFrame::default();
        let phi0 = point.solid_fraction;
        for j in [0.7, 0.9, 1.0, 1.2] {
            let e = (1.0 - phi0 / j) / (phi0 / j);
            let e0 = (1.0 - phi0) / phi0;
            let expected = 6e-3 * ((1.0 + e) / (1.0 + e0)).powf(5.09);
            let (k, dk) = law.evaluate(j, &point);
            assert!((k - expected).abs() < 1e-12 * expected);
            // Central difference, truncation O(h²) ≈ 1e-10 relative.
            let h = 1e-6;
            let fd = (law.evaluate(j + h, &point).0 - law.evaluate(j - h, &point).0) / (2.0 * h);
            assert!((dk - fd).abs() < 1e-6 * dk.abs());
        }
    }

    #[test]
    fn bounds_are_checked() {
        assert!(StrainDependentPermeability::new(0.0, 1.0).is_err());
        assert!(StrainDependentPermeability::new(1e-3, -1.0).is_err());
        assert!(StrainDependentPermeability::new(f64::NAN, 1.0).is_err());
    }
}
