//! A knee model whose knee is an atlas entry: the musculoskeletal chain (bodies, joints, the
//! 12 knee coordinates, muscles outside the knee, contact parameters) comes from an
//! OpenSim-JAM model, and the entry replaces its articular geometry, ligaments and the
//! muscle points that lie on femur, tibia and patella.
//!
//! Placement. An entry is stored in the atlas frame (the tibia's frame at the default pose
//! for entries imported from JAM models; metres, x lateral, y anterior, z superior, full
//! extension). Entries from other sources share those axes but not an origin, so the entry is
//! moved rigidly onto the base model's knee by its femoral landmarks: the condylar frame of
//! the entry (sphere centres of the posterior condyles, their axis, the plateau normal) is
//! put on the base model's own condylar frame, T = F_base ∘ F_entry⁻¹. Every structure and
//! attachment moves with T, so the entry's rest pose (tibia and patella relative to the
//! femur) is the base model's default pose, and each structure is expressed in the frame of
//! the body that carries it there.
//!
//! Ligaments. A bundle the base model has keeps its path (via points, wrap surfaces) with its
//! two ends moved to the entry's points; its stiffness is the entry's, and its slack length
//! l₀ = l/(1 + ε_ref) from the path length l at the default pose and the entry's reference
//! strain (the base model's strain at its default pose when the entry has none). A bundle
//! the base lacks is a straight line between its ends with OpenSim's default transition
//! strain and damping. Base bundles between femur, tibia and patella that the entry lacks are
//! disabled.
//!
//! Muscles. Where the entry lists as many points of a knee-crossing muscle on femur, tibia or
//! patella as the base path has on that bone (in path order, as the JAM importer writes
//! them), the muscle takes them; its other points stay the base model's, and a muscle not
//! wholly moved is named in [`AtlasKneeNotes`].
//!
//! A base model without mesh files of its own (kneeplan's generic lower-limb model, whose
//! contact meshes are supplied by the entry) is given in memory ([`BaseKnee`],
//! [`from_atlas_on`]): the model already read and scaled, its contact components, and its
//! knee's structures in the atlas frame, which define its condylar frame.
//!
//! Menisci. A base's meniscus contact meshes take the entry's meniscus surfaces; where the
//! entry has none (a segmented knee without menisci), those meshes and their pairs are left
//! out and named in [`AtlasKneeNotes::contact_dropped`].
//!
//! Departures: the base model's joint axes (flexion axis, patellofemoral joint frames) are
//! kept; secondary translations absorb the difference between the entry's and the base's
//! geometry.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use atlas::dimensions::Side;
use atlas::entry::Entry;
use atlas::TriMesh;
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use super::model::{JamContact, KneeModel};
use crate::io::jam;
use crate::ligament::blankevoort_1991::{Blankevoort1991, Blankevoort1991Params};
use crate::ms::kinematics::{Frame, Kinematics};
use crate::ms::model::{BodyId, BodyPoint, GeometryPath, LigamentSpec, Model, PathPoint};
use crate::ms::path::{path_length, point_body};
use crate::{MsfeError, Result};

/// What the entry changed in the base model.
#[derive(Clone, Debug, Default, Serialize)]
pub struct AtlasKneeNotes {
    pub entry: String,
    pub base_model: PathBuf,
    /// Rigid placement of the entry: rotation angle [deg] and translation [mm].
    pub placement_rotation_deg: f64,
    pub placement_translation_mm: f64,
    /// Contact mesh files replaced by entry structures.
    pub meshes: BTreeMap<String, String>,
    pub ligaments_moved: usize,
    pub ligaments_added: Vec<String>,
    pub ligaments_disabled: Vec<String>,
    pub muscles_moved: Vec<String>,
    /// Knee-crossing muscles the entry lists no points for (base points kept).
    pub muscles_kept: Vec<String>,
    /// Contact pairs of the base left out because the entry lacks their meniscus.
    pub contact_dropped: Vec<String>,
    /// Ligament bundles whose stiffness the entry's source does not give, set by the caller
    /// from its defaults.
    pub ligaments_default_stiffness: Vec<String>,
}

