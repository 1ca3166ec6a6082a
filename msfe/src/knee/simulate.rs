//! A knee simulation over a trial: the inputs of every frame from a motion, muscle forces and
//! external loads, the equilibrium of each frame warm-started from the one before, and the
//! tables the knee stage writes.

use std::collections::BTreeMap;

use nalgebra::Vector3;

use super::equilibrium::{
    Equilibrium, FrameInputs, FrameResult, JointContact, PreviousFrame, SecondarySpeeds,
};
use crate::io::external_loads::ExternalLoads;
use crate::io::sto::{interp_linear, Table};
use crate::ms::model::{ActuatorKind, BodyId, CoordId, Model};
use crate::ms::motion::Motion;
use crate::ms::tools::external_loads_at;
use crate::{MsfeError, Result};

/// Where each column of a force table goes.
#[derive(Clone, Debug, Default)]
pub struct ForceMap {
    /// (column, muscle index).
    pub muscles: Vec<(usize, usize)>,
    /// (column, coordinate): generalized forces (reserve and coordinate actuators).
    pub coordinates: Vec<(usize, CoordId)>,
}

/// Maps the columns of a force table (`/forceset/<name>` or `<name>`) onto the model: a
/// muscle by its name, a coordinate actuator of the model by its name, or `<coordinate>_reserve`
/// (the reserve actuators COMAK adds, of unit optimal force). Any other column is refused by
/// name.
pub fn map_forces(model: &Model, table: &Table) -> Result<ForceMap> {
    let mut map = ForceMap::default();
    let mut unknown = Vec::new();
    for (c, label) in table.labels.iter().enumerate() {
        let name = label.strip_prefix("/forceset/").unwrap_or(label);
        if let Some(i) = model.muscle_index(name) {
            map.muscles.push((c, i));
        } else if let Some(a) = model.actuators.iter().find(|a| a.name == name) {
            if let ActuatorKind::Coordinate(k) = a.kind {
                map.coordinates.push((c, k));
            } else {
                unknown.push(name.to_string());
            }
        } else if let Some(k) = name
            .strip_suffix("_reserve")
            .and_then(|c| model.coord_id(c))
        {
            map.coordinates.push((c, k));
        } else {
            unknown.push(name.to_string());
        }
    }
    if !unknown.is_empty() {
        let shown: Vec<&str> = unknown.iter().take(8).map(String::as_str).collect();
        return Err(MsfeError::Invalid(format!(
            "{}: {} force column(s) name nothing in the model (no muscle, actuator or coordinate reserve): {}{}",
            table.path.display(),
            unknown.len(),
            shown.join(", "),
            if unknown.len() > 8 { ", …" } else { "" }
        )));
    }
    Ok(map)
}

/// The inputs of the frame at time `t`.
pub fn frame_inputs(
    model: &Model,
    motion: &Motion,
    forces: &Table,
    map: &ForceMap,
    external: Option<&ExternalLoads>,
    t: f64,
) -> FrameInputs {
    let nq = model.nq();
    let at = |rows: &Vec<Vec<f64>>, k: usize| -> f64 {
        let y: Vec<f64> = rows.iter().map(|r| r[k]).collect();
        interp_linear(&motion.time, &y, t)
    };
    let q: Vec<f64> = (0..nq).map(|k| at(&motion.q, k)).collect();
    let u: Vec<f64> = (0..nq).map(|k| at(&motion.u, k)).collect();
    let udot: Vec<f64> = (0..nq).map(|k| at(&motion.udot, k)).collect();
    let mut muscle_force = vec![0.0; model.muscles.len()];
    for &(c, i) in &map.muscles {
        muscle_force[i] = forces.interp(c, t);
    }
    let mut coordinate_force = vec![0.0; nq];
    for &(c, k) in &map.coordinates {
        coordinate_force[k.index()] += forces.interp(c, t);
    }
    let mut ext = Vec::new();
    if let Some(e) = external {
        let mut poses = Vec::new();
        crate::ms::kinematics::Kinematics::new(model).body_poses(model, &q, &mut poses);
        let (loads, _) = external_loads_at(model, e, t, &poses);
        ext = loads
            .into_iter()
            .filter(|l| l.body != BodyId::GROUND)
            .map(|l| (l.body, l.force, l.point, l.torque))
            .collect();
    }
    FrameInputs {
        q,
        u,
        udot,
        muscle_force,
        coordinate_force,
        external: ext,
        previous: None,
    }
}

