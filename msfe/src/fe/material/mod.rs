//! The interfaces of the finite element materials, in the total Lagrangian form every element
//! uses: a solid gives the second Piola–Kirchhoff stress S of its effective (drained) part and
//! the material tangent ℂ = ∂S/∂E (E = ½(FᵀF − I), Green–Lagrange) at a deformation gradient
//! F; the pore pressure p acts on the mixture as σ = σ_s − p I (Cauchy) with
//! σ_s = F S Fᵀ / J.
//!
//! Voigt order is (11, 22, 33, 12, 23, 13) for both stress and strain; strains carry
//! engineering shears (2E₁₂, 2E₂₃, 2E₁₃), so δS = ℂ δE in Voigt form and ℂ is symmetric for
//! hyperelastic laws.
//!
//! Units: mm, s, N, MPa (N/mm²).

pub mod fibril_reinforced;
pub mod kuopio_parameters;
pub mod neo_hookean;
pub mod permeability;
pub mod wilson_fibril;
pub mod wilson_matrix;

use std::sync::Arc;

use nalgebra::{Matrix3, Matrix6, Vector6};
use serde::{Deserialize, Serialize};

/// Where a material point sits in its tissue, in the reference configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointFrame {
    /// Normalised depth: 0 at the articular surface, 1 at the bone interface.
    pub depth: f64,
    /// Local orthonormal frame (columns): the split-line (cartilage) or circumferential
    /// (meniscus) direction, the in-plane perpendicular, and the surface normal pointing
    /// out of the tissue.
    pub axes: Matrix3<f64>,
    /// Referential solid volume fraction φ₀ˢ [-], in (0, 1).
    pub solid_fraction: f64,
}

impl Default for PointFrame {
    fn default() -> Self {
        PointFrame {
            depth: 0.0,
            axes: Matrix3::identity(),
            solid_fraction: 0.2,
        }
    }
}

/// A solid's response at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolidResponse {
    /// Second Piola–Kirchhoff stress S [MPa], Voigt.
    pub stress: Vector6<f64>,
    /// Material tangent ∂S/∂E [MPa], Voigt (engineering shear strains).
    pub tangent: Matrix6<f64>,
}

/// The effective stress of a solid matrix.
///
/// A material with history (viscoelastic fibrils) keeps `state_len()` numbers per point:
/// `prev` holds them at the end of the last converged step, `next` receives them at the end
/// of this one (both `state_len()` long). `dt` is the step [s]; a history-free law ignores
/// it.
pub trait Solid: Send + Sync + std::fmt::Debug {
    /// The law's name as the parameter files and reports spell it.
    fn name(&self) -> &str;
    /// Internal variables per point.
    fn state_len(&self) -> usize {
        0
    }
    /// The internal variables of an undeformed, relaxed point.
    fn init_state(&self, _point: &PointFrame, _state: &mut [f64]) {}
    /// Unit reference directions of the law's fibres at a point (none for an isotropic
    /// matrix), from which fibril strains are reported.
    fn fibres(&self, _point: &PointFrame) -> Vec<nalgebra::Vector3<f64>> {
        Vec::new()
    }
    /// S and ∂S/∂E at deformation gradient `f` (det f > 0).
    fn evaluate(
        &self,
        f: &Matrix3<f64>,
        point: &PointFrame,
        dt: f64,
        prev: &[f64],
        next: &mut [f64],
    ) -> SolidResponse;
}

/// An isotropic permeability that depends on the volume ratio J = det F.
pub trait Permeability: Send + Sync + std::fmt::Debug {
    /// k [mm⁴/(N·s)] and dk/dJ at volume ratio `j`.
    fn evaluate(&self, j: f64, point: &PointFrame) -> (f64, f64);
}

/// A property that varies linearly with normalised depth (0 surface, 1 deep).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthProfile {
    pub surface: f64,
    pub deep: f64,
}

impl DepthProfile {
    /// The same value at every depth.
    pub fn constant(value: f64) -> DepthProfile {
        DepthProfile {
            surface: value,
            deep: value,
        }
    }

    /// The value at normalised depth `z` (clamped to [0, 1]).
    pub fn at(&self, z: f64) -> f64 {
        let z = z.clamp(0.0, 1.0);
        self.surface + (self.deep - self.surface) * z
    }
}

/// A biphasic mixture: a porous solid, the permeability of its pores and the solid volume
/// fraction through the depth.
#[derive(Clone, Debug)]
pub struct Biphasic {
    pub solid: Arc<dyn Solid>,
    pub permeability: Arc<dyn Permeability>,
    /// Referential solid volume fraction φ₀ˢ against normalised depth.
    pub solid_fraction: DepthProfile,
}

/// Voigt vector of a symmetric tensor (no factor on the shears).
pub fn to_voigt(a: &Matrix3<f64>) -> Vector6<f64> {
    Vector6::new(
        a[(0, 0)],
        a[(1, 1)],
        a[(2, 2)],
        a[(0, 1)],
        a[(1, 2)],
        a[(0, 2)],
    )
}

/// The symmetric tensor of a Voigt vector (no factor on the shears).
pub fn from_voigt(v: &Vector6<f64>) -> Matrix3<f64> {
    Matrix3::new(v[0], v[3], v[5], v[3], v[1], v[4], v[5], v[4], v[2])
}

/// Voigt index pairs in the order (11, 22, 33, 12, 23, 13).
pub const VOIGT: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2)];

/// The fourth-order tensor a⊗a⊗a⊗a of a unit vector's dyad, Voigt (the tangent of a
/// fibre along `a`).
pub fn dyad4(a: &nalgebra::Vector3<f64>) -> Matrix6<f64> {
    let m = a * a.transpose();
    let v = to_voigt(&m);
    v * v.transpose()
}

/// Green–Lagrange strain of a deformation gradient.
pub fn green_lagrange(f: &Matrix3<f64>) -> Matrix3<f64> {
    0.5 * (f.transpose() * f - Matrix3::identity())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voigt_round_trip_and_profile() {
        let a = Matrix3::new(1.0, 2.0, 3.0, 2.0, 4.0, 5.0, 3.0, 5.0, 6.0);
        assert!((from_voigt(&to_voigt(&a)) - a).norm() < 1e-15);
        let p = DepthProfile {
            surface: 0.8,
            deep: 0.6,
        };
        assert!((p.at(0.5) - 0.7).abs() < 1e-12);
        assert!((p.at(2.0) - 0.6).abs() < 1e-12);
    }
}
