//! Dynamically consistent trials: a trial's reactions made to agree with its motion on a
//! musculoskeletal model, so that inverse dynamics needs no residual forces at the pelvis.
//!
//! A template authors its kinematics and its reactions apart (each from its published
//! curves), and moves the pelvis as if it were the centre of mass; on a model with legs that
//! swing, the two disagree and the pelvis takes residual forces and moments of 10–50 % of
//! the body weight (the templates at their default doses, before this step). Here:
//!
//! 1. pelvis translations derived from the loads (`from = "loads"`) are moved so that the
//!    model's own centre of mass, not its pelvis, follows the loads' path:
//!    p(t) ← p(t) − (c(q(t)) − c̄), c the centre of mass of the model with its pelvis at the
//!    origin and c̄ its mean over the repetition;
//! 2. the supports' reactions are predicted from the motion ([`msfe::ms::fluit_2014`]): the
//!    wrench the motion needs, less the machines' known loads (sled, pedals, an ankle
//!    weight), shared among the contact points of the supports in contact, the template's
//!    authored reactions as the expected forces; a machine's seat (a fixture) takes what it
//!    must to hold the pelvis;
//! 3. where the motion needs a centre of pressure outside its supports, a residual is left:
//!    the kinematics are changed, RRA-style ([`msfe::ms::residual_reduction`], the pelvis's
//!    rotations and translations, the trunk, the hips, knees and ankles, by at most 10° or
//!    5 cm each from the template's curves), to carry the predicted reactions, each planted
//!    foot's heel and toe held where the motion put them (up to one offset per contact: the
//!    foot may be placed elsewhere, not slide), and the reactions are predicted again, for up
//!    to [`ROUNDS`] rounds while the residuals fall;
//! 4. what residual is left is measured against the bounds of Hicks et al. (2015): the peak
//!    residual force at most 5 % of the peak net external force, the peak residual moment at
//!    most 1 % of the centre-of-mass height times that force.
//!
//! Hicks JL, Uchida TK, Seth A, Rajagopal A, Delp SL. Is my model good enough? Best practices
//! for verification and validation of musculoskeletal models and simulations of movement.
//! *J Biomech Eng* 137(2):020905, 2015 (the bounds as Uchida & Delp's group apply them:
//! residual force over the peak net external force, residual moment over the centre-of-mass
//! height times that force).

use msfe::io::external_loads::ExternalLoads;
use msfe::io::sto::Table;
use msfe::ms::fluit_2014::{
    predict, root_coordinates, FrameReactions, GrfSettings, Support, SupportKind,
};
use msfe::ms::inverse_dynamics::{BodyLoad, InverseDynamics};
use msfe::ms::kinematics::Kinematics;
use msfe::ms::model::Model;
use msfe::ms::motion::{AccelerationMethod, Motion, MotionSettings};
use msfe::ms::residual_reduction::{reduce, Adjustable, Anchor, ReductionSettings, Target};
use msfe::ms::tools::external_loads_at;
use nalgebra::{Matrix6, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::error::{ExercisesError, Result};
use crate::instantiate::Trial;

/// Largest residual force over the peak net external force (Hicks et al. 2015).
pub const HICKS_FORCE_FRACTION: f64 = 0.05;

/// Largest residual moment over the centre-of-mass height times the peak net external force
/// (Hicks et al. 2015).
pub const HICKS_MOMENT_FRACTION: f64 = 0.01;

/// The coordinates the residual reduction may change: the pelvis's translations and
/// rotations, the trunk's pitch and roll, and each leg's hip flexion and adduction, knee and
/// ankle (the heel and toe of the supports that bear stay where they were).
pub const ADJUSTABLE: [&str; 16] = [
    "pelvis_tx",
    "pelvis_ty",
    "pelvis_tz",
    "pelvis_tilt",
    "pelvis_list",
    "pelvis_rotation",
    "lumbar_extension",
    "lumbar_bending",
    "hip_flexion_r",
    "hip_flexion_l",
    "hip_adduction_r",
    "hip_adduction_l",
    "knee_angle_r",
    "knee_angle_l",
    "ankle_angle_r",
    "ankle_angle_l",
];

/// Weight of a translation's change [per m²]: a kneeplan choice, [`CHANGE_WEIGHT`] scaled so
/// that moving the pelvis by 1 cm costs as much as turning a joint by 1°.
pub const TRANSLATION_CHANGE_WEIGHT: f64 = CHANGE_WEIGHT * 3.046;

/// Most rounds of prediction and residual reduction.
pub const ROUNDS: usize = 6;

/// Weight λ of each coordinate's change in the residual reduction [per rad², against
/// residuals in body weights]: a kneeplan choice. At 10⁻³ a change of 1° (0.017 rad) costs as
/// much as a residual of 0.06 % of body weight at one frame, so the reduction removes
/// residuals before it spares degrees, within its 10° limit.
pub const CHANGE_WEIGHT: f64 = 1e-3;

/// The pelvis residuals of a trial over its repetition, against Hicks et al.'s bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Residuals {
    /// Largest |residual force| [N].
    pub max_force_n: f64,
    /// Largest |residual moment| about the pelvis origin [N·m].
    pub max_moment_nm: f64,
    /// Largest |net external force| [N].
    pub peak_external_force_n: f64,
    /// Height of the model's centre of mass above its soles, standing [m].
    pub com_height_m: f64,
    /// max_force_n / peak_external_force_n [-] (infinite, `null` in JSON, without external
    /// loads).
    #[serde(with = "unbounded")]
    pub force_ratio: f64,
    /// max_moment_nm / (com_height_m · peak_external_force_n) [-] (infinite without
    /// external loads).
    #[serde(with = "unbounded")]
    pub moment_ratio: f64,
    /// Both ratios within [`HICKS_FORCE_FRACTION`] and [`HICKS_MOMENT_FRACTION`].
    pub passed: bool,
}

