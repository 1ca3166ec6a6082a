//! Atlas entries, the atlas index, selection by dimensions and scaling.
//!
//! An entry is a directory holding `entry.toml` (id, side, source, units of the stored
//! meshes, the structures present and the dimensions measured from them) and one binary STL
//! per structure, in metres in the knee's anatomical frame. The atlas is a directory of
//! entries with `atlas.toml` indexing them.
//!
//! Selection: the entry minimising d = √(Σₖ wₖ ((xₖ − yₖ)/σₖ)²) over the dimensions the
//! subject gives, σₖ the spread of dimension k across the atlas (ties go to the first id in
//! order). Scaling: anisotropic along the anatomical axes, s_x from the widths and s_y from
//! the depths (each the mean ratio over the tibial and femoral values given), s_z = √(s_x s_y).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dimensions::{self, Dimensions, Side};
use crate::mesh::TriMesh;
use crate::{AtlasError, Result};

/// Version of the entry and index files.
pub const SCHEMA_VERSION: u32 = 1;

/// The manifest of one entry.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EntryManifest {
    pub schema_version: u32,
    pub id: String,
    pub side: Side,
    /// Where the geometry came from.
    pub source: String,
    /// Structures present, each with its mesh file (relative to the entry directory).
    pub structures: BTreeMap<String, String>,
    pub dimensions: Dimensions,
}

/// The atlas index.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct AtlasIndex {
    pub schema_version: u32,
    pub entries: Vec<EntryManifest>,
}

/// Structure names.
pub const STRUCTURES: [&str; 6] = [
    "femur",
    "tibia",
    "patella",
    "femoral_cartilage",
    "tibial_cartilage",
    "patellar_cartilage",
];

/// Measures an entry's dimensions from its meshes.
pub fn measure(meshes: &BTreeMap<String, TriMesh>, side: Side) -> Result<Dimensions> {
    let need = |s: &str| {
        meshes.get(s).ok_or_else(|| AtlasError::BadMesh {
            name: s.to_string(),
            message: "missing: dimensions need it".into(),
        })
    };
    let mut d = dimensions::tibial(need("tibial_cartilage")?, meshes.get("tibia"), side)?;
    d.extend(dimensions::femoral(
        need("femoral_cartilage")?,
        meshes.get("femur"),
        side,
    )?);
    for (k, v) in &d {
        if let Some((lo, hi)) = dimensions::physiological_range(k) {
            if !(lo..=hi).contains(v) {
                return Err(AtlasError::BadMesh {
                    name: k.clone(),
                    message: format!(
                        "{v:.1} mm lies outside the plausible {lo}–{hi} mm (units or frame wrong?)"
                    ),
                });
            }
        }
    }
    Ok(d)
}

/// Writes an entry directory under `atlas` and returns its manifest.
pub fn write_entry(
    atlas: &Path,
    id: &str,
    side: Side,
    source: &str,
    meshes: &BTreeMap<String, TriMesh>,
) -> Result<EntryManifest> {
    let dir = atlas.join(id);
    std::fs::create_dir_all(&dir).map_err(|e| AtlasError::io(&dir, e))?;
    let mut structures = BTreeMap::new();
    for (name, m) in meshes {
        let file = format!("{name}.stl");
        crate::io::stl::write_stl(&dir.join(&file), m)?;
        structures.insert(name.clone(), file);
    }
    let manifest = EntryManifest {
        schema_version: SCHEMA_VERSION,
        id: id.to_string(),
        side,
        source: source.to_string(),
        structures,
        dimensions: measure(meshes, side)?,
    };
    let text =
        toml::to_string_pretty(&manifest).map_err(|e| AtlasError::format(&dir, e.to_string()))?;
    std::fs::write(dir.join("entry.toml"), text)
        .map_err(|e| AtlasError::io(dir.join("entry.toml"), e))?;
    Ok(manifest)
}

/// Reads an atlas index.
pub fn read_index(atlas: &Path) -> Result<AtlasIndex> {
    let p = atlas.join("atlas.toml");
    let text = std::fs::read_to_string(&p).map_err(|e| AtlasError::io(&p, e))?;
    toml::from_str(&text).map_err(|e| AtlasError::format(&p, e.to_string()))
}

/// Writes an atlas index.
pub fn write_index(atlas: &Path, index: &AtlasIndex) -> Result<PathBuf> {
    let p = atlas.join("atlas.toml");
    let text = toml::to_string_pretty(index).map_err(|e| AtlasError::format(&p, e.to_string()))?;
    std::fs::write(&p, text).map_err(|e| AtlasError::io(&p, e))?;
    Ok(p)
}

/// A mesh scaled by `scale` along the anatomical axes about the point `about` [m].
pub fn scale_mesh(mesh: &TriMesh, scale: [f64; 3], about: &nalgebra::Vector3<f64>) -> TriMesh {
    let s = nalgebra::Vector3::from(scale);
    TriMesh {
        vertices: mesh
            .vertices
            .iter()
            .map(|v| about + (v - about).component_mul(&s))
            .collect(),
        triangles: mesh.triangles.clone(),
    }
}

/// Result of a selection.
#[derive(Clone, Debug, Serialize)]
pub struct Selection {
    pub entry: String,
    pub distance: f64,
    /// Scale factors along x (mediolateral), y (anteroposterior), z (superior).
    pub scale: [f64; 3],
    /// Scaled entry dimension minus the subject's [mm].
    pub residual_mm: Dimensions,
}

