//! The porous neo-Hookean non-fibrillar matrix of the Kuopio fibril-reinforced cartilage
//! models (FRPE/FRPVE), whose pores close, and whose volume locks, as J → φ₀ˢ.
//!
//! Cauchy stress of the law, as the Kuopio papers print it (G_m shear modulus, φ₀ˢ the
//! referential solid volume fraction, b = F Fᵀ, J = det F):
//!
//! ```text
//! σ_m = −(G_m/6)(ln J / J)[−1 + 3(J + φ₀ˢ)/(φ₀ˢ − J) + 3 J φ₀ˢ ln J/(φ₀ˢ − J)²] I
//!       + (G_m/J)(b − J^{2/3} I)
//! ```
//!
//! It is the Cauchy stress of the strain energy (integrated here; the papers give the stress)
//!
//! ```text
//! W(C) = (G_m/2)(I₁ − 3 J^{2/3}) + U(J),   U(J) = (G_m/6)(ln J)² (2J + φ₀ˢ)/(J − φ₀ˢ),
//! ```
//!
//! so that, in the total Lagrangian form of [`crate::fe::material`],
//!
//! ```text
//! S = G_m I + β C⁻¹,                 β  = J U′ − G_m J^{2/3}
//! ℂ = J β′ C⁻¹⊗C⁻¹ − 2β 𝕀_{C⁻¹},     β′ = U′ + J U″ − (2/3) G_m J^{−1/3}
//! ```
//!
//! with 𝕀_{C⁻¹}_{IJKL} = ½(C⁻¹_IK C⁻¹_JL + C⁻¹_IL C⁻¹_JK). U → ∞ as J → φ₀ˢ: the solid
//! constituents are intrinsically incompressible and only the pores can close. At small
//! strain the law is isotropic with shear modulus G_m and Lamé constant G_m φ₀ˢ/(1 − φ₀ˢ),
//! i.e. a Poisson's ratio of φ₀ˢ/2.
//!
//! Parameters: E_m [MPa] > 0 (Kuopio knee: 0.215) and ν_m [-] in (−1, ½) (0.15), combined as
//! G_m = E_m / (2(1 + ν_m)); φ₀ˢ comes from the point ([`PointFrame::solid_fraction`]). The two
//! Kuopio values are not yet verified against the source tables (see
//! `msfe/data/fe/kuopio_cartilage.toml`).
//!
//! Departures: the papers list ν_m beside E_m, but in this law ν_m enters only through G_m;
//! the small-strain Poisson's ratio is fixed by φ₀ˢ (0.1 to 0.175 for φ₀ˢ = 0.2 to 0.35). No
//! volume-fraction factor multiplies the matrix stress (σ_tot = σ_m + σ_f − p I); a public
//! UMAT of Wilson's composition-based model (github.com/shayansss/psa) scales G_m by
//! φ₀ˢ(1 − ρ_z), and which of the two the Kuopio knee models' E_m goes with is not verified.
//! A deformation with J ≤ φ₀ˢ (closed pores) has no stress: the response is NaN, for the
//! solver to reject the iterate.
//!
//! Sources: Wilson W, van Donkelaar CC, van Rietbergen B, Huiskes R. A fibril-reinforced
//! poroviscoelastic swelling model for articular cartilage. *J Biomech* 38:1195–1204, 2005;
//! Wilson W, Huyghe JM, van Donkelaar CC. Depth-dependent compressive equilibrium properties
//! of articular cartilage explained by its composition. *Biomech Model Mechanobiol* 6:43–53,
//! 2007; used in Julkunen P et al. *J Biomech* 41:1978–1986, 2008 and Mononen ME et al.
//! *J Biomech* 45:579–587, 2012.

use nalgebra::{Matrix3, Matrix6, Vector6};
use serde::{Deserialize, Serialize};

use crate::fe::material::{to_voigt, PointFrame, Solid, SolidResponse, VOIGT};
use crate::{MsfeError, Result};

/// E_m and ν_m of the non-fibrillar matrix.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PorousNeoHookeanParameters {
    /// Young's modulus E_m [MPa], > 0.
    pub e_m: f64,
    /// Poisson's ratio ν_m [-], in (−1, 0.5).
    pub nu_m: f64,
}

/// The law with its shear modulus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PorousNeoHookean {
    parameters: PorousNeoHookeanParameters,
    shear_modulus: f64,
}

