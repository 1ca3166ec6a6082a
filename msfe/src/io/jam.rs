//! The OpenSim-JAM knee importer: the articular contact meshes of a JAM model
//! (`Smith2018ContactMesh`: cartilage `mesh_file`, bone `mesh_back_file`, each fixed to a
//! body frame) placed by the model's kinematics at its default pose, expressed in the tibia's
//! frame and turned into the atlas's anatomical axes (x lateral, y anterior, z superior), as
//! an atlas entry's structures.
//!
//! OpenSim body axes are x anterior, y superior, z to the right, so for a right knee
//! (x, y, z)_atlas = (z, x, y)_OpenSim and for a left knee x_atlas = −z.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use atlas::dimensions::Side;
use atlas::mesh::{TriMesh, Units};
use nalgebra::Vector3;

use super::osim::read_osim_geometry;
use super::xml::{self, XmlFile};
use crate::ms::kinematics::{Frame, Kinematics};
use crate::{MsfeError, Result};

/// A contact mesh as the model declares it.
#[derive(Clone, Debug)]
pub struct ContactMesh {
    pub name: String,
    pub body: String,
    pub mesh_file: String,
    pub mesh_back_file: Option<String>,
    /// Mesh frame in the body frame.
    pub offset: Frame,
}

/// Whether `dir` holds a JAM model (an `.osim` with `Smith2018ContactMesh` components).
pub fn find_model(dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.extension().is_some_and(|e| e == "osim")
                && std::fs::read_to_string(p)
                    .map(|t| t.contains("<Smith2018ContactMesh"))
                    .unwrap_or(false)
        })
}

/// The model's contact meshes.
pub fn contact_meshes(path: &Path) -> Result<Vec<ContactMesh>> {
    let text = xml::read_to_string(path)?;
    let doc = xml::parse(path, &text)?;
    let f = XmlFile::new(path, &doc);
    let mut out = Vec::new();
    for n in doc
        .descendants()
        .filter(|n| n.has_tag_name("Smith2018ContactMesh"))
    {
        let p = f.arr_or(n, "location", [0.0; 3])?;
        let o = f.arr_or(n, "orientation", [0.0; 3])?;
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), o[0])
            * nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), o[1])
            * nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), o[2]);
        out.push(ContactMesh {
            name: n.attribute("name").unwrap_or("").to_string(),
            body: xml::path_leaf(f.req_text(n, "socket_frame")?).to_string(),
            mesh_file: f.req_text(n, "mesh_file")?.to_string(),
            mesh_back_file: f.text(n, "mesh_back_file").map(str::to_string),
            offset: Frame {
                r: *r.matrix(),
                p: Vector3::from(p),
            },
        });
    }
    if out.is_empty() {
        return Err(MsfeError::Invalid(format!(
            "{}: no Smith2018ContactMesh components",
            path.display()
        )));
    }
    Ok(out)
}

fn locate(name: &str, dirs: &[PathBuf]) -> Option<PathBuf> {
    dirs.iter().map(|d| d.join(name)).find(|p| p.exists())
}

/// (contact mesh name fragment, cartilage structure, bone structure).
const ROLES: [(&str, &str, &str); 3] = [
    ("femur", "femoral_cartilage", "femur"),
    ("tibia", "tibial_cartilage", "tibia"),
    ("patella", "patellar_cartilage", "patella"),
];

/// The structures of a JAM knee in the atlas frame [m]. Meshes are looked for in the model's
/// folder, its `Geometry/`, then `geometry` folders in order.
pub fn structures(
    model_path: &Path,
    geometry: &[PathBuf],
    side: Side,
) -> Result<BTreeMap<String, TriMesh>> {
    let model = read_osim_geometry(model_path)?;
    let meshes = contact_meshes(model_path)?;
    let dir = model_path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let mut dirs = vec![dir.clone(), dir.join("Geometry")];
    dirs.extend(geometry.iter().cloned());
    let mut poses = Vec::new();
    Kinematics::new(&model).body_poses(&model, &model.default_q(), &mut poses);
    let tibia = meshes
        .iter()
        .find(|m| m.name.contains("tibia"))
        .map(|m| m.body.clone())
        .ok_or_else(|| {
            MsfeError::Invalid(format!(
                "{}: no tibia contact mesh to define the knee frame",
                model_path.display()
            ))
        })?;
    let tibia_id = model.body_id(&tibia).ok_or_else(|| MsfeError::NotFound {
        path: model_path.to_path_buf(),
        what: "body",
        name: tibia.clone(),
        context: String::new(),
    })?;
    let to_tibia = poses[tibia_id.index()].inverse();
    let lat = match side {
        Side::Right => 1.0,
        Side::Left => -1.0,
    };
    let mut out = BTreeMap::new();
    for m in &meshes {
        let Some((_, cart, bone)) = ROLES.iter().find(|(k, _, _)| m.name.contains(k)) else {
            continue;
        };
        let body = model.body_id(&m.body).ok_or_else(|| MsfeError::NotFound {
            path: model_path.to_path_buf(),
            what: "body",
            name: m.body.clone(),
            context: format!(" (contact mesh '{}')", m.name),
        })?;
        let frame = to_tibia.compose(&poses[body.index()]).compose(&m.offset);
        for (file, structure) in [
            (Some(&m.mesh_file), *cart),
            (m.mesh_back_file.as_ref(), *bone),
        ] {
            let Some(file) = file else { continue };
            let p = locate(file, &dirs).ok_or_else(|| MsfeError::NotFound {
                path: model_path.to_path_buf(),
                what: "mesh file",
                name: file.clone(),
                context: format!(
                    " (searched {})",
                    dirs.iter()
                        .map(|d| d.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            })?;
            let raw = atlas::io::read_mesh(&p, Units::M)
                .map_err(|e| MsfeError::Invalid(e.to_string()))?;
            atlas::mesh::check_units(file, &raw, Units::M)
                .map_err(|e| MsfeError::Invalid(e.to_string()))?;
            let vertices = raw
                .vertices
                .iter()
                .map(|v| {
                    let q = frame.point(v);
                    Vector3::new(lat * q.z, q.x, q.y)
                })
                .collect();
            let mut mesh = TriMesh {
                vertices,
                triangles: raw.triangles,
            };
            if side == Side::Left {
                for t in mesh.triangles.iter_mut() {
                    t.swap(1, 2);
                }
            }
            out.insert(structure.to_string(), mesh);
        }
    }
    Ok(out)
}