/// A ratio that is infinite where its denominator vanishes: `null` in JSON.
mod unbounded {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}

/// What [`consistent`] did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Consistency {
    /// With the template's own reactions.
    pub before: Residuals,
    /// With the predicted reactions.
    pub after: Residuals,
    /// Largest change of a pelvis translation that follows the centre of mass [mm].
    pub pelvis_shift_mm: f64,
    /// Per coordinate the residual reduction changed, its largest change [deg; mm for the
    /// pelvis translations].
    pub changes_deg: std::collections::BTreeMap<String, f64>,
    /// Rounds of prediction and reduction.
    pub rounds: usize,
    pub settings: GrfSettings,
}

/// The model's centre of mass [m], in ground, at `q`.
fn centre_of_mass(model: &Model, kin: &Kinematics, q: &[f64]) -> Vector3<f64> {
    let mut poses = Vec::new();
    kin.body_poses(model, q, &mut poses);
    let (mut c, mut m) = (Vector3::zeros(), 0.0);
    for (b, body) in model.bodies.iter().enumerate() {
        if body.mass > 0.0 {
            c += body.mass * (poses[b].p + poses[b].r * body.mass_center);
            m += body.mass;
        }
    }
    if m > 0.0 {
        c / m
    } else {
        c
    }
}

/// Height of the model's centre of mass above the lowest of its soles (or body origins,
/// without feet) at the default pose [m].
pub fn com_height(model: &Model, height_m: f64) -> f64 {
    let kin = Kinematics::new(model);
    let q = model.default_q();
    let c = centre_of_mass(model, &kin, &q);
    let mut poses = Vec::new();
    kin.body_poses(model, &q, &mut poses);
    let mut low = f64::INFINITY;
    for (name, z) in [("calcn_r", 1.0), ("calcn_l", -1.0)] {
        if let Some(b) = model.body_id(name) {
            for p in crate::generic_model::FOOT_SOLE.points(height_m) {
                let g = poses[b.index()].point(&Vector3::new(p[0], p[1], z * p[2]));
                low = low.min(g.y);
            }
        }
    }
    if !low.is_finite() {
        low = poses
            .iter()
            .skip(1)
            .map(|p| p.p.y)
            .fold(f64::INFINITY, f64::min);
    }
    c.y - low
}

fn motion(model: &Model, kinematics: &Table) -> Result<Motion> {
    Ok(Motion::from_table(
        model,
        kinematics,
        MotionSettings {
            lowpass_hz: -1.0,
            window: None,
            acceleration: AccelerationMethod::SecondDerivative,
        },
    )?)
}