/// Where the first frame starts: each secondary coordinate's value in the motion at `t0`
/// where the motion moves it (COMAK's IK writes its constraint functions' values), else the
/// model's default.
pub fn start_values(
    model: &Model,
    motion: &Motion,
    secondary: &[CoordId],
    t0: f64,
) -> BTreeMap<CoordId, f64> {
    secondary
        .iter()
        .map(|c| {
            let k = c.index();
            let column: Vec<f64> = motion.q.iter().map(|row| row[k]).collect();
            let moves = column.iter().any(|v| (v - column[0]).abs() > 1e-9);
            let v = if moves {
                interp_linear(&motion.time, &column, t0)
            } else {
                model.coordinates[k].default_value
            };
            (*c, v)
        })
        .collect()
}

/// Results of a simulation.
#[derive(Clone, Debug)]
pub struct Simulation {
    pub time: Vec<f64>,
    pub frames: Vec<FrameResult>,
}

/// The inputs a fraction `s` of the way from `a` to `b` (external loads from `b` when the two
/// frames do not carry the same loads; the frame before `b`'s).
fn blend(a: &FrameInputs, b: &FrameInputs, s: f64) -> FrameInputs {
    let mix = |x: &[f64], y: &[f64]| -> Vec<f64> {
        x.iter().zip(y).map(|(p, q)| p + s * (q - p)).collect()
    };
    let external = if a.external.len() == b.external.len()
        && a.external.iter().zip(&b.external).all(|(p, q)| p.0 == q.0)
    {
        a.external
            .iter()
            .zip(&b.external)
            .map(|(p, q)| {
                (
                    q.0,
                    p.1 + s * (q.1 - p.1),
                    p.2 + s * (q.2 - p.2),
                    p.3 + s * (q.3 - p.3),
                )
            })
            .collect()
    } else {
        b.external.clone()
    };
    FrameInputs {
        q: mix(&a.q, &b.q),
        u: mix(&a.u, &b.u),
        udot: mix(&a.udot, &b.udot),
        muscle_force: mix(&a.muscle_force, &b.muscle_force),
        coordinate_force: mix(&a.coordinate_force, &b.coordinate_force),
        external,
        previous: b.previous.clone(),
    }
}

/// Continuation substeps tried when a frame does not converge from the previous solution.
pub const SUBSTEPS: usize = 4;

/// Restarts of the first frame's solve (settling) when it has not converged.
pub const SETTLE_RESTARTS: usize = 4;

/// Sets the secondary coordinates of `inputs` to their values in `q`.
fn with_secondary(eq: &Equilibrium, inputs: &mut FrameInputs, q: &[f64]) {
    for c in &eq.secondary {
        inputs.q[c.index()] = q[c.index()];
    }
}

/// Solves a first frame from its secondary values in `inputs.q` (settling): restarted up to
/// [`SETTLE_RESTARTS`] times, from where the last attempt ended, while it has not converged.
pub fn settle(eq: &Equilibrium, inputs: &FrameInputs, contact: &dyn JointContact) -> FrameResult {
    let mut r = eq.solve_frame(inputs, contact);
    if !r.converged {
        if let Some(c) = settle_by_continuation(eq, inputs, contact) {
            if c.converged {
                return c;
            }
        }
    }
    let mut inputs = inputs.clone();
    for _ in 0..SETTLE_RESTARTS {
        if r.converged {
            break;
        }
        with_secondary(eq, &mut inputs, &r.q);
        r = eq.solve_frame(&inputs, contact);
    }
    r
}

