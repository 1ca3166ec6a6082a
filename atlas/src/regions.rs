//! Cartilage regions: each triangle of a cartilage surface assigned to a named region by a
//! scheme that is data (TOML), so users can define their own.
//!
//! A rule names a structure, an optional side (medial/lateral of the mid-plane between the
//! structure's two halves, as in [`crate::dimensions`]) and a band of the structure's
//! normalised anteroposterior position u = (y − y_min)/(y_max − y_min) ∈ [0, 1] (0 posterior,
//! 1 anterior), tested at the triangle's centroid; the first matching rule wins. The default
//! scheme splits the tibial and femoral cartilage into medial/lateral × posterior/central/
//! anterior thirds and the patellar cartilage into medial and lateral facets.

use serde::{Deserialize, Serialize};

use crate::dimensions::Side;
use crate::mesh::TriMesh;
use crate::{AtlasError, Result};

/// Which side of the mid-plane a rule takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Half {
    Medial,
    Lateral,
}

/// One rule of a scheme.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RegionRule {
    pub name: String,
    pub structure: String,
    #[serde(default)]
    pub half: Option<Half>,
    /// Band of normalised anteroposterior position [-], default [0, 1].
    #[serde(default = "full")]
    pub ap: [f64; 2],
}

fn full() -> [f64; 2] {
    [0.0, 1.0]
}

/// A region scheme.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RegionScheme {
    pub region: Vec<RegionRule>,
}

/// The default scheme.
pub const DEFAULT_SCHEME: &str = include_str!("default_regions.toml");

impl RegionScheme {
    pub fn default_scheme() -> RegionScheme {
        toml::from_str(DEFAULT_SCHEME).unwrap_or(RegionScheme { region: Vec::new() })
    }

    pub fn parse(text: &str, origin: &str) -> Result<RegionScheme> {
        let s: RegionScheme =
            toml::from_str(text).map_err(|e| AtlasError::format(origin, e.to_string()))?;
        for r in &s.region {
            if !(0.0..=1.0).contains(&r.ap[0])
                || !(0.0..=1.0).contains(&r.ap[1])
                || r.ap[0] > r.ap[1]
            {
                return Err(AtlasError::format(
                    origin,
                    format!(
                        "region '{}': ap band {:?} must lie in [0, 1] and increase",
                        r.name, r.ap
                    ),
                ));
            }
        }
        Ok(s)
    }

    /// The region of every triangle of `mesh` (a `structure` of a `side` knee), `None` where
    /// no rule matches.
    pub fn assign(&self, structure: &str, mesh: &TriMesh, side: Side) -> Vec<Option<usize>> {
        let rules: Vec<(usize, &RegionRule)> = self
            .region
            .iter()
            .enumerate()
            .filter(|(_, r)| r.structure == structure)
            .collect();
        let (lo, hi) = mesh.bounds();
        let span = (hi.y - lo.y).max(1e-12);
        // Mid-plane between the centroids of the two halves of the structure.
        let cx = mesh.vertices.iter().map(|v| v.x).sum::<f64>() / mesh.vertices.len().max(1) as f64;
        let (mut a, mut na, mut b, mut nb) = (0.0, 0, 0.0, 0);
        for v in &mesh.vertices {
            if v.x < cx {
                a += v.x;
                na += 1;
            } else {
                b += v.x;
                nb += 1;
            }
        }
        let mid = if na > 0 && nb > 0 {
            0.5 * (a / na as f64 + b / nb as f64)
        } else {
            cx
        };
        let lateral_sign = if side == Side::Right { 1.0 } else { -1.0 };
        mesh.triangles
            .iter()
            .map(|t| {
                let c = (mesh.vertices[t[0] as usize]
                    + mesh.vertices[t[1] as usize]
                    + mesh.vertices[t[2] as usize])
                    / 3.0;
                let u = (c.y - lo.y) / span;
                let half = if lateral_sign * (c.x - mid) >= 0.0 {
                    Half::Lateral
                } else {
                    Half::Medial
                };
                rules
                    .iter()
                    .find(|(_, r)| r.half.is_none_or(|h| h == half) && u >= r.ap[0] && u <= r.ap[1])
                    .map(|(i, _)| *i)
            })
            .collect()
    }

    /// Area of each region of the scheme on `mesh` [m²].
    pub fn areas(&self, structure: &str, mesh: &TriMesh, side: Side) -> Vec<(String, f64)> {
        let labels = self.assign(structure, mesh, side);
        let mut area = vec![0.0; self.region.len()];
        for (t, l) in mesh.triangles.iter().zip(&labels) {
            if let Some(i) = l {
                let (p, q, r) = (
                    mesh.vertices[t[0] as usize],
                    mesh.vertices[t[1] as usize],
                    mesh.vertices[t[2] as usize],
                );
                area[*i] += 0.5 * (q - p).cross(&(r - p)).norm();
            }
        }
        self.region
            .iter()
            .zip(area)
            .filter(|(r, _)| r.structure == structure)
            .map(|(r, a)| (r.name.clone(), a))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn sheet() -> TriMesh {
        // A flat 40 × 30 mm sheet, 10 × 10 cells.
        let n = 11;
        let mut m = TriMesh::default();
        for j in 0..n {
            for i in 0..n {
                m.vertices.push(Vector3::new(
                    -0.02 + 0.04 * i as f64 / 10.0,
                    0.03 * j as f64 / 10.0,
                    0.0,
                ));
            }
        }
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let a = (j * n + i) as u32;
                m.triangles.push([a, a + 1, a + n as u32 + 1]);
                m.triangles.push([a, a + n as u32 + 1, a + n as u32]);
            }
        }
        m
    }

    #[test]
    fn default_regions_cover_the_surface() {
        let s = RegionScheme::default_scheme();
        assert!(s.region.len() >= 14);
        let m = sheet();
        let areas = s.areas("tibial_cartilage", &m, Side::Right);
        assert_eq!(areas.len(), 6);
        let total: f64 = areas.iter().map(|a| a.1).sum();
        // The regions partition the surface: their areas sum to its area (round-off only).
        assert!((total - m.area()).abs() < 1e-15, "{total} vs {}", m.area());
        // Mirror halves of a symmetric sheet have equal areas.
        let med: f64 = areas
            .iter()
            .filter(|a| a.0.contains("medial"))
            .map(|a| a.1)
            .sum();
        assert!((med - 0.5 * total).abs() < 1e-12);
    }

    #[test]
    fn bad_schemes_are_refused() {
        let e = RegionScheme::parse(
            "[[region]]\nname = \"x\"\nstructure = \"tibial_cartilage\"\nap = [0.8, 0.2]\n",
            "mine.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("mine.toml") && e.contains("'x'"), "{e}");
    }
}
