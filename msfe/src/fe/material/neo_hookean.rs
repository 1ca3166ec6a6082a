//! FEBio's compressible neo-Hookean solid ("neo-Hookean"):
//!
//! ```text
//! W = μ/2 (I₁ − 3) − μ ln J + λ/2 (ln J)²,      I₁ = tr C,  J = det F,
//! S = μ (I − C⁻¹) + λ ln J C⁻¹,
//! ℂ = λ C⁻¹ ⊗ C⁻¹ + 2 (μ − λ ln J) 𝕀_{C⁻¹},   (𝕀_{C⁻¹})_IJKL = ½ (C⁻¹_IK C⁻¹_JL + C⁻¹_IL C⁻¹_JK),
//! σ = μ/J (B − I) + λ ln J / J I,
//! μ = E / (2 (1 + ν)),   λ = E ν / ((1 + ν)(1 − 2ν)).
//! ```
//!
//! At small strain it is Hooke's law with Young's modulus E and Poisson's ratio ν; in a
//! biphasic mixture it is the drained matrix (aggregate modulus H_A = λ + 2μ).
//!
//! Maas SA, Ellis BJ, Ateshian GA, Weiss JA. FEBio: finite elements for biomechanics.
//! *J Biomech Eng* 134:011005, 2012; FEBio User's Manual 4.0, §4.1.3.11 "Neo-Hookean";
//! Bonet J, Wood RD. *Nonlinear Continuum Mechanics for Finite Element Analysis*, 2nd ed.,
//! Cambridge 2008, §6.4.3 (the same energy and its tangent).
//!
//! Parameters (FEBio's names): `E` [MPa], > 0; `v` [-], in (−1, 0.5).

use nalgebra::{Matrix3, Matrix6};
use serde::{Deserialize, Serialize};

use crate::fe::material::{to_voigt, PointFrame, Solid, SolidResponse, VOIGT};
use crate::{MsfeError, Result};

/// The parameters of the neo-Hookean solid, as FEBio names them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NeoHookeanParameters {
    /// Young's modulus E [MPa], > 0.
    #[serde(rename = "E")]
    pub young: f64,
    /// Poisson's ratio ν [-], in (−1, 0.5).
    #[serde(rename = "v")]
    pub poisson: f64,
}

/// The neo-Hookean law with its Lamé constants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeoHookean {
    pub parameters: NeoHookeanParameters,
    /// Shear modulus μ [MPa].
    pub mu: f64,
    /// Lamé's first constant λ [MPa].
    pub lambda: f64,
}

impl NeoHookean {
    /// The law of E [MPa] and ν, bounds checked.
    pub fn new(parameters: NeoHookeanParameters) -> Result<Self> {
        let NeoHookeanParameters { young, poisson } = parameters;
        if !(young.is_finite() && young > 0.0) {
            return Err(MsfeError::InvalidParameter {
                component: "neo-Hookean".into(),
                parameter: "E",
                value: young,
                expected: "> 0 MPa".into(),
            });
        }
        if !(poisson.is_finite() && poisson > -1.0 && poisson < 0.5) {
            return Err(MsfeError::InvalidParameter {
                component: "neo-Hookean".into(),
                parameter: "v",
                value: poisson,
                expected: "in (-1, 0.5)".into(),
            });
        }
        Ok(NeoHookean {
            parameters,
            mu: young / (2.0 * (1.0 + poisson)),
            lambda: young * poisson / ((1.0 + poisson) * (1.0 - 2.0 * poisson)),
        })
    }

    /// The strain energy density W [MPa] at `f`.
    pub fn energy(&self, f: &Matrix3<f64>) -> f64 {
        let j = f.determinant();
        let i1 = (f.transpose() * f).trace();
        let lnj = j.ln();
        0.5 * self.mu * (i1 - 3.0) - self.mu * lnj + 0.5 * self.lambda * lnj * lnj
    }
}

impl Solid for NeoHookean {
    fn name(&self) -> &str {
        "neo-Hookean"
    }

