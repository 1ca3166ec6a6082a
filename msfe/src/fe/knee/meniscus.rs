//! The meniscus sub-model: an entry's medial or lateral meniscus as a biphasic wedge mesh
//! under the femoral contact pressure of the knee stage, resting on the tibial cartilage and
//! held at its horns.
//!
//! Geometry. The meniscus's superior (femoral) articular surface `<meniscus>_superior` is
//! extruded towards its inferior surface `<meniscus>_inferior` where the entry has one (a JAM
//! knee), else towards the tibial cartilage beneath it (the parametric knee), in layers of
//! wedges ([`atlas::volume::extrude`]); the thin inner edge keeps a floor thickness
//! ([`MeniscusSupport::min_thickness_mm`]).
//!
//! Fibril direction. The collagen runs circumferentially: a circle is fitted to the
//! superior surface's nodes in the tibial plateau plane (the algebraic fit of Kåsa I. A
//! circle fitting procedure and its error analysis. *IEEE Trans Instrum Meas* IM-25:8–14,
//! 1976: least squares of x² + y² + D x + E y + F, centre (−D/2, −E/2)), and each element's
//! fibril axis is the tangent n_plateau × r̂ about its centre (r̂ radial to the element's
//! centroid), projected onto the element's own plane. The arc coordinate s ∈ [0, 1] runs
//! from one horn to the other round the fitted centre, starting at the far side of the
//! largest angular gap between nodes (the opening towards the intercondylar eminence).
//!
//! Supports (the inferior face, `base`; [`MeniscusSupport`]):
//! * the tibial cartilage beneath as springs of normal stiffness k_n per unit area, the
//!   linear elastic foundation of the knee stage's tibial cartilage,
//!   k_n = (1 − ν) E / ((1 + ν)(1 − 2ν) h);
//! * the sliding on it as frictionless, but for a soft tangential stiffness k_t that stands
//!   for the coronary (meniscotibial) ligaments and the capsule and removes the rigid motions
//!   in the plateau plane;
//! * each horn's root attachment as springs of total stiffness K_h, in every direction,
//!   spread uniformly over the horn's end faces (the side faces that face along the arc,
//!   within `horn_fraction` of its end), where the circumferential fibrils end: the roots
//!   anchor the hoop tension. Springs on the base under the horn instead leave the hoop
//!   tension to reach them through the soft matrix in shear, and the horns tear away.
//!
//! Load. The knee stage's femoral pressure on the superior surface is applied as a compliant
//! pressure ([`crate::fe::model::CompliantPressure`]): the femur presses through its cartilage,
//! a layer of stiffness k per unit area ([`MeniscusSupport::indenter_stiffness`]), so the
//! pressure on a point falls by k times the distance it gives way, p_eff = max(0, p + k u·N),
//! and is gone once it has given way by p/k. Where the knee stage has no contact, the femur
//! stands a clearance c clear of the undeformed surface ([`MeniscusSupport::clearance_mm`];
//! p = −k c), so that a face passing out of contact is let go continuously, and one that
//! bulges by more than c meets the femur. The femur is thus placed where its cartilage alone
//! would press p on a rigid meniscus (p/k into it), and the FE meniscus yields and extrudes
//! under that indentation instead of under a fixed pressure. This is a departure from the
//! knee stage's pose: there the meniscus is a soft foundation of its own (E = 1 MPa, 3 mm)
//! in series with the cartilage, and the femur overlaps it by p/(1.1 N/mm³), about eight
//! times as deep; indented that far, the FE meniscus would have to give way by millimetres.
//! A fixed pressure of several MPa on a free-sliding wedge whose matrix is 0.5 MPa has no
//! equilibrium beyond a limit load (the wedge is squeezed out), which the knee stage's
//! walking pressures pass in the first tenth of stance.
//!
//! The superior surface is sealed and drained as the cartilage's articular surface
//! ([`crate::fe::knee`]); the inner and outer side faces drain freely (synovial fluid) through the
//! same film conductance; the base is impermeable (sealed on the cartilage).
//!
//! # Limits
//! * The base is not in contact with the tibial cartilage's FE model: the two are solved
//!   apart, and the springs do not follow the sliding (small displacements).
//! * The load is the knee stage's indentation, made with the menisci rigid on the tibia: what
//!   the FE meniscus sheds as it yields is not passed on to the cartilage's sub-models, and
//!   the femur does not move with it (no sliding, dead load direction, small rotations).