/// The pelvis residuals of `kinematics` under `loads` on `model` over [t0, t1].
pub fn residuals(
    model: &Model,
    kinematics: &Table,
    loads: &ExternalLoads,
    t0: f64,
    t1: f64,
    height_m: f64,
) -> Result<Residuals> {
    let m = motion(model, kinematics)?;
    let id = InverseDynamics::new(model);
    let root = root_coordinates(model);
    if root.len() != 6 {
        return Err(ExercisesError::Invalid(format!(
            "the model's root has {} free coordinates; residuals need a free (6-coordinate) pelvis",
            root.len()
        )));
    }
    let pelvis = model
        .joints
        .iter()
        .find(|j| j.parent.index() == 0)
        .map(|j| j.child);
    let (mut fmax, mut mmax, mut fext) = (0.0f64, 0.0f64, 0.0f64);
    for r in m.rows_in(t0, t1) {
        let fk = id.frame_kinematics(&m.q[r]);
        let ext = external_loads_at(model, loads, m.time[r], &fk.poses).0;
        let tau = id.solve(&fk, &m.q[r], &m.u[r], &m.udot[r], &ext);
        // τ_k = F·v_k + M_O·w_k over the root's unit twists: the residual wrench in ground.
        let mut s = Matrix6::zeros();
        for (k, c) in root.iter().enumerate() {
            for i in 0..3 {
                s[(k, i)] = fk.twist_v[c.index()][i];
                s[(k, 3 + i)] = fk.twist_w[c.index()][i];
            }
        }
        let b = Vector6::from_iterator(root.iter().map(|c| tau[c.index()]));
        let w = s.lu().solve(&b).ok_or_else(|| {
            ExercisesError::Invalid("the pelvis coordinates are singular at a frame".into())
        })?;
        let f = Vector3::new(w[0], w[1], w[2]);
        let m_o = Vector3::new(w[3], w[4], w[5]);
        let origin = pelvis.map(|p| fk.poses[p.index()].p).unwrap_or_default();
        fmax = fmax.max(f.norm());
        mmax = mmax.max((m_o - origin.cross(&f)).norm());
        let net: Vector3<f64> = ext.iter().map(|l: &BodyLoad| l.force).sum();
        fext = fext.max(net.norm());
    }
    let h = com_height(model, height_m);
    let force_ratio = if fext > 0.0 {
        fmax / fext
    } else {
        f64::INFINITY
    };
    let moment_ratio = if fext > 0.0 {
        mmax / (h * fext)
    } else {
        f64::INFINITY
    };
    Ok(Residuals {
        max_force_n: fmax,
        max_moment_nm: mmax,
        peak_external_force_n: fext,
        com_height_m: h,
        force_ratio,
        moment_ratio,
        passed: force_ratio <= HICKS_FORCE_FRACTION && moment_ratio <= HICKS_MOMENT_FRACTION,
    })
}