impl PorousNeoHookean {
    /// The law with its bounds checked.
    pub fn new(parameters: PorousNeoHookeanParameters) -> Result<Self> {
        let bad = |parameter, value, expected: &str| MsfeError::InvalidParameter {
            component: "PorousNeoHookean".into(),
            parameter,
            value,
            expected: expected.into(),
        };
        let PorousNeoHookeanParameters { e_m, nu_m } = parameters;
        if !(e_m.is_finite() && e_m > 0.0) {
            return Err(bad("e_m", e_m, "> 0 MPa"));
        }
        if !(nu_m > -1.0 && nu_m < 0.5) {
            return Err(bad("nu_m", nu_m, "in (-1, 0.5)"));
        }
        Ok(PorousNeoHookean {
            parameters,
            shear_modulus: e_m / (2.0 * (1.0 + nu_m)),
        })
    }

    pub fn parameters(&self) -> &PorousNeoHookeanParameters {
        &self.parameters
    }

    /// G_m [MPa].
    pub fn shear_modulus(&self) -> f64 {
        self.shear_modulus
    }

    /// U(J), U′(J), U″(J) for solid fraction `phi` (J > phi).
    fn volumetric(&self, j: f64, phi: f64) -> (f64, f64, f64) {
        let g6 = self.shear_modulus / 6.0;
        let l = j.ln();
        let d = j - phi;
        let g = (2.0 * j + phi) / d;
        let g1 = -3.0 * phi / (d * d);
        let g2 = 6.0 * phi / (d * d * d);
        let u = g6 * l * l * g;
        let u1 = g6 * (2.0 * l * g / j + l * l * g1);
        let u2 = g6 * (2.0 * g / (j * j) - 2.0 * l * g / (j * j) + 4.0 * l * g1 / j + l * l * g2);
        (u, u1, u2)
    }

    /// Strain energy W [MPa] per reference volume at right Cauchy–Green tensor `c` (NaN where
    /// det C ≤ φ₀ˢ² or φ₀ˢ is outside [0, 1)).
    pub fn strain_energy(&self, c: &Matrix3<f64>, solid_fraction: f64) -> f64 {
        let j = c.determinant().max(0.0).sqrt();
        if !admissible(j, solid_fraction) {
            return f64::NAN;
        }
        let (u, _, _) = self.volumetric(j, solid_fraction);
        0.5 * self.shear_modulus * (c.trace() - 3.0 * j.powf(2.0 / 3.0)) + u
    }

    /// S and ℂ at deformation gradient `f` for solid fraction `solid_fraction`.
    pub fn response(&self, f: &Matrix3<f64>, solid_fraction: f64) -> SolidResponse {
        let j = f.determinant();
        let Some(f_inv) = f.try_inverse() else {
            return nan_response();
        };
        if !admissible(j, solid_fraction) {
            return nan_response();
        }
        let g = self.shear_modulus;
        let (_, u1, u2) = self.volumetric(j, solid_fraction);
        let j23 = j.powf(2.0 / 3.0);
        let beta = j * u1 - g * j23;
        let dbeta = u1 + j * u2 - 2.0 / 3.0 * g * j23 / j;
        let c_inv = f_inv * f_inv.transpose();
        let stress = to_voigt(&(Matrix3::identity() * g + c_inv * beta));
        let ci = to_voigt(&c_inv);
        let tangent = ci * ci.transpose() * (j * dbeta) - sym_product(&c_inv) * (2.0 * beta);
        SolidResponse { stress, tangent }
    }
}

impl Solid for PorousNeoHookean {
    fn name(&self) -> &str {
        "porous-neo-hookean"
    }

    fn evaluate(
        &self,
        f: &Matrix3<f64>,
        point: &PointFrame,
        _dt: f64,
        _prev: &[f64],
        _next: &mut [f64],
    ) -> SolidResponse {
        self.response(f, point.solid_fraction)
    }
}

/// Pores open and a solid fraction in [0, 1).
fn admissible(j: f64, phi: f64) -> bool {
    (0.0..1.0).contains(&phi) && j.is_finite() && j > phi
}

/// The response of an inadmissible deformation.
pub(crate) fn nan_response() -> SolidResponse {
    SolidResponse {
        stress: Vector6::repeat(f64::NAN),
        tangent: Matrix6::repeat(f64::NAN),
    }
}

