//! The OpenSim-JAM knee importer: the articular contact meshes of a JAM model
//! (`Smith2018ContactMesh`: cartilage `mesh_file`, bone `mesh_back_file`, each fixed to a
//! body frame) placed by the model's kinematics at its default pose, expressed in the tibia's
//! frame and turned into the atlas's anatomical axes (x lateral, y anterior, z superior), as
//! an atlas entry's structures.
//!
//! The ligament bundles (`Blankevoort1991Ligament`) become the entry's attachments: the first
//! and last path points of each, with its stiffness and its strain at the default pose
//! (path length with wrapping over the slack length). Muscles that cross the knee (their
//! paths reach two of thigh, patella and shank) give their path points on the knee's bodies
//! as muscle attachments.
//!
//! OpenSim body axes are x anterior, y superior, z to the right, so for a right knee
//! (x, y, z)_atlas = (z, x, y)_OpenSim and for a left knee x_atlas = −z.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use atlas::attachments::{Attachments, LigamentBundle, MuscleAttachment};
use atlas::dimensions::Side;
use atlas::mesh::{TriMesh, Units};
use nalgebra::Vector3;

use super::osim::read_osim_geometry;
use super::xml::{self, XmlFile};
use crate::ligament::blankevoort_1991::Blankevoort1991;
use crate::ms::kinematics::{Frame, Kinematics};
use crate::ms::model::{BodyId, PathPoint};
use crate::ms::path::{path_length, point_body};
use crate::{MsfeError, Result};

/// A contact mesh as the model declares it (`Smith2018ContactMesh`).
#[derive(Clone, Debug)]
pub struct ContactMesh {
    pub name: String,
    pub body: String,
    pub mesh_file: String,
    pub mesh_back_file: Option<String>,
    /// Mesh frame in the body frame.
    pub offset: Frame,
    /// Elastic modulus [Pa] (JAM default 10 MPa).
    pub elastic_modulus: f64,
    /// Poisson's ratio [-] (JAM default 0.45).
    pub poissons_ratio: f64,
    /// Uniform thickness [m] (JAM default 5 mm), used unless `use_variable_thickness`.
    pub thickness: f64,
    pub use_variable_thickness: bool,
    /// Bounds of the variable thickness [m].
    pub min_thickness: f64,
    pub max_thickness: f64,
}

/// Elastic-foundation law of a contact force.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Foundation {
    Linear,
    Nonlinear,
}

/// A contact force as the model declares it (`Smith2018ArticularContactForce`).
#[derive(Clone, Debug)]
pub struct ContactForce {
    pub name: String,
    /// Contact mesh names.
    pub casting_mesh: String,
    pub target_mesh: String,
    /// Proximity window [m] of the ray casts.
    pub min_proximity: f64,
    pub max_proximity: f64,
    pub foundation: Foundation,
    /// Both layers as one (JAM's lumped model) or each on its own.
    pub lumped: bool,
    pub applies_force: bool,
}

/// The model's articular contact forces.
pub fn contact_forces(path: &Path) -> Result<Vec<ContactForce>> {
    contact_forces_in(path, &xml::read_to_string(path)?)
}

/// The articular contact forces of model text `text` (`path` names it in errors).
pub fn contact_forces_in(path: &Path, text: &str) -> Result<Vec<ContactForce>> {
    let doc = xml::parse(path, text)?;
    let f = XmlFile::new(path, &doc);
    let mut out = Vec::new();
    for n in doc
        .descendants()
        .filter(|n| n.has_tag_name("Smith2018ArticularContactForce"))
    {
        let name = n.attribute("name").unwrap_or("").to_string();
        let foundation = match f.text(n, "elastic_foundation_formulation").unwrap_or("linear") {
            "linear" => Foundation::Linear,
            "nonlinear" => Foundation::Nonlinear,
            other => {
                return Err(f.err(
                    n,
                    format!("contact '{name}': elastic_foundation_formulation '{other}' (expected linear or nonlinear)"),
                ))
            }
        };
        out.push(ContactForce {
            casting_mesh: xml::path_leaf(f.req_text(n, "socket_casting_mesh")?).to_string(),
            target_mesh: xml::path_leaf(f.req_text(n, "socket_target_mesh")?).to_string(),
            min_proximity: f.f64_or(n, "min_proximity", 0.0)?,
            max_proximity: f.f64_or(n, "max_proximity", 0.01)?,
            foundation,
            lumped: f.bool_or(n, "use_lumped_contact_model", true)?,
            applies_force: f.bool_or(n, "appliesForce", true)?,
            name,
        });
    }
    Ok(out)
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
    contact_meshes_in(path, &xml::read_to_string(path)?)
}

