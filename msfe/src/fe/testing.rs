//! Finite-difference checks shared by the material tests.
//!
//! Central differences with step h = 1e-6 in strain: truncation O(h²) ≈ 1e-12 of the third
//! derivative's scale, rounding ≈ ε_mach |S| / h ≈ 2e-10 relative, so a relative tolerance of
//! 1e-6 separates a wrong tangent (errors of order 1) from numerical noise with a wide margin.

use nalgebra::{Matrix3, Matrix6, Rotation3, SymmetricEigen, Vector3, Vector6};

use crate::fe::material::{green_lagrange, VOIGT};

/// Step of the central differences (strain).
const H: f64 = 1e-6;

/// Tension, compression and mixed states with shear, all with J > 0.5.
pub fn deformations() -> Vec<Matrix3<f64>> {
    vec![
        Matrix3::new(1.15, 0.02, 0.0, 0.0, 0.95, 0.01, 0.0, 0.0, 0.97),
        Matrix3::new(0.8, 0.0, 0.03, 0.0, 1.05, 0.0, 0.02, 0.0, 1.02),
        Matrix3::new(1.1, 0.12, -0.05, 0.03, 0.9, 0.08, -0.07, 0.04, 1.05),
        Matrix3::new(0.72, 0.05, 0.0, -0.04, 0.95, 0.06, 0.0, 0.03, 0.9),
        Matrix3::new(1.06, -0.09, 0.04, 0.11, 1.12, -0.03, 0.05, 0.02, 0.78),
    ]
}

/// A rigid rotation about a skew axis.
pub fn rotation() -> Matrix3<f64> {
    let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, -0.8, 0.52));
    *Rotation3::from_axis_angle(&axis, 1.234).matrix()
}

/// The symmetric stretch U = √C, a deformation gradient with right Cauchy–Green tensor C.
pub fn stretch_of(c: &Matrix3<f64>) -> Matrix3<f64> {
    let e = SymmetricEigen::new(*c);
    let s = Matrix3::from_diagonal(&e.eigenvalues.map(f64::sqrt));
    e.eigenvectors * s * e.eigenvectors.transpose()
}

/// The symmetric strain increment of unit engineering strain in Voigt slot `a`.
fn unit_strain(a: usize) -> Matrix3<f64> {
    let (i, j) = VOIGT[a];
    let mut d = Matrix3::zeros();
    if i == j {
        d[(i, i)] = 1.0;
    } else {
        d[(i, j)] = 0.5;
        d[(j, i)] = 0.5;
    }
    d
}

/// S = ∂W/∂E (Voigt, engineering shears) by central differences of `w(C)`.
pub fn fd_stress_from_energy(w: impl Fn(&Matrix3<f64>) -> f64, c: &Matrix3<f64>) -> Vector6<f64> {
    Vector6::from_fn(|a, _| {
        let d = unit_strain(a) * (2.0 * H);
        (w(&(c + d)) - w(&(c - d))) / (2.0 * H)
    })
}

/// ℂ = ∂S/∂E by central differences of `s(F)`, perturbing E and evaluating at √C.
pub fn fd_tangent(
    mut s: impl FnMut(&Matrix3<f64>) -> Vector6<f64>,
    f: &Matrix3<f64>,
) -> Matrix6<f64> {
    let e = green_lagrange(f);
    let mut t = Matrix6::zeros();
    for b in 0..6 {
        let d = unit_strain(b) * H;
        let plus = s(&stretch_of(&(Matrix3::identity() + (e + d) * 2.0)));
        let minus = s(&stretch_of(&(Matrix3::identity() + (e - d) * 2.0)));
        t.set_column(b, &((plus - minus) / (2.0 * H)));
    }
    t
}

pub fn assert_close_vec(a: &Vector6<f64>, b: &Vector6<f64>, rel: f64) {
    let err = (a - b).norm();
    assert!(
        err <= rel * a.norm().max(b.norm()) + 1e-14,
        "difference {err:e}\n{a}\n{b}"
    );
}

pub fn assert_close_mat(a: &Matrix6<f64>, b: &Matrix6<f64>, rel: f64) {
    let err = (a - b).norm();
    assert!(
        err <= rel * a.norm().max(b.norm()) + 1e-14,
        "difference {err:e}\n{a}\n{b}"
    );
}