/// Selects and scales the nearest entry for the subject's dimensions (`weights` by name,
/// default 1).
pub fn select(
    index: &AtlasIndex,
    subject: &Dimensions,
    weights: &BTreeMap<String, f64>,
) -> Result<Selection> {
    if index.entries.is_empty() {
        return Err(AtlasError::format("atlas.toml", "the atlas has no entries"));
    }
    for k in subject.keys() {
        if !index.entries.iter().any(|e| e.dimensions.contains_key(k)) {
            return Err(AtlasError::format(
                "dims",
                format!(
                    "unknown dimension '{k}' (the atlas measures {})",
                    index.entries[0]
                        .dimensions
                        .keys()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
    }
    let spread = |k: &str| {
        let v: Vec<f64> = index
            .entries
            .iter()
            .filter_map(|e| e.dimensions.get(k).copied())
            .collect();
        let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
        let s = (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len().max(1) as f64).sqrt();
        if s > 1e-9 {
            s
        } else {
            1.0
        }
    };
    let sigmas: BTreeMap<&String, f64> = subject.keys().map(|k| (k, spread(k))).collect();
    let mut entries: Vec<&EntryManifest> = index.entries.iter().collect();
    entries.sort_by(|a, b| a.id.cmp(&b.id));
    let mut best: Option<(&EntryManifest, f64)> = None;
    for e in entries {
        let d2: f64 = subject
            .iter()
            .filter_map(|(k, y)| {
                e.dimensions
                    .get(k)
                    .map(|x| weights.get(k).copied().unwrap_or(1.0) * ((x - y) / sigmas[k]).powi(2))
            })
            .sum();
        if best.is_none_or(|(_, b)| d2 < b) {
            best = Some((e, d2));
        }
    }
    let (e, d2) = best.ok_or_else(|| AtlasError::format("atlas.toml", "no entry"))?;
    let ratio = |names: &[&str]| {
        let r: Vec<f64> = names
            .iter()
            .filter_map(|k| Some(subject.get(*k)? / e.dimensions.get(*k)?))
            .collect();
        if r.is_empty() {
            1.0
        } else {
            r.iter().sum::<f64>() / r.len() as f64
        }
    };
    let sx = ratio(&[dimensions::TIBIAL_WIDTH, dimensions::FEMORAL_WIDTH]);
    let sy = ratio(&[
        dimensions::TIBIAL_MEDIAL_AP,
        dimensions::TIBIAL_LATERAL_AP,
        dimensions::FEMORAL_MEDIAL_AP,
        dimensions::FEMORAL_LATERAL_AP,
    ]);
    let sz = (sx * sy).sqrt();
    let residual_mm = subject
        .iter()
        .filter_map(|(k, y)| {
            let x = e.dimensions.get(k)?;
            let s = if k.contains("width") {
                sx
            } else if k.contains("_ap_") {
                sy
            } else {
                sz
            };
            Some((k.clone(), x * s - y))
        })
        .collect();
    Ok(Selection {
        entry: e.id.clone(),
        distance: d2.sqrt(),
        scale: [sx, sy, sz],
        residual_mm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(id: &str, w: f64, ap: f64) -> EntryManifest {
        let mut d = Dimensions::new();
        d.insert(dimensions::TIBIAL_WIDTH.into(), w);
        d.insert(dimensions::TIBIAL_MEDIAL_AP.into(), ap);
        EntryManifest {
            schema_version: 1,
            id: id.into(),
            side: Side::Right,
            source: "test".into(),
            structures: BTreeMap::new(),
            dimensions: d,
        }
    }

    #[test]
    fn nearest_entry_and_its_scale() {
        let index = AtlasIndex {
            schema_version: 1,
            entries: vec![
                entry("b", 80.0, 50.0),
                entry("a", 70.0, 45.0),
                entry("c", 75.0, 48.0),
            ],
        };
        let mut s = Dimensions::new();
        s.insert(dimensions::TIBIAL_WIDTH.into(), 71.0);
        s.insert(dimensions::TIBIAL_MEDIAL_AP.into(), 45.0);
        let sel = select(&index, &s, &BTreeMap::new()).unwrap();
        assert_eq!(sel.entry, "a");
        assert!((sel.scale[0] - 71.0 / 70.0).abs() < 1e-12 && (sel.scale[1] - 1.0).abs() < 1e-12);
        // Scaling brings each given dimension onto the subject's.
        assert!(sel.residual_mm.values().all(|r| r.abs() < 1e-9));
        // An entry's own dimensions select it, with distance zero.
        let own = index.entries[0].dimensions.clone();
        let again = select(&index, &own, &BTreeMap::new()).unwrap();
        assert_eq!(again.entry, "b");
        assert!(again.distance.abs() < 1e-12);
    }

    #[test]
    fn scaling_about_a_point() {
        let b = crate::mesh::unit_box(nalgebra::Vector3::new(1.0, 1.0, 1.0));
        let c = nalgebra::Vector3::new(0.5, 0.5, 0.5);
        let s = scale_mesh(&b, [2.0, 1.0, 0.5], &c);
        // Volume scales by the product of the factors; the centre stays.
        assert!((s.signed_volume() - 1.0).abs() < 1e-12);
        let (lo, hi) = s.bounds();
        assert!(((lo + hi) / 2.0 - c).norm() < 1e-12 && (hi.x - lo.x - 2.0).abs() < 1e-12);
    }

    #[test]
    fn ties_go_to_the_first_id_and_unknown_names_are_refused() {
        let index = AtlasIndex {
            schema_version: 1,
            entries: vec![entry("z", 70.0, 45.0), entry("y", 70.0, 45.0)],
        };
        let own = index.entries[0].dimensions.clone();
        assert_eq!(select(&index, &own, &BTreeMap::new()).unwrap().entry, "y");
        let mut bad = Dimensions::new();
        bad.insert("knee_size".into(), 1.0);
        assert!(select(&index, &bad, &BTreeMap::new())
            .unwrap_err()
            .to_string()
            .contains("knee_size"));
    }
}