/// The contact meshes of model text `text` (`path` names it in errors).
pub fn contact_meshes_in(path: &Path, text: &str) -> Result<Vec<ContactMesh>> {
    let doc = xml::parse(path, text)?;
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
            elastic_modulus: f.f64_or(n, "elastic_modulus", 1e7)?,
            poissons_ratio: f.f64_or(n, "poissons_ratio", 0.45)?,
            thickness: f.f64_or(n, "thickness", 0.005)?,
            use_variable_thickness: f.bool_or(n, "use_variable_thickness", false)?,
            min_thickness: f.f64_or(n, "min_thickness", 0.001)?,
            max_thickness: f.f64_or(n, "max_thickness", 0.01)?,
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

/// The first of `dirs` holding `name`, else the file the mesh map gives for it.
pub fn locate(name: &str, dirs: &[PathBuf], map: &BTreeMap<String, PathBuf>) -> Option<PathBuf> {
    dirs.iter()
        .map(|d| d.join(name))
        .find(|p| p.exists())
        .or_else(|| map.get(name).filter(|p| p.exists()).cloned())
}

/// Splits one CSV line into fields (double-quoted fields may hold commas and `""`).
fn csv_fields(line: &str) -> Vec<String> {
    let mut out = vec![String::new()];
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                chars.next();
                if let Some(f) = out.last_mut() {
                    f.push('"');
                }
            }
            '"' => quoted = !quoted,
            ',' if !quoted => out.push(String::new()),
            c => {
                if let Some(f) = out.last_mut() {
                    f.push(c)
                }
            }
        }
    }
    out
}

/// The meshes a `JAM_MESH_MAP.csv` in one of the model's ancestor folders maps for this
/// model: mesh name → file. The map's columns `model_osim`, `mesh_file_in_osim` and
/// `use_file` hold paths relative to the map's folder; rows with an empty `use_file` are
/// skipped.
pub fn mesh_map(model_path: &Path) -> BTreeMap<String, PathBuf> {
    let mut out = BTreeMap::new();
    let Ok(model) = model_path.canonicalize() else {
        return out;
    };
    let Some(root) = model
        .ancestors()
        .skip(1)
        .find(|d| d.join("JAM_MESH_MAP.csv").is_file())
    else {
        return out;
    };
    let Ok(text) = std::fs::read_to_string(root.join("JAM_MESH_MAP.csv")) else {
        return out;
    };
    let mut lines = text.lines();
    let header = lines.next().map(csv_fields).unwrap_or_default();
    let col = |n: &str| header.iter().position(|h| h == n);
    let (Some(cm), Some(cf), Some(cu)) =
        (col("model_osim"), col("mesh_file_in_osim"), col("use_file"))
    else {
        return out;
    };
    for line in lines {
        let f = csv_fields(line);
        let (Some(m), Some(name), Some(used)) = (f.get(cm), f.get(cf), f.get(cu)) else {
            continue;
        };
        if !used.is_empty() && root.join(m) == model {
            out.insert(name.clone(), root.join(used));
        }
    }
    out
}

/// (contact mesh name fragment, articular structure, bone structure behind it).
const ROLES: [(&str, &str, &str); 7] = [
    ("femur", "femoral_cartilage", "femur"),
    ("tibia", "tibial_cartilage", "tibia"),
    ("patella", "patellar_cartilage", "patella"),
    ("meniscus_med_sup", "medial_meniscus_superior", ""),
    ("meniscus_med_inf", "medial_meniscus_inferior", ""),
    ("meniscus_lat_sup", "lateral_meniscus_superior", ""),
    ("meniscus_lat_inf", "lateral_meniscus_inferior", ""),
];

/// The (articular, bone) structures a contact mesh stands for, by its name.
pub fn role(mesh_name: &str) -> Option<(&'static str, &'static str)> {
    ROLES
        .iter()
        .find(|(k, _, _)| mesh_name.contains(k))
        .map(|(_, c, b)| (*c, *b))
}

/// An atlas-frame point in the tibia's frame: the atlas frame is the tibia's with axes
/// (lateral, anterior, superior) = (±z, x, y), + for a right knee.
pub fn atlas_to_tibia(side: Side, a: &Vector3<f64>) -> Vector3<f64> {
    let lat = match side {
        Side::Right => 1.0,
        Side::Left => -1.0,
    };
    Vector3::new(a.y, a.z, lat * a.x)
}

/// The structures of a JAM knee in the atlas frame [m] (see [`knee`]).
pub fn structures(
    model_path: &Path,
    geometry: &[PathBuf],
    side: Side,
) -> Result<BTreeMap<String, TriMesh>> {
    Ok(knee(model_path, geometry, side)?.meshes)
}

/// A JAM knee as an atlas entry's content.
#[derive(Clone, Debug)]
pub struct JamKnee {
    pub meshes: BTreeMap<String, TriMesh>,
    pub attachments: Attachments,
}

/// The structure a body's name stands for.
fn structure_of(body: &str) -> Option<&'static str> {
    ["femur", "tibia", "patella"]
        .into_iter()
        .find(|s| body.contains(s))
}

