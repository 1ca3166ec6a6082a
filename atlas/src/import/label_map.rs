//! A segmented MRI knee: a NRRD label map whose labels follow pymskt's convention (1 femoral
//! cartilage, 2 medial and 3 lateral tibial cartilage, 4 patellar cartilage, 5 femur,
//! 6 tibia, 7 patella, 9 lateral and 10 medial meniscus). Each structure's surface is
//! extracted by surface nets, smoothed, and moved from the scan's left-posterior-superior
//! space (mm) into the knee's anatomical frame (x lateral, y anterior, z superior; m).
//! Voxels that meet only along an edge leave non-manifold edges; up to 2 per 1000 edges are
//! accepted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use crate::dimensions::Side;
use crate::io::nrrd::{read_nrrd, LabelMap};
use crate::mesh::TriMesh;
use crate::surface::{surface_nets, taubin_smooth};
use crate::{AtlasError, Result};

/// (structure, labels).
pub const LABELS: [(&str, &[u16]); 8] = [
    ("femoral_cartilage", &[1]),
    ("tibial_cartilage", &[2, 3]),
    ("patellar_cartilage", &[4]),
    ("femur", &[5]),
    ("tibia", &[6]),
    ("patella", &[7]),
    ("lateral_meniscus", &[9]),
    ("medial_meniscus", &[10]),
];

/// The label map in a knee folder: a `*-label.nrrd` file in the folder or its `data/`.
pub fn find(dir: &Path) -> Option<PathBuf> {
    [dir.to_path_buf(), dir.join("data")].iter().find_map(|d| {
        std::fs::read_dir(d)
            .ok()?
            .flatten()
            .map(|e| e.path())
            .find(|p| p.to_string_lossy().ends_with("-label.nrrd"))
    })
}

/// Anatomical frame from LPS for a knee side: lateral is −x for a right knee (+x left),
/// anterior is −y, superior is +z.
fn to_anatomical(p: &Vector3<f64>, side: Side) -> Vector3<f64> {
    let lat = match side {
        Side::Right => -p.x,
        Side::Left => p.x,
    };
    Vector3::new(lat, -p.y, p.z) * 1e-3
}

/// Surfaces of every labelled structure present, in metres in the anatomical frame.
pub fn structures(path: &Path, side: Side) -> Result<BTreeMap<String, TriMesh>> {
    let map: LabelMap = read_nrrd(path)?;
    if !map.space.is_empty() && map.space != "left-posterior-superior" {
        return Err(AtlasError::format(
            path,
            format!(
                "space '{}': only left-posterior-superior scans are supported",
                map.space
            ),
        ));
    }
    let mut out = BTreeMap::new();
    for (name, labels) in LABELS {
        if let Some(mut m) = surface_nets(&map, labels) {
            taubin_smooth(&mut m, 10);
            let mut m = TriMesh {
                vertices: m.vertices.iter().map(|p| to_anatomical(p, side)).collect(),
                triangles: m.triangles,
            };
            // x ↦ −x and y ↦ −y together keep the handedness; a left knee mirrors once.
            if m.signed_volume() < 0.0 {
                for t in m.triangles.iter_mut() {
                    t.swap(1, 2);
                }
            }
            // Surface nets leave a non-manifold edge where two voxels meet only along an
            // edge; a few per thousand are accepted (and counted), more mean a broken mask.
            let e = m.edges();
            if e.misoriented > 0 || e.non_manifold * 1000 > 3 * m.triangles.len() {
                return Err(AtlasError::BadMesh {
                    name: name.to_string(),
                    message: format!(
                        "{} non-manifold and {} misoriented edges in {} triangles",
                        e.non_manifold,
                        e.misoriented,
                        m.triangles.len()
                    ),
                });
            }
            out.insert(name.to_string(), m);
        }
    }
    Ok(out)
}