/// Leaves out of `contact` the meniscus meshes whose structure `entry` lacks, and the
/// pairs on them; returns the pairs' names. Menisci are optional: other structures the
/// base names must be in the entry.
fn drop_absent_menisci(contact: &mut JamContact, entry: &Entry) -> Vec<String> {
    let absent: Vec<String> = contact
        .meshes
        .iter()
        .filter(|m| {
            jam::role(&m.name).is_some_and(|(structure, _)| {
                structure.contains("meniscus") && !entry.meshes.contains_key(structure)
            })
        })
        .map(|m| m.name.clone())
        .collect();
    contact.meshes.retain(|m| !absent.contains(&m.name));
    let mut dropped = Vec::new();
    contact.forces.retain(|f| {
        let keep = !absent.contains(&f.casting_mesh) && !absent.contains(&f.target_mesh);
        if !keep {
            dropped.push(f.name.clone());
        }
        keep
    });
    dropped
}

fn side_char(side: Side) -> char {
    match side {
        Side::Right => 'r',
        Side::Left => 'l',
    }
}

/// The rigid map of entry-frame points onto the base model's atlas frame.
struct Placement {
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

impl Placement {
    fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p + self.t
    }
}

fn condylar_frame(
    meshes: &BTreeMap<String, TriMesh>,
    side: Side,
    what: &str,
) -> Result<atlas::landmarks::Frame> {
    let lm = atlas::landmarks::compute(meshes, side);
    let fem = lm.femoral.ok_or_else(|| {
        MsfeError::Invalid(format!(
            "{what}: no femoral condylar landmarks (the femoral cartilage or femur is missing or too small to fit the condyles)"
        ))
    })?;
    Ok(fem.frame(lm.tibial.as_ref().map(|t| &t.frame)))
}

/// The knee of the JAM model at `model_path` (meshes of its own looked for in `geometry`
/// and its `JAM_MESH_MAP.csv`, used to place the entry) with `entry` as its knee.
pub fn from_atlas(
    model_path: &Path,
    geometry: &[PathBuf],
    entry: &Entry,
    side: Side,
) -> Result<(KneeModel, AtlasKneeNotes)> {
    let knee = jam::knee(model_path, geometry, side)?;
    let base = BaseKnee {
        path: model_path,
        geometry,
        model: crate::io::osim::read_osim_geometry(model_path)?,
        contact: JamContact {
            meshes: jam::contact_meshes(model_path)?,
            forces: jam::contact_forces(model_path)?,
        },
        structures: &knee.meshes,
    };
    from_atlas_on(base, entry, side)
}

/// A JAM-style base model in memory.
pub struct BaseKnee<'a> {
    /// The model's name in errors and notes (and the folder of any mesh file it reads).
    pub path: &'a Path,
    /// Folders searched for mesh files the entry does not replace.
    pub geometry: &'a [PathBuf],
    /// The model, as read (and scaled).
    pub model: Model,
    /// Its contact meshes (offsets in its bodies' frames, as scaled) and contact forces.
    pub contact: JamContact,
    /// Its knee's structures in the atlas frame (the tibia's frame at the default pose, atlas
    /// axes) [m]: at least the femoral cartilage and femur, which give its condylar frame.
    pub structures: &'a BTreeMap<String, TriMesh>,
}