use atlas::bvh::Bvh;
use atlas::entry::Entry;
use atlas::landmarks::Frame;
use atlas::volume::{ThicknessSource, VolumeSettings};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::fe::element::FaceKind;
use crate::fe::knee::{
    articular_pressures, drainage_films, element_regions, hat, model_times, JointPressures,
    Submodel, SubmodelSettings,
};
use crate::fe::material::Biphasic;
use crate::fe::mesh::{frame_from, Face, Mesh};
use crate::fe::model::{
    CompliantPressure, DrainageFilm, ElasticFoundation, LoadCurve, Model, PressureTerm, SetValues,
};
use crate::{MsfeError, Result};

/// The structures this module builds.
pub const MENISCI: [&str; 2] = ["medial_meniscus", "lateral_meniscus"];

/// Whether `structure` is a meniscus this module builds.
pub fn is_meniscus(structure: &str) -> bool {
    MENISCI.contains(&structure)
}

/// The knee stage's cartilage foundation, (1 − ν) E / ((1 + ν)(1 − 2ν) h) with E = 5 MPa,
/// ν = 0.45, h = 2 mm [N/mm³]: the stiffness of the cartilage under and over a meniscus.
const CARTILAGE_FOUNDATION: f64 = 0.55 * 5.0 / (1.45 * 0.1 * 2.0);

/// How a meniscus is held (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeniscusSupport {
    /// k_n of the tibial cartilage beneath [N/mm³] (> 0). Default 9.48: the knee stage's
    /// tibial cartilage foundation (E = 5 MPa, ν = 0.45, h = 2 mm: the generic knee's and
    /// OpenSim JAM's Smith 2018 contact meshes).
    pub base_normal_stiffness: f64,
    /// k_t of the base [N/mm³] (≥ 0). Default 0.05, a kneeplan choice (no published
    /// value was found for the coronary ligaments as a distributed stiffness): over a base
    /// of about 600 mm² it is 30 N/mm against the roots' 2 × 2000 N/mm.
    pub base_tangential_stiffness: f64,
    /// K_h of each horn's root attachment [N/mm] (> 0). Default 2000, the linear root
    /// springs of most knee finite element models after Haut Donahue TL et al. How the
    /// stiffness of meniscal attachments and meniscal material properties affect
    /// tibio-femoral contact pressure computed using a validated finite element model of
    /// the human knee joint. *J Biomech* 36:19–34, 2003 (as quoted by later models; not
    /// checked against the paper).
    pub horn_stiffness_n_per_mm: f64,
    /// Arc fraction at each end within which side faces facing along the arc are the
    /// horn's end [-] (0, 0.5). Default 0.1.
    pub horn_fraction: f64,
    /// Floor on the thickness [mm] (> 0), at the thin inner edge. Default 0.5.
    pub min_thickness_mm: f64,
    /// k of the femoral cartilage that presses on the superior surface [N/mm³] (> 0).
    /// Default 9.48: the knee stage's femoral cartilage foundation (E = 5 MPa, ν = 0.45,
    /// h = 2 mm), as for the base.
    pub indenter_stiffness: f64,
    /// c, how far the femur stands clear of the undeformed surface where the knee stage has
    /// no contact [mm] (> 0). Default 0.5, a kneeplan choice: the indentation p/k at 5 MPa is
    /// 0.53 mm, so the femur withdraws by about as much as it pressed.
    pub clearance_mm: f64,
}

impl Default for MeniscusSupport {
    fn default() -> Self {
        MeniscusSupport {
            base_normal_stiffness: CARTILAGE_FOUNDATION,
            base_tangential_stiffness: 0.05,
            horn_stiffness_n_per_mm: 2000.0,
            horn_fraction: 0.1,
            min_thickness_mm: 0.5,
            indenter_stiffness: CARTILAGE_FOUNDATION,
            clearance_mm: 0.5,
        }
    }
}