/// `trial` made dynamically consistent on `model` (the module docs' three steps); the
/// result records its residuals before and after in [`Trial::consistency`].
pub fn consistent(trial: &Trial, model: &Model, settings: &GrfSettings) -> Result<Trial> {
    let height = trial.height_m;
    let before = residuals(
        model,
        &trial.kinematics,
        &trial.external_loads,
        trial.t0,
        trial.t1,
        height,
    )?;
    let mut kin = trial.kinematics.clone();
    let mut shift = 0.0f64;
    if !trial.com_from_loads.is_empty() {
        let m = motion(model, &kin)?;
        let k = Kinematics::new(model);
        let axes: Vec<(usize, usize)> = trial
            .com_from_loads
            .iter()
            .filter_map(|c| {
                let axis = match c.as_str() {
                    "pelvis_tx" => 0,
                    "pelvis_ty" => 1,
                    "pelvis_tz" => 2,
                    _ => return None,
                };
                kin.column_index(c).map(|col| (axis, col))
            })
            .collect();
        let translations: Vec<usize> = ["pelvis_tx", "pelvis_ty", "pelvis_tz"]
            .iter()
            .filter_map(|c| model.coord_id(c).map(|id| id.index()))
            .collect();
        let offsets: Vec<Vector3<f64>> =
            m.q.iter()
                .map(|q| {
                    let mut q = q.clone();
                    for &i in &translations {
                        q[i] = 0.0;
                    }
                    centre_of_mass(model, &k, &q)
                })
                .collect();
        let rep = m.rows_in(trial.t0, trial.t1);
        let n = rep.len().saturating_sub(1).max(1);
        // The repetition's mean (its last row repeats the first of a periodic cycle).
        let mean: Vector3<f64> = rep
            .iter()
            .take(n)
            .map(|&r| offsets[r])
            .sum::<Vector3<f64>>()
            / n as f64;
        for (r, o) in offsets.iter().enumerate() {
            for &(axis, col) in &axes {
                let d = o[axis] - mean[axis];
                kin.columns[col][r] -= d;
                shift = shift.max(d.abs());
            }
        }
    }
    let (mut loads, _) = predicted(trial, model, &kin, settings)?;
    let mut after = residuals(model, &kin, &loads, trial.t0, trial.t1, height)?;
    let mut rounds = 0;
    let reduction = ReductionSettings::default();
    let adjustable: Vec<Adjustable> = ADJUSTABLE
        .iter()
        .filter(|c| kin.column_index(c).is_some() && model.coord_id(c).is_some())
        .map(|c| Adjustable {
            coordinate: c.to_string(),
            weight: if is_translation(c) {
                TRANSLATION_CHANGE_WEIGHT
            } else {
                CHANGE_WEIGHT
            },
        })
        .collect();
    let anchors = anchors(trial, model);
    // Where the motion needs a centre of pressure outside its supports, the prediction leaves
    // a residual: the kinematics change (RRA-style) to carry the predicted reactions, and the
    // reactions are predicted again.
    while !after.passed && rounds < ROUNDS {
        rounds += 1;
        let current = loads.clone();
        let loads_at = |t: f64, poses: &[msfe::ms::kinematics::Frame]| {
            external_loads_at(model, &current, t, poses).0
        };
        let target = Target {
            loads: &loads_at,
            t0: trial.t0,
            t1: trial.t1,
            periodic: trial.periodic,
            anchors: &anchors,
        };
        let red = reduce(model, &kin, &target, &adjustable, &reduction)?;
        let next = within_limits(&trial.kinematics, red.kinematics, &reduction);
        let (l, _) = predicted(trial, model, &next, settings)?;
        let r = residuals(model, &next, &l, trial.t0, trial.t1, height)?;
        if r.moment_ratio + r.force_ratio >= after.moment_ratio + after.force_ratio {
            break;
        }
        kin = next;
        loads = l;
        after = r;
    }
    let changes_deg = ADJUSTABLE
        .iter()
        .filter_map(|c| {
            let (a, b) = (trial.kinematics.column(c).ok()?, kin.column(c).ok()?);
            let d = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            let d = if is_translation(c) { 1e3 * d } else { d };
            (d > 0.0).then(|| (c.to_string(), d))
        })
        .collect();
    let mut out = trial.clone();
    out.kinematics = kin;
    out.external_loads = loads;
    out.consistency = Some(Consistency {
        before,
        after,
        pelvis_shift_mm: 1e3 * shift,
        changes_deg,
        rounds,
        settings: settings.clone(),
    });
    Ok(out)
}