/// Largest step of a prescribed rotation in [`settle_by_continuation`] [rad] (5°, as the
/// passive flexion sweep steps).
pub const CONTINUATION_STEP_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// A first frame far from the model's default pose (a trial that starts seated, at 95° of
/// flexion) solved by continuation: the prescribed coordinates start at their defaults and
/// move to those of `inputs` in steps of at most [`CONTINUATION_STEP_RAD`], each solve
/// starting from the one before. None when the pose is within one step of the default.
pub fn settle_by_continuation(
    eq: &Equilibrium,
    inputs: &FrameInputs,
    contact: &dyn JointContact,
) -> Option<FrameResult> {
    let m = eq.model;
    let q0 = m.default_q();
    let secondary: Vec<usize> = eq.secondary.iter().map(|c| c.index()).collect();
    let largest = m
        .coordinates
        .iter()
        .enumerate()
        .filter(|(i, c)| {
            !secondary.contains(i) && c.motion_type != crate::ms::model::MotionType::Translational
        })
        .map(|(i, _)| (inputs.q[i] - q0[i]).abs())
        .fold(0.0, f64::max);
    let n = (largest / CONTINUATION_STEP_RAD).ceil() as usize;
    if n < 2 {
        return None;
    }
    let mut start = inputs.clone();
    for (i, v) in q0.iter().enumerate() {
        if !secondary.contains(&i) {
            start.q[i] = *v;
        }
    }
    let mut r = eq.solve_frame(&start, contact);
    for k in 1..=n {
        let mut step = blend(&start, inputs, k as f64 / n as f64);
        with_secondary(eq, &mut step, &r.q);
        r = eq.solve_frame(&step, contact);
    }
    Some(r)
}

/// Solves `inputs` from `prev_q`, the solution of the frame with inputs `prev`; see
/// [`advance_from`].
pub fn advance(
    eq: &Equilibrium,
    prev: &FrameInputs,
    prev_q: &[f64],
    inputs: &FrameInputs,
    contact: &dyn JointContact,
) -> FrameResult {
    advance_from(eq, prev, prev_q, prev_q, inputs, contact)
}

/// Solves `inputs` from the secondary values in `start`, the frame before having inputs `prev`
/// and solution `prev_q`. When that does not converge, the frame is solved again by
/// continuation from `prev_q`: its inputs moved from `prev`'s in [`SUBSTEPS`] steps, each from
/// the step before.
pub fn advance_from(
    eq: &Equilibrium,
    prev: &FrameInputs,
    prev_q: &[f64],
    start: &[f64],
    inputs: &FrameInputs,
    contact: &dyn JointContact,
) -> FrameResult {
    let mut first = inputs.clone();
    with_secondary(eq, &mut first, start);
    let r = eq.solve_frame(&first, contact);
    if r.converged {
        return r;
    }
    let mut q = prev_q.to_vec();
    let mut last = r;
    for k in 1..=SUBSTEPS {
        let mut step = blend(prev, inputs, k as f64 / SUBSTEPS as f64);
        with_secondary(eq, &mut step, &q);
        last = eq.solve_frame(&step, contact);
        q = last.q.clone();
    }
    last
}

/// Muscle tension during COMAK's settling, as a fraction of each muscle's maximum isometric
/// force (`COMAKTool::equilibriateSecondaryCoordinates`).
pub const REST_MUSCLE_FRACTION: f64 = 0.02;

/// The loads of COMAK's settling simulation at the pose of `inputs`: every coordinate but the
/// secondary ones locked (zero speeds and accelerations), each enabled muscle at
/// [`REST_MUSCLE_FRACTION`] of its maximum isometric force, no reserve actuators and no
/// external loads (COMAK applies those after settling); gravity acts.
pub fn rest_inputs(model: &Model, inputs: &FrameInputs) -> FrameInputs {
    let nq = model.nq();
    FrameInputs {
        q: inputs.q.clone(),
        u: vec![0.0; nq],
        udot: vec![0.0; nq],
        muscle_force: model
            .muscles
            .iter()
            .map(|mu| {
                if mu.enabled {
                    REST_MUSCLE_FRACTION * mu.params.max_isometric_force()
                } else {
                    0.0
                }
            })
            .collect(),
        coordinate_force: vec![0.0; nq],
        external: Vec::new(),
        previous: None,
    }
}