impl MeniscusSupport {
    fn check(&self) -> Result<()> {
        let bad = |parameter: &'static str, value: f64, expected: &str| {
            Err(MsfeError::InvalidParameter {
                component: "meniscus support (SubmodelSettings::meniscus)".into(),
                parameter,
                value,
                expected: expected.into(),
            })
        };
        if !(self.base_normal_stiffness > 0.0 && self.base_normal_stiffness.is_finite()) {
            return bad(
                "base_normal_stiffness",
                self.base_normal_stiffness,
                "> 0 N/mm³",
            );
        }
        if !(self.base_tangential_stiffness >= 0.0 && self.base_tangential_stiffness.is_finite()) {
            return bad(
                "base_tangential_stiffness",
                self.base_tangential_stiffness,
                "≥ 0 N/mm³",
            );
        }
        if !(self.horn_stiffness_n_per_mm > 0.0 && self.horn_stiffness_n_per_mm.is_finite()) {
            return bad(
                "horn_stiffness_n_per_mm",
                self.horn_stiffness_n_per_mm,
                "> 0 N/mm",
            );
        }
        if !(self.horn_fraction > 0.0 && self.horn_fraction < 0.5) {
            return bad("horn_fraction", self.horn_fraction, "in (0, 0.5)");
        }
        if !(self.min_thickness_mm > 0.0 && self.min_thickness_mm.is_finite()) {
            return bad("min_thickness_mm", self.min_thickness_mm, "> 0 mm");
        }
        if !(self.indenter_stiffness > 0.0 && self.indenter_stiffness.is_finite()) {
            return bad("indenter_stiffness", self.indenter_stiffness, "> 0 N/mm³");
        }
        if !(self.clearance_mm > 0.0 && self.clearance_mm.is_finite()) {
            return bad("clearance_mm", self.clearance_mm, "> 0 mm");
        }
        Ok(())
    }
}

/// The circle fitted to a meniscus in the plateau plane, and its arc.
#[derive(Clone, Copy, Debug)]
pub struct MeniscusArc {
    /// The plateau frame (axes in the entry frame).
    rotation: Matrix3<f64>,
    origin: Vector3<f64>,
    /// Centre in the plateau plane [m] and radius [m].
    pub centre: [f64; 2],
    pub radius: f64,
    /// Angle where the arc starts [rad] and its span [rad].
    start: f64,
    pub span: f64,
}

impl MeniscusArc {
    /// Fits the circle and the arc to `points` (entry frame, m) in the plateau `frame`.
    pub fn fit(points: &[Vector3<f64>], frame: &Frame, name: &str) -> Result<MeniscusArc> {
        let rotation = frame.rotation();
        let origin = frame.origin();
        let local: Vec<[f64; 2]> = points
            .iter()
            .map(|p| {
                let l = rotation.transpose() * (p - origin);
                [l.x, l.y]
            })
            .collect();
        // Kåsa: [x y 1] (D E F)ᵀ = −(x² + y²) in least squares, by the normal equations
        // (centred coordinates keep them well conditioned).
        let n = local.len() as f64;
        let mean = local
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        for p in &local {
            let (x, y) = (p[0] - mean[0], p[1] - mean[1]);
            let a = Vector3::new(x, y, 1.0);
            ata += a * a.transpose();
            atb -= a * (x * x + y * y);
        }
        let sol = ata
            .lu()
            .solve(&atb)
            .filter(|s| s.iter().all(|v| v.is_finite()));
        let Some(s) = sol else {
            return Err(MsfeError::Invalid(format!(
                "{name}: no circle fits its {} nodes in the plateau plane (expected a crescent)",
                local.len()
            )));
        };
        let c = [mean[0] - s.x / 2.0, mean[1] - s.y / 2.0];
        let r2 = s.x * s.x / 4.0 + s.y * s.y / 4.0 - s.z;
        let radius = r2.max(0.0).sqrt();
        let mut angles: Vec<f64> = local
            .iter()
            .map(|p| (p[1] - c[1]).atan2(p[0] - c[0]))
            .collect();
        angles.sort_by(f64::total_cmp);
        // The largest gap between consecutive angles, the wrap-around one included.
        let tau = std::f64::consts::TAU;
        let mut gap = (angles[0] + tau - angles[angles.len() - 1], angles[0]);
        for w in angles.windows(2) {
            if w[1] - w[0] > gap.0 {
                gap = (w[1] - w[0], w[1]);
            }
        }
        if radius <= 0.0 || radius.is_nan() || gap.0 < 10f64.to_radians() {
            return Err(MsfeError::Invalid(format!(
                "{name}: its nodes leave no opening round the fitted centre (largest gap {:.1}°; expected a crescent with two horns)",
                gap.0.to_degrees()
            )));
        }
        Ok(MeniscusArc {
            rotation,
            origin,
            centre: c,
            radius,
            start: gap.1,
            span: tau - gap.0,
        })
    }

