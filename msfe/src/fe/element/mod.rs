//! Isoparametric Lagrange elements and their Gauss rules.
//!
//! * 8-node hexahedron on ξ ∈ [−1, 1]³: N_a = ⅛ (1 + ξ ξ_a)(1 + η η_a)(1 + ζ ζ_a), nodes
//!   as FEBio orders them (the ζ = −1 face counter-clockwise seen from +ζ, then the ζ = +1
//!   face); 2 × 2 × 2 Gauss points (±1/√3, weight 1).
//! * 6-node wedge on the triangle (ξ, η ≥ 0, ξ + η ≤ 1) × ζ ∈ [−1, 1]:
//!   N_a = L_a(ξ, η)(1 − ζ)/2 for the ζ = −1 triangle (a = 0, 1, 2), L_a (1 + ζ)/2 for the
//!   ζ = +1 triangle (a = 3, 4, 5), L = (1 − ξ − η, ξ, η); the first triangle's normal points
//!   towards the second, as `atlas::volume` writes them (deep triangle, then articular);
//!   3 triangle points (⅙, ⅙), (⅔, ⅙), (⅙, ⅔) of weight ⅙ (exact for quadratics) × 2 Gauss
//!   points in ζ: 6 points, as FEBio's penta6.
//! * Faces: the bilinear quadrilateral (2 × 2 Gauss) and the linear triangle (the 3-point
//!   rule above), nodes ordered so that x,ξ × x,η points out of the element.
//!
//! Both solid rules integrate a constant-stress patch exactly (the cofactor terms of the maps
//! are of degree ≤ 3 per direction), so the elements pass the patch test.
//!
//! Hughes TJR. *The Finite Element Method*, Dover 2000, §3.5 (isoparametric hexahedra and
//! wedges); Dunavant DA. High degree efficient symmetrical Gaussian quadrature rules for the
//! triangle. *Int J Numer Meth Eng* 21:1129–1148, 1985 (the degree-2 rule).

pub mod biphasic;

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// A solid element type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ElementKind {
    Hex8,
    Wedge6,
}

/// A face type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaceKind {
    Quad4,
    Tri3,
}

/// Shape function values and natural derivatives at one integration point.
#[derive(Clone, Debug)]
pub struct ShapePoint {
    /// Weight of the point in the natural domain.
    pub weight: f64,
    /// N_a.
    pub n: Vec<f64>,
    /// ∂N_a/∂ξ (rows ξ, η, ζ for solids; ξ, η for faces, ζ zero).
    pub dn: Vec<Vector3<f64>>,
}

const HEX_SIGNS: [[f64; 3]; 8] = [
    [-1.0, -1.0, -1.0],
    [1.0, -1.0, -1.0],
    [1.0, 1.0, -1.0],
    [-1.0, 1.0, -1.0],
    [-1.0, -1.0, 1.0],
    [1.0, -1.0, 1.0],
    [1.0, 1.0, 1.0],
    [-1.0, 1.0, 1.0],
];

const G: f64 = 0.577_350_269_189_625_8; // 1/√3

const TRI_POINTS: [[f64; 2]; 3] = [
    [1.0 / 6.0, 1.0 / 6.0],
    [2.0 / 3.0, 1.0 / 6.0],
    [1.0 / 6.0, 2.0 / 3.0],
];

/// Local faces of a hexahedron, outward.
const HEX_FACES: [&[usize]; 6] = [
    &[0, 3, 2, 1],
    &[4, 5, 6, 7],
    &[0, 1, 5, 4],
    &[1, 2, 6, 5],
    &[2, 3, 7, 6],
    &[3, 0, 4, 7],
];

/// Local faces of a wedge, outward.
const WEDGE_FACES: [&[usize]; 5] = [
    &[0, 2, 1],
    &[3, 4, 5],
    &[0, 1, 4, 3],
    &[1, 2, 5, 4],
    &[2, 0, 3, 5],
];

impl ElementKind {
    /// Nodes per element.
    pub fn nodes(self) -> usize {
        match self {
            ElementKind::Hex8 => 8,
            ElementKind::Wedge6 => 6,
        }
    }

    /// Shape functions and natural derivatives at natural point `xi`.
    pub fn shape(self, xi: &Vector3<f64>) -> (Vec<f64>, Vec<Vector3<f64>>) {
        match self {
            ElementKind::Hex8 => {
                let mut n = Vec::with_capacity(8);
                let mut dn = Vec::with_capacity(8);
                for s in HEX_SIGNS {
                    let a = 1.0 + s[0] * xi.x;
                    let b = 1.0 + s[1] * xi.y;
                    let c = 1.0 + s[2] * xi.z;
                    n.push(0.125 * a * b * c);
                    dn.push(Vector3::new(
                        0.125 * s[0] * b * c,
                        0.125 * a * s[1] * c,
                        0.125 * a * b * s[2],
                    ));
                }
                (n, dn)
            }
            ElementKind::Wedge6 => {
                let l = [1.0 - xi.x - xi.y, xi.x, xi.y];
                let dl = [
                    Vector2::new(-1.0, -1.0),
                    Vector2::new(1.0, 0.0),
                    Vector2::new(0.0, 1.0),
                ];
                let mut n = Vec::with_capacity(6);
                let mut dn = Vec::with_capacity(6);
                for (h, dh) in [(0.5 * (1.0 - xi.z), -0.5), (0.5 * (1.0 + xi.z), 0.5)] {
                    for a in 0..3 {
                        n.push(l[a] * h);
                        dn.push(Vector3::new(dl[a].x * h, dl[a].y * h, l[a] * dh));
                    }
                }
                (n, dn)
            }
        }
    }

