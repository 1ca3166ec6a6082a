//! The generic lower-limb model with an OpenSim-JAM-style knee
//! (`data/generic_lower_limb_knee.osim`, written by `scripts/author_generic_lower_limb.py`), and
//! a subject's knee model on it: the model scaled like [`crate::generic_model::scaled`], with an
//! atlas entry as its knee ([`msfe::knee::atlas_knee::from_atlas_on`]).
//!
//! The variant has the generic model's bodies, masses, muscles and joints, except that each
//! knee is a CustomJoint of flexion (`knee_angle_*`, about the transepicondylar axis) and five
//! secondary coordinates (`knee_add_*`, `knee_rot_*`, `knee_tx_*`, `knee_ty_*`, `knee_tz_*`), a
//! patella body rides on a six-coordinate patellofemoral joint (`pf_flex_*` … `pf_tz_*`), the
//! quadriceps end on the patella, and `Smith2018ArticularContactForce` pairs (tibiofemoral,
//! patellofemoral, and meniscofemoral from menisci carried by the tibia) act between contact
//! meshes that the atlas entry supplies; an entry without menisci drops the meniscal pairs.
//! The ligaments, the patellar tendon included, are the entry's.
//!
//! Base knee. The model's own knee, which fixes where an entry goes, is
//! [`atlas::parametric`]'s default knee: its rest pose (full extension, cartilage in contact)
//! is the model's default pose, with the centre of its posterior condylar circle (landmark
//! `femoral_pole`) at the knee centre (the tibia's origin), scaled with the model by s = h/h_ref
//! about that point.
//!
//! Departures: the script places the patella and the quadriceps insertion from the default
//! parametric knee, so an entry whose patella lies elsewhere keeps those points.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use atlas::dimensions::Side;
use atlas::entry::Entry;
use atlas::parametric::{generate, ParametricKnee};
use atlas::TriMesh;
use msfe::io::jam;
use msfe::io::osim::parse_osim;
use msfe::knee::atlas_knee::{from_atlas_on, AtlasKneeNotes, BaseKnee};
use msfe::knee::model::{JamContact, KneeModel};
use msfe::ms::model::Model;

use crate::generic_model::{scale_model, ScaleFactors};
use crate::{ExercisesError, Result};

/// The JAM-style model file, embedded.
pub const GENERIC_LOWER_LIMB_KNEE: &str = include_str!("../data/generic_lower_limb_knee.osim");

/// The name errors give the embedded file.
pub const GENERIC_LOWER_LIMB_KNEE_PATH: &str = "exercises/data/generic_lower_limb_knee.osim";

/// The model text without its contact forces, which [`parse_osim`] does not model (they are
/// read apart, by [`jam::contact_forces_in`]).
fn without_contact_forces(text: &str) -> String {
    const OPEN: &str = "<Smith2018ArticularContactForce";
    const CLOSE: &str = "</Smith2018ArticularContactForce>";
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(a) = rest.find(OPEN) {
        out.push_str(&rest[..a]);
        match rest[a..].find(CLOSE) {
            Some(b) => rest = &rest[a + b + CLOSE.len()..],
            None => {
                rest = "";
            }
        }
    }
    out.push_str(rest);
    out
}

/// The JAM-style generic model at the reference subject's size, with its contact
/// components.
pub fn generic_knee_model() -> Result<(Model, JamContact)> {
    let path = Path::new(GENERIC_LOWER_LIMB_KNEE_PATH);
    let model = parse_osim(path, &without_contact_forces(GENERIC_LOWER_LIMB_KNEE))?;
    let contact = JamContact {
        meshes: jam::contact_meshes_in(path, GENERIC_LOWER_LIMB_KNEE)?,
        forces: jam::contact_forces_in(path, GENERIC_LOWER_LIMB_KNEE)?,
    };
    Ok((model, contact))
}

/// The default parametric knee of `side` in the base model's atlas frame at the reference
/// size: moved so that its `femoral_pole` lies at the origin. Generated once per side.
fn reference_structures(side: Side) -> Result<&'static BTreeMap<String, TriMesh>> {
    type Cached = std::result::Result<BTreeMap<String, TriMesh>, String>;
    static CACHE: [OnceLock<Cached>; 2] = [OnceLock::new(), OnceLock::new()];
    let cell = &CACHE[usize::from(side == Side::Left)];
    let built = cell.get_or_init(|| {
        let params = ParametricKnee::embedded().map_err(|e| e.to_string())?;
        let g = generate(&params, side).map_err(|e| e.to_string())?;
        reference_of(&g).map_err(|e| e.to_string())
    });
    built
        .as_ref()
        .map_err(|e| ExercisesError::Invalid(format!("base knee: {e}")))
}

/// The base model's reference structures from the default parametric knee `g` (as
/// [`atlas::parametric::generate`] builds it at the embedded parameters): moved so that its
/// `femoral_pole` lies at the origin.
pub fn reference_of(g: &atlas::parametric::Generated) -> Result<BTreeMap<String, TriMesh>> {
    let pole = g
        .landmarks
        .get("femoral_pole")
        .map(|p| nalgebra::Vector3::from(*p))
        .ok_or_else(|| {
            ExercisesError::Invalid("the parametric knee has no femoral_pole landmark".into())
        })?;
    Ok(g.meshes
        .iter()
        .map(|(k, m)| {
            let mut m = m.clone();
            m.vertices.iter_mut().for_each(|v| *v -= pole);
            (k.clone(), m)
        })
        .collect())
}