/// The knee of `base` with `entry` as its knee (see the module documentation).
pub fn from_atlas_on(
    base: BaseKnee<'_>,
    entry: &Entry,
    side: Side,
) -> Result<(KneeModel, AtlasKneeNotes)> {
    let BaseKnee {
        path: model_path,
        geometry,
        mut model,
        mut contact,
        structures,
    } = base;
    let dropped = drop_absent_menisci(&mut contact, entry);
    let id = &entry.manifest.id;
    let fb = condylar_frame(structures, side, &model_path.display().to_string())?;
    let fe = condylar_frame(&entry.meshes, side, &format!("atlas entry '{id}'"))?;
    let r = fb.rotation() * fe.rotation().transpose();
    let placement = Placement {
        r,
        t: fb.origin() - r * fe.origin(),
    };
    let mut notes = AtlasKneeNotes {
        entry: id.clone(),
        base_model: model_path.to_path_buf(),
        placement_rotation_deg: ((r.trace() - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees(),
        placement_translation_mm: placement.t.norm() * 1e3,
        contact_dropped: dropped,
        ..Default::default()
    };

    let q = model.default_q();
    let mut poses = Vec::new();
    Kinematics::new(&model).body_poses(&model, &q, &mut poses);
    let contact_meshes = &contact.meshes;
    let body_of = |name: &str, what: &str| -> Result<BodyId> {
        model.body_id(name).ok_or_else(|| MsfeError::NotFound {
            path: model_path.to_path_buf(),
            what: "body",
            name: name.to_string(),
            context: format!(" ({what})"),
        })
    };
    let tibia_body = contact_meshes
        .iter()
        .find(|m| m.name.contains("tibia"))
        .map(|m| body_of(&m.body, "tibia contact mesh"))
        .transpose()?
        .ok_or_else(|| {
            MsfeError::Invalid(format!(
                "{}: no tibia contact mesh to define the knee frame",
                model_path.display()
            ))
        })?;
    let tibia_pose = poses[tibia_body.index()];
    // Entry point → ground at the default pose.
    let to_ground =
        |a: &Vector3<f64>| tibia_pose.point(&jam::atlas_to_tibia(side, &placement.apply(a)));
    let mirrored = side == Side::Left;

    // Contact meshes, in their mesh frames.
    let mut replace = BTreeMap::new();
    let mut structure_body: BTreeMap<&str, BodyId> = BTreeMap::new();
    for m in contact_meshes {
        let Some((cart, bone)) = jam::role(&m.name) else {
            continue;
        };
        let body = body_of(&m.body, &format!("contact mesh '{}'", m.name))?;
        if !bone.is_empty() {
            structure_body.entry(bone).or_insert(body);
        }
        let frame: Frame = poses[body.index()].compose(&m.offset).inverse();
        let mut files = vec![(m.mesh_file.clone(), cart)];
        if let (Some(b), true, false) =
            (&m.mesh_back_file, m.use_variable_thickness, bone.is_empty())
        {
            files.push((b.clone(), bone));
        }
        for (file, structure) in files {
            let src = entry
                .mesh(structure)
                .map_err(|e| MsfeError::Invalid(format!("{e} (contact mesh '{}')", m.name)))?;
            let mut mesh = TriMesh {
                vertices: src
                    .vertices
                    .iter()
                    .map(|v| frame.point(&to_ground(v)))
                    .collect(),
                triangles: src.triangles.clone(),
            };
            if mirrored {
                for t in mesh.triangles.iter_mut() {
                    t.swap(1, 2);
                }
            }
            notes.meshes.insert(file.clone(), structure.to_string());
            replace.insert(file, mesh);
        }
    }
    let body_names: Vec<String> = model.bodies.iter().map(|b| b.name.clone()).collect();
    let body_point = |structure: &str, current: Option<BodyId>, a: [f64; 3]| -> Result<BodyPoint> {
        let body = match current {
            Some(b) if body_names[b.index()].contains(structure) => b,
            _ => *structure_body.get(structure).ok_or_else(|| {
                MsfeError::Invalid(format!(
                    "atlas entry '{id}': attachment on '{structure}', which no contact mesh of {} is carried by",
                    model_path.display()
                ))
            })?,
        };
        Ok(BodyPoint {
            body,
            location: poses[body.index()]
                .inverse()
                .point(&to_ground(&Vector3::from(a))),
        })
    };

    let knee_structure = |b: BodyId| {
        let n = &body_names[b.index()];
        ["femur", "tibia", "patella"]
            .into_iter()
            .find(|s| n.contains(s))
    };

    // Whether a body hangs below the knee: the tibia, the patella or their descendants.
    let parents: Vec<Option<BodyId>> = model
        .body_joint
        .iter()
        .map(|j| j.map(|j| model.joints[j].parent))
        .collect();
    let patella_body = structure_body.get("patella").copied();
    let shank_side = |mut b: BodyId| loop {
        if b == tibia_body || Some(b) == patella_body {
            return true;
        }
        match parents[b.index()] {
            Some(p) => b = p,
            None => return false,
        }
    };

    // Ligaments.
    if entry.attachments.ligament.is_empty() {
        return Err(MsfeError::Invalid(format!(
            "atlas entry '{id}' has no ligament bundles (attachments.toml); the knee needs them"
        )));
    }
    let mut scratch = Vec::new();
    let mut seen = vec![false; model.ligaments.len()];
    let mut added = Vec::new();
    for b in &entry.attachments.ligament {
        match model.ligaments.iter().position(|l| l.name == b.name) {
            Some(i) => {
                seen[i] = true;
                let lig = &model.ligaments[i];
                let old_len = path_length(&model, &lig.path, &poses, &q, &mut scratch);
                let strain = b
                    .reference_strain
                    .unwrap_or_else(|| Blankevoort1991::strain(&lig.params, old_len));
                let mut path = lig.path.clone();
                let n = path.points.len();
                if n < 2 {
                    return Err(MsfeError::Invalid(format!(
                        "{}: ligament '{}' has fewer than two path points",
                        model_path.display(),
                        b.name
                    )));
                }
                for (k, end) in [(0, 0), (n - 1, 1)] {
                    let cur = point_body(&path.points[k]);
                    path.points[k] =
                        PathPoint::Fixed(body_point(&b.bodies[end], Some(cur), b.points[end])?);
                }
                let len = path_length(&model, &path, &poses, &q, &mut scratch);
                let lig = &mut model.ligaments[i];
                lig.path = path;
                lig.params.slack_length = len / (1.0 + strain);
                if let Some(k) = b.linear_stiffness {
                    lig.params.linear_stiffness = k;
                }
                notes.ligaments_moved += 1;
            }
            None => {
                let path = GeometryPath {
                    points: vec![
                        PathPoint::Fixed(body_point(&b.bodies[0], None, b.points[0])?),
                        PathPoint::Fixed(body_point(&b.bodies[1], None, b.points[1])?),
                    ],
                    wraps: Vec::new(),
                };
                let len = path_length(&model, &path, &poses, &q, &mut scratch);
                let k = b.linear_stiffness.ok_or_else(|| {
                    MsfeError::Invalid(format!(
                        "atlas entry '{id}': ligament '{}' has no linear stiffness and {} has no bundle of that name to take it from",
                        b.name,
                        model_path.display()
                    ))
                })?;
                added.push(LigamentSpec {
                    name: b.name.clone(),
                    path,
                    params: Blankevoort1991Params {
                        linear_stiffness: k,
                        slack_length: len / (1.0 + b.reference_strain.unwrap_or(0.0)),
                        transition_strain: 0.06,
                        damping_coefficient: 0.003,
                    },
                    enabled: true,
                });
                notes.ligaments_added.push(b.name.clone());
            }
        }
    }
    for (l, seen) in model.ligaments.iter_mut().zip(&seen) {
        let ends = [l.path.points.first(), l.path.points.last()];
        let in_knee = ends
            .iter()
            .all(|p| p.is_some_and(|p| knee_structure(point_body(p)).is_some()));
        if !seen && in_knee && l.enabled {
            l.enabled = false;
            notes.ligaments_disabled.push(l.name.clone());
        }
    }
    model.ligaments.extend(added);
    for l in &model.ligaments {
        if !(l.params.slack_length.is_finite() && l.params.slack_length > 0.0) {
            return Err(MsfeError::Invalid(format!(
                "atlas entry '{id}': ligament '{}' has zero length at the rest pose",
                l.name
            )));
        }
    }

    // Muscle points on the knee's bodies.
    let mut moves: Vec<(usize, usize, BodyPoint)> = Vec::new();
    for (mi, m) in model.muscles.iter().enumerate() {
        let on_knee: Vec<(usize, &str)> = m
            .path
            .points
            .iter()
            .enumerate()
            .filter_map(|(k, p)| knee_structure(point_body(p)).map(|s| (k, s)))
            .collect();
        let below: Vec<bool> = m
            .path
            .points
            .iter()
            .map(|p| shank_side(point_body(p)))
            .collect();
        if on_knee.is_empty() || below.iter().all(|b| *b) || !below.iter().any(|b| *b) {
            continue;
        }
        let mut moved = 0;
        for structure in ["femur", "tibia", "patella"] {
            let listed: Vec<_> = entry
                .attachments
                .muscle
                .iter()
                .filter(|a| a.muscle == m.name && a.body == structure)
                .collect();
            let base: Vec<usize> = on_knee
                .iter()
                .filter(|(_, s)| *s == structure)
                .map(|(k, _)| *k)
                .collect();
            if listed.is_empty() || listed.len() != base.len() {
                continue;
            }
            for (a, &k) in listed.iter().zip(&base) {
                let cur = point_body(&m.path.points[k]);
                moves.push((mi, k, body_point(&a.body, Some(cur), a.point)?));
                moved += 1;
            }
        }
        if moved == on_knee.len() {
            notes.muscles_moved.push(m.name.clone());
        } else {
            notes.muscles_kept.push(m.name.clone());
        }
    }
    for (mi, k, bp) in moves {
        match &mut model.muscles[mi].path.points[k] {
            PathPoint::Fixed(p) => *p = bp,
            PathPoint::Conditional { point, .. } => *point = bp,
            PathPoint::Moving { body, fixed, .. } => {
                *body = bp.body;
                *fixed = bp.location;
            }
        }
    }
    let knee = KneeModel::assemble(
        model_path,
        model,
        &contact,
        geometry,
        side_char(side),
        &replace,
    )?;
    Ok((knee, notes))
}
