//! Knee dimensions measured from the cartilage surfaces, each in a landmark frame computed
//! from the geometry ([`crate::landmarks`]): x lateral for a right knee (a left knee is
//! mirrored), y anterior, z superior.
//!
//! * Tibial plateau, in the plateau frame: mediolateral width = extent of the tibial
//!   cartilage along x; medial and lateral anteroposterior depths = extents along y of the
//!   cartilage on each side of the mid-plane between the two plateau centroids.
//! * Femoral condyles, in the entry's axes (so that they depend on the femur alone; with a
//!   plateau frame given, in the condylar frame on it): mediolateral width = extent of
//!   the femoral cartilage along x below its centroid (the condyles, without the trochlea
//!   above); medial and lateral depths likewise per side along y.
//! * Mean cartilage thickness: mean distance from each cartilage vertex to the nearest bone
//!   vertex (the sheets are articular surfaces, the bone lies beneath).

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::mesh::TriMesh;
use crate::{AtlasError, Result};

/// Which knee.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Right,
    Left,
}

impl Side {
    /// The suffix of this side's bodies, joints and muscles in OpenSim models.
    pub fn suffix(self) -> &'static str {
        match self {
            Side::Right => "_r",
            Side::Left => "_l",
        }
    }
}

/// Named dimensions [mm], by the names users give in `--dims` files.
pub type Dimensions = BTreeMap<String, f64>;

/// Dimension names.
pub const TIBIAL_WIDTH: &str = "tibial_plateau_width_mm";
pub const TIBIAL_MEDIAL_AP: &str = "tibial_medial_ap_mm";
pub const TIBIAL_LATERAL_AP: &str = "tibial_lateral_ap_mm";
pub const FEMORAL_WIDTH: &str = "femoral_condyle_width_mm";
pub const FEMORAL_MEDIAL_AP: &str = "femoral_medial_ap_mm";
pub const FEMORAL_LATERAL_AP: &str = "femoral_lateral_ap_mm";
pub const TIBIAL_THICKNESS: &str = "tibial_cartilage_thickness_mm";
pub const FEMORAL_THICKNESS: &str = "femoral_cartilage_thickness_mm";

/// Every knee dimension, in the order reports list them: what a subject file, a `--dims` file
/// and the parametric knee accept.
pub const ALL: [&str; 8] = [
    TIBIAL_WIDTH,
    TIBIAL_MEDIAL_AP,
    TIBIAL_LATERAL_AP,
    FEMORAL_WIDTH,
    FEMORAL_MEDIAL_AP,
    FEMORAL_LATERAL_AP,
    TIBIAL_THICKNESS,
    FEMORAL_THICKNESS,
];

fn lateral_sign(side: Side) -> f64 {
    match side {
        Side::Right => 1.0,
        Side::Left => -1.0,
    }
}

fn extent(points: &[Vector3<f64>], axis: usize) -> f64 {
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
            (l.min(p[axis]), h.max(p[axis]))
        });
    (hi - lo).max(0.0)
}

fn centroid(points: &[Vector3<f64>]) -> Vector3<f64> {
    points.iter().sum::<Vector3<f64>>() / points.len().max(1) as f64
}

/// Splits points into (medial, lateral) at x = `mid` for the given side.
fn split(points: &[Vector3<f64>], mid: f64, side: Side) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let s = lateral_sign(side);
    points.iter().partition(|p| s * (p.x - mid) < 0.0)
}

/// Mean distance [m] from each vertex of `sheet` to the nearest vertex of `bone` (NaN when
/// either is empty).
pub fn mean_nearest_distance(sheet: &TriMesh, bone: &TriMesh) -> f64 {
    let d = nearest_distances(sheet, bone);
    if d.is_empty() || bone.vertices.is_empty() {
        return f64::NAN;
    }
    d.iter().sum::<f64>() / d.len() as f64
}