/// Solves every time of `times` after the first by [`advance_from`] the last solution that
/// reached equilibrium (the one before, until a frame fails), extrapolated linearly in time
/// from the two before when both converged, with the secondary
/// speeds that `eq.settings.secondary_speeds` names. The first starts from `start`
/// (secondary coordinates): with backward-difference speeds, as COMAK does it, from the rest
/// state settled under [`rest_inputs`], that state being its frame before; with zero speeds
/// it is settled ([`settle`]) under its own loads. `progress` is called after each frame.
#[allow(clippy::too_many_arguments)]
pub fn run(
    eq: &Equilibrium,
    motion: &Motion,
    forces: &Table,
    map: &ForceMap,
    external: Option<&ExternalLoads>,
    times: &[f64],
    start: &BTreeMap<CoordId, f64>,
    contact: &dyn JointContact,
    progress: &mut dyn FnMut(usize),
) -> Simulation {
    let mut frames: Vec<FrameResult> = Vec::with_capacity(times.len());
    let mut previous: Option<(FrameInputs, Vec<f64>)> = None;
    let mut last_time = f64::NEG_INFINITY;
    // The last frames (time, coordinates), newest last, while they have converged.
    let mut converged: Vec<(f64, Vec<f64>)> = Vec::new();
    let mut any_converged = false;
    for (i, &t) in times.iter().enumerate() {
        let mut inputs = frame_inputs(eq.model, motion, forces, map, external, t);
        let r = match &previous {
            None => {
                for c in &eq.secondary {
                    if let Some(v) = start.get(c) {
                        inputs.q[c.index()] = *v;
                    }
                }
                let dt = times.get(1).map_or(0.0, |t1| t1 - t);
                if eq.settings.secondary_speeds == SecondarySpeeds::BackwardDifference && dt > 0.0 {
                    // COMAK's settling: the rest state is the frame before the first.
                    let rest_inputs = rest_inputs(eq.model, &inputs);
                    let rest = settle(eq, &rest_inputs, contact);
                    inputs.previous = Some(PreviousFrame {
                        q: rest.q.clone(),
                        dt,
                    });
                    advance_from(eq, &rest_inputs, &rest.q, &rest.q, &inputs, contact)
                } else {
                    settle(eq, &inputs, contact)
                }
            }
            Some((prev_inputs, prev_q)) => {
                if eq.settings.secondary_speeds == SecondarySpeeds::BackwardDifference
                    && t > last_time
                {
                    inputs.previous = Some(PreviousFrame {
                        q: prev_q.clone(),
                        dt: t - last_time,
                    });
                }
                let mut guess = prev_q.clone();
                if let [(t2, q2), (t1, q1)] = &converged[..] {
                    if t1 > t2 {
                        let s = (t - t1) / (t1 - t2);
                        for c in &eq.secondary {
                            let k = c.index();
                            guess[k] = q1[k] + s * (q1[k] - q2[k]);
                        }
                    }
                }
                advance_from(eq, prev_inputs, prev_q, &guess, &inputs, contact)
            }
        };
        with_secondary(eq, &mut inputs, &r.q);
        // A frame that did not reach equilibrium is not continued from: the next starts
        // from the last that did (a runaway iterate would otherwise seed every later frame,
        // as when the patella left the trochlea in sit-to-stand and the knee never came back).
        if r.converged || !any_converged {
            previous = Some((inputs, r.q.clone()));
            last_time = t;
        }
        any_converged |= r.converged;
        if r.converged {
            converged.push((t, r.q.clone()));
            if converged.len() > 2 {
                converged.remove(0);
            }
        } else {
            converged.clear();
        }
        frames.push(r);
        progress(i);
    }
    Simulation {
        time: times.to_vec(),
        frames,
    }
}

/// The coordinates of a simulation as a table (`inDegrees=yes`).
pub fn coordinate_table(model: &Model, coords: &[CoordId], sim: &Simulation) -> Table {
    let labels = coords
        .iter()
        .map(|c| model.coordinates[c.index()].name.clone())
        .collect();
    let mut t = Table::new("knee coordinates", labels);
    t.in_degrees = true;
    for (time, f) in sim.time.iter().zip(&sim.frames) {
        let row: Vec<f64> = coords
            .iter()
            .map(|c| {
                let v = f.q[c.index()];
                if model.coordinates[c.index()]
                    .motion_type
                    .in_degrees_in_files()
                {
                    v.to_degrees()
                } else {
                    v
                }
            })
            .collect();
        t.push_row(*time, &row);
    }
    t
}

/// A unit vector's components, for tables.
pub fn components(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}