/// The structures and attachments of a JAM knee in the atlas frame [m]. Meshes are looked for
/// in the model's folder, its `Geometry/`, then `geometry` folders in order, then in a
/// `JAM_MESH_MAP.csv` above the model ([`mesh_map`]).
pub fn knee(model_path: &Path, geometry: &[PathBuf], side: Side) -> Result<JamKnee> {
    let model = read_osim_geometry(model_path)?;
    let meshes = contact_meshes(model_path)?;
    let q = model.default_q();
    let dir = model_path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let mut dirs = vec![dir.clone(), dir.join("Geometry")];
    dirs.extend(geometry.iter().cloned());
    let map = mesh_map(model_path);
    let mut poses = Vec::new();
    Kinematics::new(&model).body_poses(&model, &q, &mut poses);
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
            let Some(file) = file.filter(|_| !structure.is_empty()) else {
                continue;
            };
            let p = locate(file, &dirs, &map).ok_or_else(|| MsfeError::NotFound {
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
    let to_atlas = |body: BodyId, p: &Vector3<f64>| -> [f64; 3] {
        let g = to_tibia.point(&poses[body.index()].point(p));
        [lat * g.z, g.x, g.y]
    };
    let mut attachments = Attachments::default();
    let mut scratch = Vec::new();
    for l in &model.ligaments {
        let (Some(first), Some(last)) = (l.path.points.first(), l.path.points.last()) else {
            continue;
        };
        let ends = [first, last].map(|p| (point_body(p), point_location(p)));
        let names = ends.map(|(b, _)| structure_of(&model.bodies[b.index()].name));
        let [Some(a), Some(b)] = names else { continue };
        let length = path_length(&model, &l.path, &poses, &q, &mut scratch);
        attachments.ligament.push(LigamentBundle {
            name: l.name.clone(),
            bodies: [a.to_string(), b.to_string()],
            points: [
                to_atlas(ends[0].0, &ends[0].1),
                to_atlas(ends[1].0, &ends[1].1),
            ],
            linear_stiffness: Some(l.params.linear_stiffness),
            reference_strain: Some(Blankevoort1991::strain(&l.params, length)),
        });
    }
    // Which side of the knee each body lies on: 0 thigh and above, 1 patella, 2 shank and below.
    let descends_from = |mut b: BodyId, root: BodyId| loop {
        if b == root {
            return true;
        }
        match model.body_joint[b.index()] {
            Some(j) => b = model.joints[j].parent,
            None => return false,
        }
    };
    let patella = model
        .bodies
        .iter()
        .position(|b| b.name.contains("patella"))
        .map(|i| BodyId(i as u32));
    let knee_side = |b: BodyId| {
        if patella.is_some_and(|p| descends_from(b, p)) {
            1
        } else if descends_from(b, tibia_id) {
            2
        } else {
            0
        }
    };
    for m in &model.muscles {
        let mut sides: Vec<u8> = m
            .path
            .points
            .iter()
            .map(|p| knee_side(point_body(p)))
            .collect();
        sides.dedup();
        sides.sort_unstable();
        sides.dedup();
        if sides.len() < 2 {
            continue;
        }
        for p in &m.path.points {
            let body = point_body(p);
            if let Some(s) = structure_of(&model.bodies[body.index()].name) {
                attachments.muscle.push(MuscleAttachment {
                    muscle: m.name.clone(),
                    body: s.to_string(),
                    point: to_atlas(body, &point_location(p)),
                });
            }
        }
    }
    Ok(JamKnee {
        meshes: out,
        attachments,
    })
}

/// A path point's location in its body [m] (a moving point at its fixed location).
fn point_location(p: &PathPoint) -> Vector3<f64> {
    match p {
        PathPoint::Fixed(bp) => bp.location,
        PathPoint::Conditional { point, .. } => point.location,
        PathPoint::Moving { fixed, .. } => *fixed,
    }
}

/// OpenSim-JAM model folders as an atlas source ([`atlas::import::Importer`]): the model's
/// knee ([`knee`]), its meshes found beside it or in `geometry`.
pub struct JamImporter<'a> {
    pub geometry: &'a [PathBuf],
}

impl atlas::import::Importer for JamImporter<'_> {
    fn kind(&self) -> &'static str {
        "OpenSim-JAM model folders"
    }
    fn import(&self, src: &Path) -> Option<atlas::Result<atlas::import::Imported>> {
        let model = find_model(src)?;
        let stem = model
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        Some(
            knee(&model, self.geometry, Side::Right)
                .map(|k| atlas::import::Imported {
                    knees: vec![atlas::import::ImportedKnee {
                        id: format!("jam_{stem}"),
                        source: format!("OpenSim-JAM model ({})", model.display()),
                        meshes: k.meshes,
                        attachments: k.attachments,
                    }],
                    notes: Vec::new(),
                })
                .map_err(|e| atlas::AtlasError::Format {
                    path: model.clone(),
                    message: format!("as an OpenSim-JAM model: {e}"),
                }),
        )
    }
}