    fn evaluate(
        &self,
        f: &Matrix3<f64>,
        _point: &PointFrame,
        _dt: f64,
        _prev: &[f64],
        _next: &mut [f64],
    ) -> SolidResponse {
        let c = f.transpose() * f;
        let j = f.determinant();
        // det F > 0 is the caller's contract; C is then invertible.
        let ci = c.try_inverse().unwrap_or_else(Matrix3::zeros);
        let lnj = j.ln();
        let s = self.mu * (Matrix3::identity() - ci) + self.lambda * lnj * ci;
        let m = self.mu - self.lambda * lnj;
        let mut tangent = Matrix6::zeros();
        for (a, &(i, jj)) in VOIGT.iter().enumerate() {
            for (b, &(k, l)) in VOIGT.iter().enumerate() {
                tangent[(a, b)] = self.lambda * ci[(i, jj)] * ci[(k, l)]
                    + m * (ci[(i, k)] * ci[(jj, l)] + ci[(i, l)] * ci[(jj, k)]);
            }
        }
        SolidResponse {
            stress: to_voigt(&s),
            tangent,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::fe::material::from_voigt;

    /// The symmetric square root of a symmetric positive definite matrix: a deformation
    /// gradient with right Cauchy–Green tensor `c`.
    pub(crate) fn sqrt_spd(c: &Matrix3<f64>) -> Matrix3<f64> {
        let e = c.symmetric_eigen();
        let d = Matrix3::from_diagonal(&e.eigenvalues.map(f64::sqrt));
        e.eigenvectors * d * e.eigenvectors.transpose()
    }

    /// ∂S/∂E by central differences in the Voigt strain (engineering shears), F = √C.
    pub(crate) fn fd_tangent(solid: &dyn Solid, f: &Matrix3<f64>, h: f64) -> Matrix6<f64> {
        let point = PointFrame::default();
        let c = f.transpose() * f;
        let mut out = Matrix6::zeros();
        for (b, &(i, j)) in VOIGT.iter().enumerate() {
            // Engineering shear: the tensor components are half the Voigt entry.
            let mut dt = Matrix3::zeros();
            dt[(i, j)] = if i == j { h } else { 0.5 * h };
            dt[(j, i)] = dt[(i, j)];
            let fp = sqrt_spd(&(c + 2.0 * dt));
            let fm = sqrt_spd(&(c - 2.0 * dt));
            let sp = solid.evaluate(&fp, &point, 0.0, &[], &mut []).stress;
            let sm = solid.evaluate(&fm, &point, 0.0, &[], &mut []).stress;
            out.set_column(b, &((sp - sm) / (2.0 * h)));
        }
        out
    }

    fn law(e: f64, v: f64) -> NeoHookean {
        NeoHookean::new(NeoHookeanParameters {
            young: e,
            poisson: v,
        })
        .unwrap()
    }

    fn deformed() -> Matrix3<f64> {
        Matrix3::new(1.1, 0.05, -0.02, 0.03, 0.92, 0.04, -0.01, 0.02, 1.05)
    }

    #[test]
    fn stress_is_the_energy_gradient() {
        // S_IJ = ∂W/∂E_IJ by central differences (truncation O(h²) ≈ 1e-10 MPa).
        let nh = law(1.0, 0.3);
        let f = deformed();
        let s = nh
            .evaluate(&f, &PointFrame::default(), 0.0, &[], &mut [])
            .stress;
        let c = f.transpose() * f;
        let h = 1e-5;
        for (a, &(i, j)) in VOIGT.iter().enumerate() {
            // E_IJ and E_JI both moved by h/2 (h on the diagonal): dW = S_IJ h.
            let mut d = Matrix3::zeros();
            d[(i, j)] = if i == j { h } else { 0.5 * h };
            d[(j, i)] = d[(i, j)];
            let w = |c: Matrix3<f64>| nh.energy(&sqrt_spd(&c));
            let fd = (w(c + 2.0 * d) - w(c - 2.0 * d)) / (2.0 * h);
            assert!((fd - s[a]).abs() < 1e-8, "S[{a}]: {fd} vs {}", s[a]);
        }
    }

    #[test]
    fn tangent_matches_finite_differences() {
        // Central differences of S: truncation O(h²) ≈ 1e-8 MPa at h = 1e-4, round-off 1e-12.
        for (e, v) in [(1.0, 0.0), (0.7, 0.3), (2.0, 0.45)] {
            let nh = law(e, v);
            let f = deformed();
            let t = nh
                .evaluate(&f, &PointFrame::default(), 0.0, &[], &mut [])
                .tangent;
            let fd = fd_tangent(&nh, &f, 1e-4);
            assert!((t - fd).norm() < 1e-7 * t.norm(), "{t} vs {fd}");
            assert!((t - t.transpose()).norm() < 1e-12 * t.norm());
        }
    }

    #[test]
    fn small_strain_limit_is_hooke_and_cauchy_stress_as_febio() {
        let nh = law(1.0, 0.25);
        let point = PointFrame::default();
        let r = nh.evaluate(&Matrix3::identity(), &point, 0.0, &[], &mut []);
        assert!(r.stress.norm() < 1e-15);
        // Linear isotropic elasticity: C11 = λ + 2μ, C12 = λ, C44 = μ (engineering shears).
        assert!((r.tangent[(0, 0)] - (nh.lambda + 2.0 * nh.mu)).abs() < 1e-14);
        assert!((r.tangent[(0, 1)] - nh.lambda).abs() < 1e-14);
        assert!((r.tangent[(3, 3)] - nh.mu).abs() < 1e-14);
        // σ = μ/J (B − I) + λ ln J / J I against F S Fᵀ / J.
        let f = deformed();
        let j = f.determinant();
        let s = from_voigt(&nh.evaluate(&f, &point, 0.0, &[], &mut []).stress);
        let sigma = f * s * f.transpose() / j;
        let b = f * f.transpose();
        let expected =
            nh.mu / j * (b - Matrix3::identity()) + nh.lambda * j.ln() / j * Matrix3::identity();
        assert!((sigma - expected).norm() < 1e-14);
    }

    #[test]
    fn parameters_are_checked_and_serde_uses_febio_names() {
        assert!(NeoHookean::new(NeoHookeanParameters {
            young: 0.0,
            poisson: 0.2
        })
        .is_err());
        assert!(NeoHookean::new(NeoHookeanParameters {
            young: 1.0,
            poisson: 0.5
        })
        .is_err());
        let p: NeoHookeanParameters = serde_json::from_str(r#"{"E": 1.0, "v": 0.3}"#).unwrap();
        assert_eq!(p.poisson, 0.3);
    }
}