    /// The Gauss rule: natural points and weights.
    pub fn gauss_points(self) -> Vec<(Vector3<f64>, f64)> {
        match self {
            ElementKind::Hex8 => HEX_SIGNS
                .iter()
                .map(|s| (Vector3::new(s[0] * G, s[1] * G, s[2] * G), 1.0))
                .collect(),
            ElementKind::Wedge6 => [-G, G]
                .iter()
                .flat_map(|&z| {
                    TRI_POINTS
                        .iter()
                        .map(move |t| (Vector3::new(t[0], t[1], z), 1.0 / 6.0))
                })
                .collect(),
        }
    }

    /// Shape data at every Gauss point.
    pub fn rule(self) -> Vec<ShapePoint> {
        self.gauss_points()
            .into_iter()
            .map(|(xi, weight)| {
                let (n, dn) = self.shape(&xi);
                ShapePoint { weight, n, dn }
            })
            .collect()
    }

    /// The element's faces as local node lists, each ordered with its normal outward.
    pub fn faces(self) -> &'static [&'static [usize]] {
        match self {
            ElementKind::Hex8 => &HEX_FACES,
            ElementKind::Wedge6 => &WEDGE_FACES,
        }
    }
}

impl FaceKind {
    /// The face type with `n` nodes.
    pub fn of_nodes(n: usize) -> Option<FaceKind> {
        match n {
            4 => Some(FaceKind::Quad4),
            3 => Some(FaceKind::Tri3),
            _ => None,
        }
    }

    /// Nodes per face.
    pub fn nodes(self) -> usize {
        match self {
            FaceKind::Quad4 => 4,
            FaceKind::Tri3 => 3,
        }
    }

    /// Shape data at every Gauss point of the face (derivatives in ξ, η; ζ entry zero).
    pub fn rule(self) -> Vec<ShapePoint> {
        match self {
            FaceKind::Quad4 => {
                let signs = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
                signs
                    .iter()
                    .map(|g| {
                        let (x, y) = (g[0] * G, g[1] * G);
                        let n = signs
                            .iter()
                            .map(|s| 0.25 * (1.0 + s[0] * x) * (1.0 + s[1] * y))
                            .collect();
                        let dn = signs
                            .iter()
                            .map(|s| {
                                Vector3::new(
                                    0.25 * s[0] * (1.0 + s[1] * y),
                                    0.25 * (1.0 + s[0] * x) * s[1],
                                    0.0,
                                )
                            })
                            .collect();
                        ShapePoint { weight: 1.0, n, dn }
                    })
                    .collect()
            }
            FaceKind::Tri3 => TRI_POINTS
                .iter()
                .map(|t| ShapePoint {
                    weight: 1.0 / 6.0,
                    n: vec![1.0 - t[0] - t[1], t[0], t[1]],
                    dn: vec![
                        Vector3::new(-1.0, -1.0, 0.0),
                        Vector3::new(1.0, 0.0, 0.0),
                        Vector3::new(0.0, 1.0, 0.0),
                    ],
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partition_of_unity_and_derivatives() {
        for kind in [ElementKind::Hex8, ElementKind::Wedge6] {
            let xi = Vector3::new(0.21, 0.33, -0.4);
            let (n, dn) = kind.shape(&xi);
            assert!((n.iter().sum::<f64>() - 1.0).abs() < 1e-15);
            assert!(dn.iter().sum::<Vector3<f64>>().norm() < 1e-15);
            // Central differences of N (quadratic at most per direction: exact to round-off).
            let h = 1e-6;
            for d in 0..3 {
                let mut e = Vector3::zeros();
                e[d] = h;
                let (np, _) = kind.shape(&(xi + e));
                let (nm, _) = kind.shape(&(xi - e));
                for a in 0..n.len() {
                    assert!(((np[a] - nm[a]) / (2.0 * h) - dn[a][d]).abs() < 1e-9);
                }
            }
            let volume: f64 = kind.gauss_points().iter().map(|g| g.1).sum();
            let expected = if kind == ElementKind::Hex8 { 8.0 } else { 1.0 };
            assert!((volume - expected).abs() < 1e-14);
        }
        for face in [FaceKind::Quad4, FaceKind::Tri3] {
            for p in face.rule() {
                assert!((p.n.iter().sum::<f64>() - 1.0).abs() < 1e-15);
            }
        }
    }

    #[test]
    fn wedge_rule_integrates_quadratics() {
        // ∫ ξ² over the triangle = 1/12, × 2 for ζ; ∫ ζ² over [−1, 1] = 2/3, × ½.
        let rule = ElementKind::Wedge6.gauss_points();
        let i_xx: f64 = rule.iter().map(|(x, w)| w * x.x * x.x).sum();
        let i_zz: f64 = rule.iter().map(|(x, w)| w * x.z * x.z).sum();
        let i_xy: f64 = rule.iter().map(|(x, w)| w * x.x * x.y).sum();
        assert!((i_xx - 2.0 / 12.0).abs() < 1e-15);
        assert!((i_xy - 2.0 / 24.0).abs() < 1e-15);
        assert!((i_zz - 1.0 / 3.0).abs() < 1e-15);
    }
}