/// The trial's loads with its supports' reactions predicted on `kin` (every load as before,
/// the supports' with their predicted force, centre of pressure in the body's frame and
/// moment), and the prediction's frames.
fn predicted(
    trial: &Trial,
    model: &Model,
    kin: &Table,
    settings: &GrfSettings,
) -> Result<(ExternalLoads, Vec<FrameReactions>)> {
    let m = motion(model, kin)?;
    let rows: Vec<usize> = (0..m.time.len()).collect();
    let ext = &trial.external_loads;
    let id = InverseDynamics::new(model);
    // The template's loads at every row, in ground.
    let raw: Vec<Vec<BodyLoad>> = rows
        .iter()
        .map(|&r| {
            let fk = id.frame_kinematics(&m.q[r]);
            external_loads_at(model, ext, m.time[r], &fk.poses).0
        })
        .collect();
    let index_of = |name: &str| ext.forces.iter().position(|f| f.name == name);
    let mut supports = Vec::new();
    let mut support_load = Vec::new();
    for s in &trial.supports {
        let i = index_of(&s.name).ok_or_else(|| {
            ExercisesError::Invalid(format!("support '{}' has no load in the trial", s.name))
        })?;
        let body = model.body_id(&s.body).ok_or_else(|| {
            ExercisesError::Invalid(format!(
                "support '{}' acts on '{}', which the model does not have",
                s.name, s.body
            ))
        })?;
        let points: Vec<Vector3<f64>> = s.patch.iter().map(|p| Vector3::from(*p)).collect();
        let (kind, active, expected) = if s.fixture {
            let point = points.first().copied().unwrap_or_default();
            (
                SupportKind::Fixture { point },
                vec![true; rows.len()],
                vec![None; rows.len()],
            )
        } else {
            let active: Vec<bool> = raw.iter().map(|l| l[i].force.y > 0.0).collect();
            if !active.iter().any(|a| *a) {
                continue;
            }
            let expected = raw
                .iter()
                .zip(&active)
                .map(|(l, a)| a.then_some(l[i].force))
                .collect();
            (
                SupportKind::Surface {
                    points,
                    normal: Vector3::y(),
                    offset: None,
                },
                active,
                expected,
            )
        };
        supports.push(Support {
            name: s.name.clone(),
            body,
            kind,
            active,
            expected,
        });
        support_load.push(i);
    }
    let known: Vec<usize> = (0..ext.forces.len())
        .filter(|i| !support_load.contains(i))
        .collect();
    let known_loads = |k: usize| known.iter().map(|&i| raw[k][i]).collect::<Vec<_>>();
    let reactions = predict(model, &m, &rows, &supports, &known_loads, settings)?;
    // The loads file: every load as before, the supports' with their predicted force, centre
    // of pressure (in the body's frame) and moment.
    let mut forces = Vec::new();
    let mut labels = Vec::new();
    for (i, f) in ext.forces.iter().enumerate() {
        let support = support_load.contains(&i);
        let mut spec = f.clone();
        spec.force_identifier = Some(format!("{}_v", f.name));
        spec.point_identifier = Some(format!("{}_p", f.name));
        spec.force_expressed_in_body = "ground".into();
        spec.point_expressed_in_body = f.applied_to_body.clone();
        spec.torque_identifier = support.then(|| format!("{}_t", f.name));
        for s in ["vx", "vy", "vz", "px", "py", "pz"] {
            labels.push(format!("{}_{s}", f.name));
        }
        if support {
            for s in ["tx", "ty", "tz"] {
                labels.push(format!("{}_{s}", f.name));
            }
        }
        forces.push(spec);
    }
    let mut data = Table::new(&ext.data.name, labels);
    data.description = "forces [N] and moments [N·m] in ground, points [m] in the frame of the body each acts on; the supports' predicted from the motion (Fluit et al. 2014)".into();
    for (k, &r) in rows.iter().enumerate() {
        let fk = id.frame_kinematics(&m.q[r]);
        let mut row = Vec::new();
        for (i, f) in ext.forces.iter().enumerate() {
            let body = model
                .body_id(&f.applied_to_body)
                .unwrap_or(msfe::ms::model::BodyId::GROUND);
            let inv = fk.poses[body.index()].inverse();
            match support_load.iter().position(|&j| j == i) {
                Some(s) => {
                    let re = &reactions[k].reactions[s];
                    row.extend_from_slice(re.force.as_slice());
                    row.extend_from_slice(inv.point(&re.point).as_slice());
                    row.extend_from_slice(re.moment.as_slice());
                }
                None => {
                    row.extend_from_slice(raw[k][i].force.as_slice());
                    row.extend_from_slice(inv.point(&raw[k][i].point).as_slice());
                }
            }
        }
        data.push_row(m.time[r], &row);
    }
    let external_loads = ExternalLoads::from_data(&ext.path, forces, data, None)?;
    Ok((external_loads, reactions))
}

fn is_translation(coordinate: &str) -> bool {
    matches!(coordinate, "pelvis_tx" | "pelvis_ty" | "pelvis_tz")
}