/// The knee model of a subject of `height_m` [m] and `mass_kg` [kg] with `entry` (the
/// parametric knee at the subject's dimensions, or any atlas entry) as the knee of `side`:
/// the JAM-style generic model scaled as [`crate::generic_model::scaled`] scales the generic
/// model (contact mesh frames with the lengths), then the entry placed on it. Only that
/// side's contact pairs are kept.
pub fn knee_model(
    height_m: f64,
    mass_kg: f64,
    entry: &Entry,
    side: Side,
) -> Result<(KneeModel, AtlasKneeNotes)> {
    knee_model_on(height_m, mass_kg, entry, side, reference_structures(side)?)
}

/// [`knee_model`] with the reference structures given ([`reference_of`] the default
/// parametric knee of `side`), for callers that keep the generated knee themselves.
pub fn knee_model_on(
    height_m: f64,
    mass_kg: f64,
    entry: &Entry,
    side: Side,
    reference: &BTreeMap<String, TriMesh>,
) -> Result<(KneeModel, AtlasKneeNotes)> {
    let factors = ScaleFactors::for_subject(height_m, mass_kg)?;
    let (mut model, contact) = generic_knee_model()?;
    scale_model(&mut model, factors);
    let s = factors.length;
    let suffix = side.suffix();
    let meshes: Vec<jam::ContactMesh> = contact
        .meshes
        .into_iter()
        .filter(|m| m.body.ends_with(suffix))
        .map(|mut m| {
            m.offset.p *= s;
            m
        })
        .collect();
    let names: Vec<&str> = meshes.iter().map(|m| m.name.as_str()).collect();
    let forces: Vec<jam::ContactForce> = contact
        .forces
        .into_iter()
        .filter(|f| names.contains(&f.casting_mesh.as_str()))
        .collect();
    let structures: BTreeMap<String, TriMesh> = reference
        .iter()
        .map(|(k, m)| (k.clone(), m.clone().scaled(s)))
        .collect();
    let geometry: [PathBuf; 0] = [];
    let base = BaseKnee {
        path: Path::new(GENERIC_LOWER_LIMB_KNEE_PATH),
        geometry: &geometry,
        model,
        contact: JamContact { meshes, forces },
        structures: &structures,
    };
    let (entry, defaulted) = with_default_stiffness(entry)?;
    let (knee, mut notes) = from_atlas_on(base, &entry, side)?;
    notes.ligaments_default_stiffness = defaulted;
    Ok((knee, notes))
}

/// Linear stiffness [N per unit strain] of the Lenhart et al. 2015 bundle groups that the
/// parametric knee does not model (`lenhart2015.osim`, jam-resources): the posterior oblique
/// part of the MCL, the popliteofibular ligament and the medial and lateral patellofemoral
/// ligaments. Shape-model knees (Clouthier et al. 2019) carry these bundles without stiffness.
const LENHART_2015_EXTRA_STIFFNESS: [(&str, f64); 4] = [
    ("MCLp", 500.0),
    ("PFL", 440.0),
    ("mPFL", 150.0),
    ("lPFL", 150.0),
];

/// `entry` with the stiffness of every ligament bundle its source gives none taken from its
/// group (the name less its trailing strand number) in the default parametric knee or
/// [`LENHART_2015_EXTRA_STIFFNESS`] (Lenhart et al. 2015's values; the generic model has no
/// ligaments of its own), and the names of those bundles. A bundle of another group keeps
/// none, and the knee model refuses it by name.
pub fn with_default_stiffness(entry: &Entry) -> Result<(std::borrow::Cow<'_, Entry>, Vec<String>)> {
    if entry
        .attachments
        .ligament
        .iter()
        .all(|b| b.linear_stiffness.is_some())
    {
        return Ok((std::borrow::Cow::Borrowed(entry), Vec::new()));
    }
    let mut defaults = ParametricKnee::embedded()?.group_stiffness();
    for (g, k) in LENHART_2015_EXTRA_STIFFNESS {
        defaults.entry(g.to_string()).or_insert(k);
    }
    let mut e = entry.clone();
    let mut named = Vec::new();
    for b in &mut e.attachments.ligament {
        let group = b.name.trim_end_matches(|c: char| c.is_ascii_digit());
        if let (None, Some(k)) = (b.linear_stiffness, defaults.get(group)) {
            b.linear_stiffness = Some(*k);
            named.push(b.name.clone());
        }
    }
    Ok((std::borrow::Cow::Owned(e), named))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contact_forces_are_cut_out_and_nothing_else() {
        let text = "<a><Smith2018ArticularContactForce name=\"x\"><b/></Smith2018ArticularContactForce><c/>\
                    <Smith2018ArticularContactForce name=\"y\"></Smith2018ArticularContactForce></a>";
        assert_eq!(without_contact_forces(text), "<a><c/></a>");
    }

    #[test]
    fn the_variant_has_both_knees_and_patellae() {
        let (m, c) = generic_knee_model().expect("embedded model");
        for side in ["r", "l"] {
            for name in [
                "knee_angle",
                "knee_add",
                "knee_rot",
                "knee_tx",
                "knee_ty",
                "knee_tz",
            ]
            .iter()
            .chain(&["pf_flex", "pf_rot", "pf_tilt", "pf_tx", "pf_ty", "pf_tz"])
            {
                assert!(
                    m.coord_id(&format!("{name}_{side}")).is_some(),
                    "{name}_{side}"
                );
            }
            assert!(m.body_id(&format!("patella_{side}")).is_some());
        }
        // Per side: femoral, tibial, patellar cartilage and two menisci; tibiofemoral,
        // patellofemoral and two meniscofemoral pairs.
        assert_eq!(c.meshes.len(), 10);
        assert_eq!(c.forces.len(), 8);
    }
}