    fn polar(&self, p: &Vector3<f64>) -> (f64, f64, f64) {
        let l = self.rotation.transpose() * (p - self.origin);
        let (x, y) = (l.x - self.centre[0], l.y - self.centre[1]);
        (x, y, y.atan2(x))
    }

    /// The arc coordinate of `p` (entry frame), 0 at one horn and 1 at the other.
    pub fn arc_coordinate(&self, p: &Vector3<f64>) -> f64 {
        let (_, _, a) = self.polar(p);
        ((a - self.start).rem_euclid(std::f64::consts::TAU) / self.span).clamp(0.0, 1.0)
    }

    /// The circumferential direction at `p` (entry frame, unit).
    pub fn tangent(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let (x, y, _) = self.polar(p);
        let r = (x * x + y * y).sqrt().max(f64::MIN_POSITIVE);
        self.rotation * Vector3::new(-y / r, x / r, 0.0)
    }
}

/// Builds the sub-model of meniscus `structure` of `entry` (see the module docs).
pub(super) fn build(
    entry: &Entry,
    structure: &str,
    pressures: &JointPressures,
    material: Biphasic,
    settings: &SubmodelSettings,
) -> Result<Submodel> {
    let support = &settings.meniscus;
    support.check()?;
    let atlas_err = |e: atlas::AtlasError| MsfeError::Invalid(e.to_string());
    let superior = format!("{structure}_superior");
    let surface = entry.mesh(&superior).map_err(|e| {
        MsfeError::Invalid(format!(
            "{e} (the {structure} sub-model needs its superior articular surface)"
        ))
    })?;
    let inferior = format!("{structure}_inferior");
    let base_name = if entry.meshes.contains_key(&inferior) {
        inferior
    } else {
        "tibial_cartilage".to_string()
    };
    let base = entry.mesh(&base_name).map_err(atlas_err)?;
    let per_triangle = pressures.on_structure(&superior, &entry.meshes)?;
    let plateau = entry.manifest.landmarks.tibial.ok_or_else(|| {
        MsfeError::Invalid(format!(
            "atlas entry '{}' has no tibial plateau frame to orient its {structure}",
            entry.manifest.id
        ))
    })?;
    // Thickness along the plateau normal down to the base (the rim may overhang it: there,
    // the height above the base's nearest point).
    let up = Vector3::from(plateau.frame.z);
    let bvh = Bvh::new(&base.vertices, &base.triangles).map_err(atlas_err)?;
    let thickness_m: Vec<f64> = surface
        .vertices
        .iter()
        .map(|p| {
            bvh.ray(p, &-up, 0.0, f64::INFINITY)
                .map(|h| h.t)
                .or_else(|| {
                    bvh.closest_point(p, f64::INFINITY)
                        .map(|c| (p - c.point).dot(&up))
                })
                .unwrap_or(0.0)
                .max(0.0)
        })
        .collect();
    let vs = VolumeSettings {
        layers: settings.layers,
        target_elements: Some(settings.elements),
        min_thickness_m: support.min_thickness_mm * 1e-3,
        thickness: ThicknessSource::Map { thickness_m },
        ..VolumeSettings::default()
    };
    let vm = atlas::volume::extrude(surface, None, &vs, structure).map_err(atlas_err)?;
    let mut mesh = Mesh::from_volume(&vm, 0, Vector3::y())?;
    mesh.name = format!("{} {structure}: {}", entry.manifest.id, mesh.name);
    let nv = vm.nodes.len() / (vm.layers + 1);
    let arc = MeniscusArc::fit(&vm.nodes[..nv], &plateau.frame, structure)?;

    // Circumferential fibrils, element by element.
    for (e, el) in mesh.elements.iter_mut().enumerate() {
        let c = vm.elements[e]
            .iter()
            .map(|&i| vm.nodes[i])
            .sum::<Vector3<f64>>()
            / 6.0;
        el.axes =
            frame_from(&el.axes.column(2).into_owned(), &arc.tangent(&c)).ok_or_else(|| {
                MsfeError::Invalid(format!("{structure}: element {e} has no thickness"))
            })?;
    }

    // The side faces (rim, inner edge, horn ends: the wedges' quadrilaterals); the horn ends
    // are those facing along the arc within `horn_fraction` of its ends.
    let nodes_m: Vec<Vector3<f64>> = mesh.nodes.iter().map(|x| x * 1e-3).collect();
    let side: Vec<Face> = mesh
        .boundary_faces()
        .into_iter()
        .filter(|f| f.kind == FaceKind::Quad4)
        .collect();
    let horn_of: Vec<Option<usize>> = side
        .iter()
        .map(|f| {
            let x: Vec<Vector3<f64>> = f.nodes.iter().map(|&i| nodes_m[i]).collect();
            let c = x.iter().sum::<Vector3<f64>>() / x.len() as f64;
            let n = (x[2] - x[0]).cross(&(x[3] - x[1]));
            let along = n.dot(&arc.tangent(&c)).abs() > 0.5 * n.norm();
            let s = arc.arc_coordinate(&c);
            match (
                along,
                s < support.horn_fraction,
                s > 1.0 - support.horn_fraction,
            ) {
                (true, true, _) => Some(0),
                (true, _, true) => Some(1),
                _ => None,
            }
        })
        .collect();
    let quad_area = |f: &Face| {
        let x: Vec<Vector3<f64>> = f.nodes.iter().map(|&i| mesh.nodes[i]).collect();
        0.5 * (x[2] - x[0]).cross(&(x[3] - x[1])).norm()
    };
    let mut horn_area = [0.0; 2];
    for (f, h) in side.iter().zip(&horn_of) {
        if let Some(h) = h {
            horn_area[*h] += quad_area(f);
        }
    }
    if horn_area.iter().any(|a| *a <= 0.0) {
        return Err(MsfeError::Invalid(format!(
            "{structure}: no side face at an end of its arc (within {} of it, facing along it) to attach a horn; horn end areas {:.1} and {:.1} mm²",
            support.horn_fraction, horn_area[0], horn_area[1]
        )));
    }
    let horn_k: Vec<f64> = horn_of
        .iter()
        .map(|h| h.map_or(0.0, |h| support.horn_stiffness_n_per_mm / horn_area[h]))
        .collect();
    let base = ElasticFoundation {
        face_set: "base".into(),
        normal_stiffness: SetValues::Uniform(support.base_normal_stiffness),
        tangential_stiffness: SetValues::Uniform(support.base_tangential_stiffness),
    };
    let roots = ElasticFoundation {
        face_set: "side".into(),
        normal_stiffness: SetValues::PerMember(horn_k.clone()),
        tangential_stiffness: SetValues::PerMember(horn_k),
    };
    // The extrusion's "bone" is the base here.
    if let Some(f) = mesh.face_sets.remove("bone") {
        mesh.face_sets.insert("base".into(), f);
    }
    if let Some(n) = mesh.node_sets.remove("bone") {
        mesh.node_sets.insert("base".into(), n);
    }
    mesh.face_sets.insert("side".into(), side);

    let (face_pressure, nearest) = articular_pressures(surface, &vm, &per_triangle)?;
    let (t0, times) = model_times(pressures, settings);
    let mut drainage = drainage_films(&face_pressure, &times, settings)?;
    let clear = -support.indenter_stiffness * support.clearance_mm;
    let femur = CompliantPressure {
        face_set: "articular".into(),
        stiffness: SetValues::Uniform(support.indenter_stiffness),
        terms: face_pressure
            .iter()
            .enumerate()
            .map(|(k, p)| {
                Ok(PressureTerm {
                    value: SetValues::PerMember(
                        p.iter()
                            .map(|&v| {
                                if v < settings.contact_threshold_mpa {
                                    clear
                                } else {
                                    v
                                }
                            })
                            .collect(),
                    ),
                    curve: hat(&times, k)?,
                })
            })
            .collect::<Result<_>>()?,
    };
    drainage.push(DrainageFilm {
        face_set: "side".into(),
        conductance: SetValues::Uniform(settings.drainage_conductance),
        curve: LoadCurve::constant(1.0),
    });
    let model = Model {
        mesh,
        materials: vec![material],
        displacements: Vec::new(),
        pressures: Vec::new(),
        tractions: Vec::new(),
        drainage,
        foundations: vec![base, roots],
        compliant_pressures: vec![femur],
        reaction_sets: Vec::new(),
    };
    model.check()?;
    let element_regions = element_regions(entry, &superior, &vm, &nearest)?;
    Ok(Submodel {
        structure: structure.to_string(),
        model,
        volume: vm,
        times,
        t0,
        face_pressure,
        element_regions,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plateau() -> Frame {
        // A frame turned 30° about z and shifted: the fit works in its plane.
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        Frame {
            origin: [0.01, -0.02, 0.005],
            x: [c, s, 0.0],
            y: [-s, c, 0.0],
            z: [0.0, 0.0, 1.0],
        }
    }

    #[test]
    fn a_crescent_gives_its_circle_arc_and_tangent() {
        let f = plateau();
        let (centre, radius) = ([0.003, 0.004], 0.02);
        // A 240° arc, opening centred on local +x, 1 mm above the plane.
        let points: Vec<Vector3<f64>> = (0..=48)
            .map(|i| {
                let a = 60f64.to_radians() + 240f64.to_radians() * i as f64 / 48.0;
                let l = Vector3::new(
                    centre[0] + radius * a.cos(),
                    centre[1] + radius * a.sin(),
                    0.001,
                );
                f.rotation() * l + f.origin()
            })
            .collect();
        let arc = MeniscusArc::fit(&points, &f, "test").unwrap();
        // Points on a circle: Kåsa's fit is exact (round-off of the 3 × 3 normal equations).
        assert!((arc.centre[0] - centre[0]).abs() < 1e-12);
        assert!((arc.centre[1] - centre[1]).abs() < 1e-12);
        assert!((arc.radius - radius).abs() < 1e-12, "{}", arc.radius);
        assert!((arc.span.to_degrees() - 240.0).abs() < 1e-9);
        // The ends are 0 and 1, the middle ½; the tangent is perpendicular to the radius.
        let s: Vec<f64> = points.iter().map(|p| arc.arc_coordinate(p)).collect();
        assert!(s[0] < 1e-12 && s[48] > 1.0 - 1e-12, "{} {}", s[0], s[48]);
        assert!((s[24] - 0.5).abs() < 1e-12);
        for p in &points {
            let l = f.rotation().transpose() * (p - f.origin());
            let r = Vector3::new(l.x - centre[0], l.y - centre[1], 0.0);
            let t = f.rotation().transpose() * arc.tangent(p);
            assert!(t.dot(&r).abs() < 1e-12 && (t.norm() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn a_full_ring_has_no_horns() {
        let f = plateau();
        let points: Vec<Vector3<f64>> = (0..72)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / 72.0;
                f.rotation() * Vector3::new(0.02 * a.cos(), 0.02 * a.sin(), 0.0) + f.origin()
            })
            .collect();
        let e = MeniscusArc::fit(&points, &f, "ring")
            .unwrap_err()
            .to_string();
        assert!(e.contains("ring") && e.contains("no opening"), "{e}");
    }

    #[test]
    fn bad_supports_are_named() {
        for (s, name) in [
            (
                MeniscusSupport {
                    base_normal_stiffness: 0.0,
                    ..MeniscusSupport::default()
                },
                "base_normal_stiffness",
            ),
            (
                MeniscusSupport {
                    horn_fraction: 0.5,
                    ..MeniscusSupport::default()
                },
                "horn_fraction",
            ),
            (
                MeniscusSupport {
                    base_tangential_stiffness: f64::NAN,
                    ..MeniscusSupport::default()
                },
                "base_tangential_stiffness",
            ),
            (
                MeniscusSupport {
                    indenter_stiffness: -1.0,
                    ..MeniscusSupport::default()
                },
                "indenter_stiffness",
            ),
            (
                MeniscusSupport {
                    clearance_mm: 0.0,
                    ..MeniscusSupport::default()
                },
                "clearance_mm",
            ),
        ] {
            let e = s.check().unwrap_err().to_string();
            assert!(e.contains(name), "{e}");
        }
        MeniscusSupport::default().check().unwrap();
    }
}