/// The ends of each bearing support's area's midline (a sole's heel and toe), held over the
/// support's intervals: the foot may not slide, pitch or yaw, but may roll about its long
/// axis, as the subtalar joint the model lacks would let it (a machine's fixture holds the
/// pelvis itself and has none).
fn anchors(trial: &Trial, model: &Model) -> Vec<Anchor> {
    let mut out = Vec::new();
    for s in trial.supports.iter().filter(|s| !s.fixture) {
        let Some(body) = model.body_id(&s.body) else {
            continue;
        };
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in &s.patch {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if s.patch.is_empty() {
            continue;
        }
        let (y, z) = (0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2]));
        for x in [lo[0], hi[0]] {
            out.push(Anchor {
                body,
                point: Vector3::new(x, y, z),
                intervals: s.intervals.clone(),
            });
        }
    }
    out
}

/// `next` with each adjustable coordinate's total change from `original` scaled down to the
/// reduction's limit where it exceeds it [the table's units].
fn within_limits(original: &Table, mut next: Table, r: &ReductionSettings) -> Table {
    let rotation = if next.in_degrees {
        r.max_rotation_deg
    } else {
        r.max_rotation_deg.to_radians()
    };
    for c in ADJUSTABLE {
        let limit = if is_translation(c) {
            r.max_translation_m
        } else {
            rotation
        };
        let (Some(i), Ok(o)) = (next.column_index(c), original.column(c)) else {
            continue;
        };
        let worst = next.columns[i]
            .iter()
            .zip(o)
            .map(|(n, o)| (n - o).abs())
            .fold(0.0, f64::max);
        if worst > limit {
            let k = limit / worst;
            for (n, o) in next.columns[i].iter_mut().zip(o) {
                *n = o + k * (*n - o);
            }
        }
    }
    next
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generic_model::scaled;
    use crate::instantiate::{instantiate_with, InstantiateSettings};
    use crate::library::library;
    use crate::subject::Subject;
    use crate::template::Dose;
    use atlas::dimensions::Side;

    fn trial_of(name: &str) -> (Trial, Model) {
        let subject = Subject::new("test", Side::Right, 73.0, 1.741).unwrap();
        let model = scaled(1.741, 73.0).unwrap();
        let template = library()
            .unwrap()
            .into_iter()
            .find(|t| t.name == name)
            .unwrap();
        let settings = InstantiateSettings {
            sample_hz: 50.0,
            ..Default::default()
        };
        let trial = instantiate_with(&template, &subject, &Dose::new(), &settings).unwrap();
        (trial, model)
    }

    #[test]
    fn walking_is_made_consistent_within_hicks_bounds() {
        let (trial, model) = trial_of("level_walking");
        let c = consistent(&trial, &model, &GrfSettings::default()).unwrap();
        let r = c.consistency.unwrap();
        // The template's authored reactions do not match its motion (issue 21: 16 % of the
        // peak force, 12 % moment); the predicted ones do, within Hicks et al.'s bounds.
        assert!(!r.before.passed && r.before.force_ratio > 0.05);
        assert!(r.after.passed, "{:?}", r.after);
        // The centre-of-mass consistent pelvis moves by millimetres, not centimetres.
        assert!(r.pelvis_shift_mm < 20.0, "{}", r.pelvis_shift_mm);
    }

    #[test]
    fn a_seated_trial_held_by_its_fixture_has_no_residual() {
        // The seat and backrest take any wrench the pelvis needs: the residual is the
        // prediction's round-off (its interior-point tolerance), not a physical quantity.
        let (trial, model) = trial_of("seated_knee_extension");
        let c = consistent(&trial, &model, &GrfSettings::default()).unwrap();
        let r = c.consistency.unwrap();
        assert!(
            r.after.force_ratio < 1e-4 && r.after.moment_ratio < 1e-4,
            "{r:?}"
        );
        assert_eq!(r.rounds, 0);
    }

    #[test]
    fn ratios_without_external_loads_are_null_in_json_and_read_back_infinite() {
        let r = Residuals {
            max_force_n: 1.0,
            max_moment_nm: 1.0,
            peak_external_force_n: 0.0,
            com_height_m: 1.0,
            force_ratio: f64::INFINITY,
            moment_ratio: f64::INFINITY,
            passed: false,
        };
        let text = serde_json::to_string(&r).unwrap();
        assert!(text.contains("\"force_ratio\":null"), "{text}");
        let back: Residuals = serde_json::from_str(&text).unwrap();
        assert!(back.force_ratio.is_infinite() && back.moment_ratio.is_infinite());
    }
}
