//! The statistical-shape-model knees of Clouthier et al. (2019): a folder `data/meshes/` of
//! `SNNN_<structure>.ply` (binary PLY in mm, one topology for all knees) and the mean knee in
//! `data/reference_model/`. The meshes are right knees in an anatomical frame: x lateral,
//! y anterior, z superior.
//!
//! Clouthier AL et al. The effect of articular geometry features identified using statistical
//! shape modelling on knee biomechanics. *Med Eng Phys* 66:47–55, 2019.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::io::read_mesh;
use crate::mesh::{check_units, TriMesh, Units};
use crate::{AtlasError, Result};

/// (structure name in the atlas, file stem suffix in the set, mean-knee file).
const FILES: [(&str, &str, &str); 6] = [
    ("femur", "Femur", "mean_Femur.ply"),
    ("tibia", "Tibia", "mean_Tibia_shifted.ply"),
    ("patella", "Patella", "mean_Patella.ply"),
    (
        "femoral_cartilage",
        "Femur_Cartilage",
        "mean_Femur_Cartilage.ply",
    ),
    (
        "tibial_cartilage",
        "Tibia_Cartilage",
        "mean_Tibia_Cartilage_shifted.ply",
    ),
    (
        "patellar_cartilage",
        "Patella_Cartilage",
        "mean_Patella_Cartilage.ply",
    ),
];

/// Whether `dir` holds a Clouthier shape-model set.
pub fn recognise(dir: &Path) -> bool {
    let m = dir.join("data/meshes");
    m.is_dir()
        && std::fs::read_dir(&m)
            .map(|it| {
                it.flatten()
                    .any(|e| e.file_name().to_string_lossy().ends_with("_Femur.ply"))
            })
            .unwrap_or(false)
}

/// The knees of the set: (id, meshes in metres). The mean knee is `mean` when present.
pub fn knees(dir: &Path) -> Result<Vec<(String, BTreeMap<String, TriMesh>)>> {
    let m = dir.join("data/meshes");
    let mut ids: Vec<String> = std::fs::read_dir(&m)
        .map_err(|e| AtlasError::io(&m, e))?
        .flatten()
        .filter_map(|e| {
            e.file_name()
                .to_string_lossy()
                .strip_suffix("_Femur.ply")
                .map(str::to_string)
        })
        .collect();
    ids.sort();
    let mut out = Vec::new();
    for id in ids {
        let files: Vec<(&str, PathBuf)> = FILES
            .iter()
            .map(|(s, f, _)| (*s, m.join(format!("{id}_{f}.ply"))))
            .collect();
        out.push((format!("clouthier2019_{id}"), read_set(&files)?));
    }
    let r = dir.join("data/reference_model");
    if r.is_dir() {
        let files: Vec<(&str, PathBuf)> = FILES.iter().map(|(s, _, mf)| (*s, r.join(mf))).collect();
        if files.iter().all(|(_, p)| p.exists()) {
            out.push(("clouthier2019_mean".to_string(), read_set(&files)?));
        }
    }
    Ok(out)
}

fn read_set(files: &[(&str, PathBuf)]) -> Result<BTreeMap<String, TriMesh>> {
    let mut meshes = BTreeMap::new();
    for (s, p) in files {
        if !p.exists() {
            return Err(AtlasError::format(p, format!("missing structure '{s}'")));
        }
        let raw = read_mesh(p, Units::M)?;
        let name = p.display().to_string();
        check_units(&name, &raw, Units::Mm)?;
        let m = raw.scaled(1e-3);
        if s.ends_with("cartilage") {
            m.check_sheet(&name)?;
        } else {
            m.check_closed(&name)?;
        }
        meshes.insert(s.to_string(), m);
    }
    Ok(meshes)
}