/// ½(A_IK A_JL + A_IL A_JK) in Voigt form, for a symmetric A.
fn sym_product(a: &Matrix3<f64>) -> Matrix6<f64> {
    Matrix6::from_fn(|r, s| {
        let (i, j) = VOIGT[r];
        let (k, l) = VOIGT[s];
        0.5 * (a[(i, k)] * a[(j, l)] + a[(i, l)] * a[(j, k)])
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fe::testing::{
        assert_close_mat, assert_close_vec, deformations, fd_stress_from_energy, fd_tangent,
        rotation,
    };

    fn law() -> PorousNeoHookean {
        PorousNeoHookean::new(PorousNeoHookeanParameters {
            e_m: 0.215,
            nu_m: 0.15,
        })
        .unwrap()
    }

    #[test]
    fn zero_stress_in_the_reference_state() {
        for phi in [0.0, 0.2, 0.35] {
            let r = law().response(&Matrix3::identity(), phi);
            assert!(r.stress.norm() < 1e-15, "{}", r.stress);
        }
    }

    #[test]
    fn stress_is_the_gradient_of_the_energy() {
        let m = law();
        for phi in [0.2, 0.35] {
            for f in deformations() {
                let c = f.transpose() * f;
                let fd = fd_stress_from_energy(|c| m.strain_energy(c, phi), &c);
                assert_close_vec(&m.response(&f, phi).stress, &fd, 1e-6);
            }
        }
    }

    #[test]
    fn tangent_is_the_derivative_of_the_stress() {
        let m = law();
        for phi in [0.2, 0.35] {
            for f in deformations() {
                let fd = fd_tangent(|f| m.response(f, phi).stress, &f);
                assert_close_mat(&m.response(&f, phi).tangent, &fd, 1e-6);
            }
        }
    }

    #[test]
    fn small_strain_moduli_and_poissons_ratio() {
        // ℂ(I) = λ I⊗I + 2μ 𝕀 with μ = G_m and λ = G_m φ/(1 − φ), so ν = φ/2.
        let m = law();
        let g = m.shear_modulus();
        let phi = 0.2;
        let t = m.response(&Matrix3::identity(), phi).tangent;
        let lame = g * phi / (1.0 - phi);
        let ident = to_voigt(&Matrix3::identity());
        let expected =
            ident * ident.transpose() * lame + sym_product(&Matrix3::identity()) * 2.0 * g;
        assert_close_mat(&t, &expected, 1e-12);
        let nu = lame / (2.0 * (lame + g));
        assert!((nu - phi / 2.0).abs() < 1e-12);
    }

    #[test]
    fn the_matrix_locks_as_the_pores_close() {
        let m = law();
        let phi = 0.2;
        let pressure = |j: f64| {
            let s = j.cbrt();
            let f = Matrix3::identity() * s;
            // Under pure dilation σ = (1/J) F S Fᵀ = s² S / J, isotropic.
            m.response(&f, phi).stress[0] * s * s / j
        };
        let (p1, p2) = (pressure(0.3), pressure(0.21));
        assert!(p1 < 0.0 && p2 < 10.0 * p1, "{p1} {p2}");
        assert!(m
            .response(&(Matrix3::identity() * 0.19f64.cbrt()), phi)
            .stress[0]
            .is_nan());
        assert!(m.response(&(Matrix3::identity() * 0.1), phi).stress[0].is_nan());
    }

    #[test]
    fn objectivity() {
        let m = law();
        for f in deformations() {
            let a = m.response(&f, 0.25);
            let b = m.response(&(rotation() * f), 0.25);
            assert_close_vec(&a.stress, &b.stress, 1e-12);
            assert_close_mat(&a.tangent, &b.tangent, 1e-12);
        }
    }

    #[test]
    fn bounds_are_checked() {
        let p = |e_m, nu_m| PorousNeoHookean::new(PorousNeoHookeanParameters { e_m, nu_m });
        assert!(matches!(
            p(0.0, 0.1),
            Err(MsfeError::InvalidParameter {
                parameter: "e_m",
                ..
            })
        ));
        assert!(matches!(
            p(1.0, 0.5),
            Err(MsfeError::InvalidParameter {
                parameter: "nu_m",
                ..
            })
        ));
        assert!(p(f64::NAN, 0.1).is_err());
        assert!(p(1.0, f64::NAN).is_err());
    }
}