/// For each vertex of `sheet`, the nearest vertex of `bone` and its distance [m], through a
/// uniform grid of 2 mm cells over the bone (searched outwards until the nearest is certain).
pub fn nearest_vertices(sheet: &TriMesh, bone: &TriMesh) -> Vec<(usize, f64)> {
    use std::collections::HashMap;
    const CELL: f64 = 0.002;
    if bone.vertices.is_empty() {
        return vec![(0, f64::NAN); sheet.vertices.len()];
    }
    let key = |p: &Vector3<f64>| {
        (
            (p.x / CELL).floor() as i64,
            (p.y / CELL).floor() as i64,
            (p.z / CELL).floor() as i64,
        )
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
    for (i, q) in bone.vertices.iter().enumerate() {
        grid.entry(key(q)).or_default().push(i);
    }
    let nearest = |p: &Vector3<f64>| -> (usize, f64) {
        let (cx, cy, cz) = key(p);
        let mut best = f64::INFINITY;
        let mut which = 0;
        for r in 0i64.. {
            // Every point outside the rings searched so far is at least (r − 1)·CELL away.
            if best.is_finite() && ((r - 1) as f64) * CELL > best {
                break;
            }
            if r > 500 {
                break;
            }
            for dx in -r..=r {
                for dy in -r..=r {
                    for dz in -r..=r {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != r {
                            continue;
                        }
                        if let Some(v) = grid.get(&(cx + dx, cy + dy, cz + dz)) {
                            for &i in v {
                                let d = (p - bone.vertices[i]).norm();
                                if d < best {
                                    best = d;
                                    which = i;
                                }
                            }
                        }
                    }
                }
            }
        }
        (which, best)
    };
    sheet.vertices.iter().map(nearest).collect()
}

/// For each vertex of `sheet`, the distance [m] to the nearest vertex of `bone`: the local
/// cartilage thickness of an articular sheet over its bone.
pub fn nearest_distances(sheet: &TriMesh, bone: &TriMesh) -> Vec<f64> {
    nearest_vertices(sheet, bone)
        .into_iter()
        .map(|(_, d)| d)
        .collect()
}

/// Tibial plateau dimensions [mm] from the tibial cartilage (and thickness when the bone is
/// given).
pub fn tibial(cartilage: &TriMesh, bone: Option<&TriMesh>, side: Side) -> Result<Dimensions> {
    if cartilage.vertices.len() < 10 {
        return Err(AtlasError::BadMesh {
            name: "tibial cartilage".into(),
            message: "too few vertices to measure".into(),
        });
    }
    let frame = crate::landmarks::tibial_plateau(cartilage, bone, side)?.frame;
    let local: Vec<Vector3<f64>> = cartilage.vertices.iter().map(|p| frame.local(p)).collect();
    let v = &local;
    let mid = centroid(v).x;
    let (med, lat) = split(v, mid, side);
    if med.is_empty() || lat.is_empty() {
        return Err(AtlasError::BadMesh {
            name: "tibial cartilage".into(),
            message: "does not span both plateaus".into(),
        });
    }
    // Mid-plane between the plateau centroids.
    let mid = 0.5 * (centroid(&med).x + centroid(&lat).x);
    let (med, lat) = split(v, mid, side);
    let mut d = Dimensions::new();
    d.insert(TIBIAL_WIDTH.into(), 1e3 * extent(v, 0));
    d.insert(TIBIAL_MEDIAL_AP.into(), 1e3 * extent(&med, 1));
    d.insert(TIBIAL_LATERAL_AP.into(), 1e3 * extent(&lat, 1));
    if let Some(b) = bone {
        d.insert(
            TIBIAL_THICKNESS.into(),
            1e3 * mean_nearest_distance(cartilage, b),
        );
    }
    Ok(d)
}

/// Femoral condyle dimensions [mm] from the femoral cartilage, in the condylar frame built on
/// the tibial plateau frame `plateau` when given.
pub fn femoral(
    cartilage: &TriMesh,
    bone: Option<&TriMesh>,
    plateau: Option<&crate::landmarks::Frame>,
    side: Side,
) -> Result<Dimensions> {
    if cartilage.vertices.len() < 10 {
        return Err(AtlasError::BadMesh {
            name: "femoral cartilage".into(),
            message: "too few vertices to measure".into(),
        });
    }
    // With a plateau frame, the condylar frame on it; without, the entry's own axes (the
    // femur's dimensions then depend on the femur alone).
    let frame = match plateau {
        Some(p) => crate::landmarks::femoral_condyles(cartilage, Some(p), side)?.frame(Some(p)),
        None => crate::landmarks::Frame {
            origin: [0.0; 3],
            x: [1.0, 0.0, 0.0],
            y: [0.0, 1.0, 0.0],
            z: [0.0, 0.0, 1.0],
        },
    };
    let local: Vec<Vector3<f64>> = cartilage.vertices.iter().map(|p| frame.local(p)).collect();
    let c = centroid(&local);
    let condyles: Vec<Vector3<f64>> = local.iter().filter(|p| p.z < c.z).copied().collect();
    if condyles.len() < 10 {
        return Err(AtlasError::BadMesh {
            name: "femoral cartilage".into(),
            message: "too few condylar vertices to measure".into(),
        });
    }
    let mid = centroid(&condyles).x;
    let (med, lat) = split(&condyles, mid, side);
    let mut d = Dimensions::new();
    d.insert(FEMORAL_WIDTH.into(), 1e3 * extent(&condyles, 0));
    d.insert(FEMORAL_MEDIAL_AP.into(), 1e3 * extent(&med, 1));
    d.insert(FEMORAL_LATERAL_AP.into(), 1e3 * extent(&lat, 1));
    if let Some(b) = bone {
        d.insert(
            FEMORAL_THICKNESS.into(),
            1e3 * mean_nearest_distance(cartilage, b),
        );
    }
    Ok(d)
}

/// Plausible ranges [mm] of adult knee dimensions, for import checks (a unit or frame mistake
/// lands far outside). Each range spans the female mean − 4 SD to the male mean + 4 SD of
/// published morphometry, rounded outwards. Bone dimensions bound the cartilage extents
/// measured here from above; the lower bounds come from articular-surface measures.
///
/// * Tibial plateau width 50–90: proximal tibia ML at the resection level 67.3 ± 3.2 (F),
///   76.0 ± 3.0 (M) mm, MRI of 200 knees (J Orthop Surg Res 2021,
///   doi:10.1186/s13018-021-02708-8).
/// * Tibial medial AP 20–67 and lateral AP 15–63: articular medial/lateral plateau AP
///   49 ± 3.8 / 45 ± 5.0 (F), 55 ± 3.0 / 49.5 ± 3.4 (M) mm on CT of 42 cadaver knees
///   (J Bone Joint Surg Br 92-B Supp IV, doi:10.1302/0301-620X.92BSUPP_IV.0920536a); dry-bone articular condyles 38.9 ± 4.5
///   and 32.7 ± 4.4 mm (Hema N, Mittal A, Kamath VG, Biomedicine (India), 200 tibiae).
/// * Femoral condyle width 50–90: distal femur ML 64.5 ± 3.1 (F), 74.9 ± 3.5 (M) mm (Hussain
///   et al., BioMed Res Int 2013:175056); 67.3 ± 3.7 / 74.9 ± 3.2 mm (the 2021 MRI study above).
/// * Femoral medial/lateral AP 40–78: distal femur AP 54.8 ± 3.3 (F, the 2021 MRI study) to
///   64.0 ± 3.4 (M, Hussain 2013) mm.
/// * Cartilage thickness 0.5–5: knee regional means about 1.7–2.6 mm in cadaver knees
///   (Shepherd & Seedhom, Ann Rheum Dis 58:27–34, 1999), bracketed widely.
pub fn physiological_range(name: &str) -> Option<(f64, f64)> {
    Some(match name {
        TIBIAL_WIDTH => (50.0, 90.0),
        TIBIAL_MEDIAL_AP => (20.0, 67.0),
        TIBIAL_LATERAL_AP => (15.0, 63.0),
        FEMORAL_WIDTH => (50.0, 90.0),
        FEMORAL_MEDIAL_AP | FEMORAL_LATERAL_AP => (40.0, 78.0),
        TIBIAL_THICKNESS | FEMORAL_THICKNESS => (0.5, 5.0),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two flat rectangular "plateaus" of the given size, side by side along x, centred on y = 0.
    fn plateaus(w_each: f64, gap: f64, ap_med: f64, ap_lat: f64) -> TriMesh {
        let mut m = TriMesh::default();
        let mut add = |x0: f64, ap: f64| {
            let n = 6;
            let base = m.vertices.len() as u32;
            for i in 0..n {
                for j in 0..n {
                    m.vertices.push(Vector3::new(
                        x0 + w_each * i as f64 / (n - 1) as f64,
                        ap * (j as f64 / (n - 1) as f64 - 0.5),
                        0.0,
                    ));
                }
            }
            for i in 0..n - 1 {
                for j in 0..n - 1 {
                    let a = base + (i * n + j) as u32;
                    m.triangles.push([a, a + n as u32, a + n as u32 + 1]);
                    m.triangles.push([a, a + n as u32 + 1, a + 1]);
                }
            }
        };
        // Right knee: medial at −x.
        add(-w_each - gap / 2.0, ap_med);
        add(gap / 2.0, ap_lat);
        m
    }

    #[test]
    fn plateau_dimensions_of_two_rectangles() {
        let m = plateaus(0.03, 0.01, 0.05, 0.045);
        let d = tibial(&m, None, Side::Right).unwrap();
        // Exact extents of the sampled rectangles (round-off only).
        assert!((d[TIBIAL_WIDTH] - 70.0).abs() < 1e-9);
        assert!(
            (d[TIBIAL_MEDIAL_AP] - 50.0).abs() < 1e-9 && (d[TIBIAL_LATERAL_AP] - 45.0).abs() < 1e-9
        );
        // A left knee mirrors medial and lateral.
        let l = tibial(&m, None, Side::Left).unwrap();
        assert!((l[TIBIAL_MEDIAL_AP] - 45.0).abs() < 1e-9);
    }

    #[test]
    fn thickness_is_the_distance_to_the_bone_beneath() {
        let m = plateaus(0.03, 0.01, 0.05, 0.05);
        let mut bone = m.clone();
        for v in bone.vertices.iter_mut() {
            v.z -= 0.002;
        }
        let d = tibial(&m, Some(&bone), Side::Right).unwrap();
        assert!((d[TIBIAL_THICKNESS] - 2.0).abs() < 1e-9);
    }

    #[test]
    fn too_small_surfaces_are_refused() {
        let m = TriMesh {
            vertices: vec![Vector3::zeros(); 3],
            triangles: vec![[0, 1, 2]],
        };
        assert!(tibial(&m, None, Side::Right).is_err());
        assert!(femoral(&m, None, None, Side::Right).is_err());
    }
}
