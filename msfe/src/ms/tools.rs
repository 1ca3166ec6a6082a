//! The OpenSim tools kneeplan reproduces, over whole trials: inverse kinematics, muscle
//! analysis, inverse dynamics and static optimisation. Each takes its inputs as data and returns OpenSim
//! storage tables named as OpenSim names its result files.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use rayon::prelude::*;

use super::inverse_dynamics::{BodyLoad, InverseDynamics};
use super::inverse_kinematics::{
    IkFrame, IkSettings, InverseKinematics, TrackedCoordinate, TrackedMarker,
};
use super::kinematics::Frame;
use super::model::{BodyId, CoordId, Model, MotionType};
use super::motion::{AccelerationMethod, Motion, MotionSettings};
use super::muscle::Muscle;
use super::muscle_analysis::PathEvaluator;
use super::static_optimization::{FrameStatus, SoFrame, SoSettings, StaticOptimization};
use crate::io::external_loads::ExternalLoads;
use crate::io::osim::{append_force_set_file, read_osim};
use crate::io::setup::{AnalyzeSetup, CoordinateTarget, IkTaskSet, InverseDynamicsSetup};
use crate::io::sto::{read_sto, Table};
use crate::io::trc::MarkerTrajectories;
use crate::{MsfeError, Result};

/// Activation at which muscle analysis reports fibre and tendon lengths (OpenSim's default
/// `default_activation`): the fibre–tendon static equilibrium at this activation.
pub const DEFAULT_ACTIVATION: f64 = 0.05;

/// Everything a trial analysis reads.
pub struct Trial {
    pub name: String,
    pub model: Model,
    pub coordinates: Table,
    pub external_loads: Option<ExternalLoads>,
    pub t0: f64,
    pub t1: f64,
    /// Low-pass cut-off for the coordinates [Hz]; negative for none.
    pub lowpass_hz: f64,
    pub results_directory: PathBuf,
    pub precision: usize,
}

impl Trial {
    /// The trial's coordinates with speeds and accelerations over [t0, t1], filtered as
    /// the trial asks.
    pub fn motion(&self, acceleration: AccelerationMethod) -> Result<Motion> {
        Motion::from_table(
            &self.model,
            &self.coordinates,
            MotionSettings {
                lowpass_hz: self.lowpass_hz,
                acceleration,
                window: Some((self.t0, self.t1)),
            },
        )
    }
}

/// The files a trial is made of, as paths.
#[derive(Clone, Debug, Default)]
pub struct TrialFiles {
    pub name: String,
    pub model: PathBuf,
    pub force_set_files: Vec<PathBuf>,
    pub replace_force_set: bool,
    pub coordinates: PathBuf,
    pub external_loads: Option<PathBuf>,
    pub t0: Option<f64>,
    pub t1: Option<f64>,
    pub lowpass_hz: f64,
    pub results_directory: PathBuf,
    pub precision: usize,
}

impl TrialFiles {
    pub fn from_analyze(s: &AnalyzeSetup) -> TrialFiles {
        TrialFiles {
            name: s.name.clone(),
            model: s.model_file.clone(),
            force_set_files: s.force_set_files.clone(),
            replace_force_set: s.replace_force_set,
            coordinates: s.coordinates_file.clone().unwrap_or_default(),
            external_loads: s.external_loads_file.clone(),
            t0: s.initial_time.is_finite().then_some(s.initial_time),
            t1: s.final_time.is_finite().then_some(s.final_time),
            lowpass_hz: s.lowpass_cutoff_frequency_for_coordinates,
            results_directory: s.results_directory.clone(),
            precision: s.output_precision,
        }
    }

    pub fn from_inverse_dynamics(s: &InverseDynamicsSetup) -> TrialFiles {
        TrialFiles {
            name: s.name.clone(),
            model: s.model_file.clone(),
            coordinates: s.coordinates_file.clone(),
            external_loads: s.external_loads_file.clone(),
            t0: s.time_range[0].is_finite().then_some(s.time_range[0]),
            t1: s.time_range[1].is_finite().then_some(s.time_range[1]),
            lowpass_hz: s.lowpass_cutoff_frequency_for_coordinates,
            results_directory: s.results_directory.clone(),
            precision: 8,
            ..Default::default()
        }
    }

    /// Reads the files.
    pub fn load(&self) -> Result<Trial> {
        // The model and coordinates are read beside the (usually larger) external loads.
        let window = self.t0.zip(self.t1);
        let (first, loads) = rayon::join(
            || -> Result<(Model, Table)> {
                let mut model = read_osim(&self.model)?;
                for (k, f) in self.force_set_files.iter().enumerate() {
                    append_force_set_file(&mut model, f, self.replace_force_set && k == 0)?;
                }
                Ok((model, read_sto(&self.coordinates)?))
            },
            || {
                self.external_loads
                    .as_ref()
                    .map(|p| ExternalLoads::read(p, window))
            },
        );
        let (model, coordinates) = first?;
        let (a, b) = (
            coordinates.time[0],
            coordinates.time[coordinates.nrows() - 1],
        );
        let t0 = self.t0.unwrap_or(a);
        let t1 = self.t1.unwrap_or(b);
        coordinates.check_range(t0, t1)?;
        let external_loads = match loads {
            Some(e) => {
                let e = e?;
                e.data.check_range(t0, t1)?;
                for f in &e.forces {
                    for body in [
                        &f.applied_to_body,
                        &f.force_expressed_in_body,
                        &f.point_expressed_in_body,
                    ] {
                        if model.body_id(body).is_none() {
                            return Err(MsfeError::NotFound {
                                path: e.path.clone(),
                                what: "body",
                                name: body.clone(),
                                context: format!(
                                    " (external force '{}'; the model has no such body)",
                                    f.name
                                ),
                            });
                        }
                    }
                }
                Some(e)
            }
            None => None,
        };
        Ok(Trial {
            name: self.name.clone(),
            model,
            coordinates,
            external_loads,
            t0,
            t1,
            lowpass_hz: self.lowpass_hz,
            results_directory: self.results_directory.clone(),
            precision: self.precision.max(1),
        })
    }
}

/// External loads at time `t` in ground, and OpenSim's record values of each
/// (force, point in the applied body, torque).
pub fn external_loads_at(
    model: &Model,
    ext: &ExternalLoads,
    t: f64,
    poses: &[Frame],
) -> (Vec<BodyLoad>, Vec<f64>) {
    let mut loads = Vec::new();
    let mut record = Vec::new();
    for (i, spec) in ext.forces.iter().enumerate() {
        let s = ext.sample(i, t);
        let body = model
            .body_id(&spec.applied_to_body)
            .unwrap_or(BodyId::GROUND);
        let fb = poses[model
            .body_id(&spec.force_expressed_in_body)
            .unwrap_or(BodyId::GROUND)
            .index()];
        let pb = poses[model
            .body_id(&spec.point_expressed_in_body)
            .unwrap_or(BodyId::GROUND)
            .index()];
        let ab = poses[body.index()];
        let force = s
            .force
            .map(|f| fb.r * Vector3::from(f))
            .unwrap_or_else(Vector3::zeros);
        let point_g = s.point.map(|p| pb.point(&Vector3::from(p))).unwrap_or(ab.p);
        let torque = s
            .torque
            .map(|t| fb.r * Vector3::from(t))
            .unwrap_or_else(Vector3::zeros);
        if s.force.is_some() {
            record.extend_from_slice(force.as_slice());
            if s.point.is_some() {
                let local = ab.inverse().point(&point_g);
                record.extend_from_slice(local.as_slice());
            }
        }
        if s.torque.is_some() {
            record.extend_from_slice(torque.as_slice());
        }
        loads.push(BodyLoad {
            body,
            force,
            point: point_g,
            torque,
        });
    }
    (loads, record)
}

/// Record labels of the external loads, as OpenSim's force reporter names them.
pub fn external_load_labels(ext: &ExternalLoads) -> Vec<String> {
    let mut out = Vec::new();
    for f in &ext.forces {
        let base = format!("{}_{}", f.applied_to_body, f.name);
        if f.force_identifier.is_some() {
            out.extend(["Fx", "Fy", "Fz"].iter().map(|s| format!("{base}_{s}")));
            if f.point_identifier.is_some() {
                out.extend(["px", "py", "pz"].iter().map(|s| format!("{base}_{s}")));
            }
        }
        if f.torque_identifier.is_some() {
            out.extend(["Tx", "Ty", "Tz"].iter().map(|s| format!("{base}_{s}")));
        }
    }
    out
}

/// The rows an OpenSim analysis records: the first and last in [t0, t1] and, between
/// them, every row whose index is a multiple of `step_interval`.
pub fn recorded_rows(motion: &Motion, t0: f64, t1: f64, step_interval: usize) -> Vec<usize> {
    let rows = motion.rows_in(t0, t1);
    let k = step_interval.max(1);
    let n = rows.len();
    rows.iter()
        .enumerate()
        .filter(|(i, r)| *i == 0 || *i + 1 == n || motion.step[**r].is_multiple_of(k))
        .map(|(_, r)| *r)
        .collect()
}

/// Results of a muscle analysis: `(file suffix, table)`, e.g. `("Length", …)`,
/// `("MomentArm_knee_angle_r", …)`.
pub fn muscle_analysis(
    trial: &Trial,
    muscles: &[String],
    coords: &[String],
    step_interval: usize,
) -> Result<Vec<(String, Table)>> {
    let model = &trial.model;
    let motion = trial.motion(AccelerationMethod::SplineOfSpeeds)?;
    let rows = recorded_rows(&motion, trial.t0, trial.t1, step_interval);
    let midx: Vec<usize> = if muscles.is_empty() {
        (0..model.muscles.len()).collect()
    } else {
        muscles
            .iter()
            .map(|n| {
                model.muscle_index(n).ok_or_else(|| MsfeError::NotFound {
                    path: PathBuf::from(&model.name),
                    what: "muscle",
                    name: n.clone(),
                    context: " (in the muscle list)".into(),
                })
            })
            .collect::<Result<_>>()?
    };
    let cids: Vec<CoordId> = if coords.is_empty() {
        (0..model.nq()).map(|i| CoordId(i as u32)).collect()
    } else {
        coords
            .iter()
            .map(|n| {
                model.coord_id(n).ok_or_else(|| MsfeError::NotFound {
                    path: PathBuf::from(&model.name),
                    what: "coordinate",
                    name: n.clone(),
                    context: " (in the moment-arm coordinate list)".into(),
                })
            })
            .collect::<Result<_>>()?
    };
    let laws = midx
        .iter()
        .map(|&i| Muscle::new(&model.muscles[i].name, &model.muscles[i].params))
        .collect::<Result<Vec<_>>>()?;
    let labels: Vec<String> = midx
        .iter()
        .map(|&i| model.muscles[i].name.clone())
        .collect();
    let nm = model.muscles.len();
    // Per row: lengths and moment arms (in parallel over rows).
    let per_row: Vec<(Vec<f64>, Vec<Vec<f64>>)> = rows
        .par_iter()
        .map_init(
            || PathEvaluator::new(model),
            |pe, &r| {
                let mut l = vec![0.0; nm];
                pe.lengths(&motion.q[r], &mut l);
                let mut arms = vec![vec![0.0; nm]; cids.len()];
                pe.moment_arms(&motion.q[r], &cids, &mut arms);
                (l, arms)
            },
        )
        .collect();
    let mk = |suffix: &str| {
        let mut t = Table::new(
            &format!("{}_MuscleAnalysis_{suffix}", trial.name),
            labels.clone(),
        );
        t.description = format!("{suffix} of each muscle (SI units), computed by kneeplan.");
        t
    };
    let mut length = mk("Length");
    let mut fiber = mk("FiberLength");
    let mut tendon = mk("TendonLength");
    let mut arm_tables: Vec<Table> = cids
        .iter()
        .map(|c| mk(&format!("MomentArm_{}", model.coordinates[c.index()].name)))
        .collect();
    for (k, &r) in rows.iter().enumerate() {
        let t = motion.time[r];
        let (l, arms) = &per_row[k];
        let lrow: Vec<f64> = midx.iter().map(|&i| l[i]).collect();
        length.push_row(t, &lrow);
        let mut frow = Vec::with_capacity(midx.len());
        let mut trow = Vec::with_capacity(midx.len());
        for (j, &i) in midx.iter().enumerate() {
            let act = DEFAULT_ACTIVATION.max(laws[j].minimum_activation());
            match laws[j].static_equilibrium(act, l[i]) {
                Ok(e) => {
                    frow.push(e.fiber_length);
                    trow.push(e.tendon_length);
                }
                Err(_) => {
                    let st = laws[j].rigid_tendon(l[i], 0.0);
                    frow.push(st.fiber_length);
                    trow.push(st.tendon_length);
                }
            }
        }
        fiber.push_row(t, &frow);
        tendon.push_row(t, &trow);
        for (c, tab) in arm_tables.iter_mut().enumerate() {
            let row: Vec<f64> = midx.iter().map(|&i| arms[c][i]).collect();
            tab.push_row(t, &row);
        }
    }
    let mut out = vec![
        ("Length".to_string(), length),
        ("FiberLength".to_string(), fiber),
        ("TendonLength".to_string(), tendon),
    ];
    for (c, tab) in cids.iter().zip(arm_tables) {
        out.push((
            format!("MomentArm_{}", model.coordinates[c.index()].name),
            tab,
        ));
    }
    Ok(out)
}

/// Inverse dynamics of a trial: OpenSim's `inverse_dynamics.sto` (columns
/// `<coordinate>_moment` or `_force`).
pub fn inverse_dynamics(trial: &Trial) -> Result<Table> {
    let model = &trial.model;
    let motion = trial.motion(AccelerationMethod::SecondDerivative)?;
    let rows = motion.rows_in(trial.t0, trial.t1);
    let id = InverseDynamics::new(model);
    let labels: Vec<String> = model
        .coordinates
        .iter()
        .map(|c| {
            format!(
                "{}_{}",
                c.name,
                if c.motion_type == MotionType::Translational {
                    "force"
                } else {
                    "moment"
                }
            )
        })
        .collect();
    let taus: Vec<Vec<f64>> = rows
        .par_iter()
        .map(|&r| {
            let fk = id.frame_kinematics(&motion.q[r]);
            let loads = match &trial.external_loads {
                Some(e) => external_loads_at(model, e, motion.time[r], &fk.poses).0,
                None => Vec::new(),
            };
            id.solve(&fk, &motion.q[r], &motion.u[r], &motion.udot[r], &loads)
        })
        .collect();
    let mut t = Table::new("Inverse Dynamics Generalized Forces", labels);
    for (k, &r) in rows.iter().enumerate() {
        t.push_row(motion.time[r], &taus[k]);
    }
    Ok(t)
}

/// Results of a static optimisation run.
pub struct SoRun {
    pub activation: Table,
    pub force: Table,
    pub frames: Vec<SoFrame>,
}

impl SoRun {
    /// Frames whose solve did not succeed: (time, status, residual).
    pub fn failures(&self) -> Vec<(f64, String, f64)> {
        self.frames
            .iter()
            .filter_map(|f| match &f.status {
                FrameStatus::Failed(s) => Some((f.time, s.clone(), f.residual)),
                _ => None,
            })
            .collect()
    }
}

/// Static optimisation of a trial.
pub fn static_optimization(
    trial: &Trial,
    settings: &SoSettings,
    step_interval: usize,
) -> Result<SoRun> {
    let model = &trial.model;
    let so = StaticOptimization::new(model, settings.clone())?;
    let motion = trial.motion(AccelerationMethod::SplineOfSpeeds)?;
    let rows = recorded_rows(&motion, trial.t0, trial.t1, step_interval);
    let frames: Vec<(SoFrame, Vec<f64>)> = rows
        .par_iter()
        .map_init(
            || PathEvaluator::new(model),
            |pe, &r| {
                let t = motion.time[r];
                let (loads, record) = match &trial.external_loads {
                    Some(e) => {
                        let fk = so.inverse_dynamics().frame_kinematics(&motion.q[r]);
                        external_loads_at(model, e, t, &fk.poses)
                    }
                    None => (Vec::new(), Vec::new()),
                };
                (
                    so.solve_frame(pe, t, &motion.q[r], &motion.u[r], &motion.udot[r], &loads),
                    record,
                )
            },
        )
        .collect();
    let names = so.control_names();
    let mut activation = Table::new("Static Optimization", names.clone());
    activation.description = "This file contains static optimization results.".into();
    let nmus = so.muscles().len();
    let mut force_labels: Vec<String> = names[..nmus].to_vec();
    for p in &model.passive_forces {
        force_labels.push(p.name().to_string());
        force_labels.push("PotentialEnergy".to_string());
    }
    force_labels.extend(names[nmus..].iter().cloned());
    if let Some(e) = &trial.external_loads {
        force_labels.extend(external_load_labels(e));
    }
    let mut force = Table::new("Static Optimization", force_labels);
    force.description = "This file contains the forces of all actuators and forces in the model, computed by static optimization.".into();
    for (f, record) in &frames {
        activation.push_row(f.time, &f.controls);
        let mut row: Vec<f64> = f.forces[..nmus].to_vec();
        for (pf, pe) in &f.passive {
            row.push(*pf);
            row.push(*pe);
        }
        row.extend_from_slice(&f.forces[nmus..]);
        row.extend_from_slice(record);
        force.push_row(f.time, &row);
    }
    Ok(SoRun {
        activation,
        force,
        frames: frames.into_iter().map(|(f, _)| f).collect(),
    })
}

/// The result of inverse kinematics over a trial.
#[derive(Clone, Debug)]
pub struct IkRun {
    /// Tracked markers' names, in the order of each frame's errors.
    pub markers: Vec<String>,
    pub time: Vec<f64>,
    pub frames: Vec<IkFrame>,
}

impl IkRun {
    /// The coordinates as OpenSim writes them (`Coordinates`, rotations in degrees).
    pub fn coordinates_table(&self, model: &Model) -> Table {
        let labels = model.coordinates.iter().map(|c| c.name.clone()).collect();
        let mut t = Table::new("Coordinates", labels);
        t.in_degrees = true;
        t.description = "Units are S.I. units (second, meters, Newtons, ...)\nIf the header above contains a line with 'inDegrees', this indicates whether rotational values are in degrees (yes) or radians (no).".into();
        let mut row = vec![0.0; model.nq()];
        for (time, f) in self.time.iter().zip(&self.frames) {
            for (k, c) in model.coordinates.iter().enumerate() {
                row[k] = if c.motion_type.in_degrees_in_files() {
                    f.q[k].to_degrees()
                } else {
                    f.q[k]
                };
            }
            t.push_row(*time, &row);
        }
        t
    }

    /// Marker errors per frame, as OpenSim's `_ik_marker_errors.sto` [m², m, m].
    pub fn errors_table(&self) -> Table {
        let mut t = Table::new(
            "Model Marker Errors from IK",
            [
                "total_squared_error",
                "marker_error_RMS",
                "marker_error_max",
            ]
            .map(String::from)
            .to_vec(),
        );
        for (time, f) in self.time.iter().zip(&self.frames) {
            t.push_row(
                *time,
                &[f.total_squared_error(), f.rms_error(), f.max_error().0],
            );
        }
        t
    }

    /// Times of the frames whose iteration did not converge.
    pub fn unconverged(&self) -> Vec<f64> {
        self.time
            .iter()
            .zip(&self.frames)
            .filter(|(_, f)| !f.converged)
            .map(|(t, _)| *t)
            .collect()
    }
}

/// Inverse kinematics over the marker frames within [t0, t1] (clipped to the data, as
/// OpenSim's tool does), each frame warm-started from the one before. Markers weigh as
/// OpenSim's tool weighs them: a task's weight where it applies, none where it does not, and
/// 1 for a marker of both the model and the data that no task names. `coordinates` gives the
/// targets of `from_file` coordinate tasks (rotations in degrees if the table says so),
/// interpolated linearly at each frame's time.
pub fn inverse_kinematics(
    model: &Model,
    data: &MarkerTrajectories,
    tasks: &IkTaskSet,
    coordinates: Option<&Table>,
    window: (f64, f64),
    settings: IkSettings,
) -> Result<IkRun> {
    let mut tracked = Vec::new();
    let mut columns = Vec::new();
    let mut names = Vec::new();
    for (k, mk) in model.markers.iter().enumerate() {
        let Some(col) = data.marker_index(&mk.name) else {
            continue;
        };
        let weight = match tasks.markers.iter().find(|t| t.name == mk.name) {
            Some(t) if t.apply => t.weight,
            Some(_) => 0.0,
            None => 1.0,
        };
        if weight > 0.0 {
            tracked.push(TrackedMarker { marker: k, weight });
            columns.push(col);
            names.push(mk.name.clone());
        }
    }
    if tracked.is_empty() {
        return Err(MsfeError::Invalid(format!(
            "{}: no marker of the data is on model '{}' with a weight > 0 (the data has {}; the model {})",
            data.path.display(),
            model.name,
            data.markers.iter().take(6).cloned().collect::<Vec<_>>().join(", "),
            model.markers.iter().take(6).map(|m| m.name.as_str()).collect::<Vec<_>>().join(", ")
        )));
    }
    let mut coord_tasks = Vec::new();
    let mut sources = Vec::new();
    for t in tasks
        .coordinates
        .iter()
        .filter(|t| t.apply && t.weight > 0.0)
    {
        let id = model.coord_id(&t.name).ok_or_else(|| MsfeError::NotFound {
            path: data.path.clone(),
            what: "coordinate",
            name: t.name.clone(),
            context: format!(" (an IK coordinate task; model '{}')", model.name),
        })?;
        let c = &model.coordinates[id.index()];
        let source = match t.target {
            CoordinateTarget::DefaultValue => Err(c.default_value),
            CoordinateTarget::ManualValue(v) => Err(v),
            CoordinateTarget::FromFile => {
                let table = coordinates.ok_or_else(|| {
                    MsfeError::Invalid(format!(
                        "IK coordinate task '{}' takes its value from a coordinate file, and none is given",
                        t.name
                    ))
                })?;
                let col = table
                    .column_index(&t.name)
                    .ok_or_else(|| MsfeError::NotFound {
                        path: table.path.clone(),
                        what: "column",
                        name: t.name.clone(),
                        context: " (an IK coordinate task from_file)".into(),
                    })?;
                let deg = table.in_degrees && c.motion_type.in_degrees_in_files();
                Ok((table, col, deg))
            }
        };
        coord_tasks.push(TrackedCoordinate {
            coordinate: id,
            weight: t.weight,
        });
        sources.push(source);
    }
    let (Some(&a), Some(&b)) = (data.time.first(), data.time.last()) else {
        return Err(MsfeError::Invalid(format!(
            "{}: no marker frames",
            data.path.display()
        )));
    };
    let (t0, t1) = (window.0.max(a), window.1.min(b));
    if t0 > t1 + 1e-9 {
        return Err(MsfeError::TimeRange {
            path: data.path.clone(),
            t0: window.0,
            t1: window.1,
            data_t0: a,
            data_t1: b,
        });
    }
    let rows: Vec<usize> = (0..data.time.len())
        .filter(|&r| data.time[r] >= t0 - 1e-9 && data.time[r] <= t1 + 1e-9)
        .collect();
    let ik = InverseKinematics::new(model, tracked, coord_tasks, settings)?;
    // Contiguous runs of frames, one per thread, each warm-started along itself from a cold
    // first frame.
    let runs = rows
        .len()
        .div_ceil(rayon::current_num_threads().max(1))
        .max(1);
    let solved: Vec<Result<Vec<(f64, IkFrame)>>> = rows
        .par_chunks(runs)
        .map(|chunk| {
            let mut q = model.default_q();
            let mut observed = vec![None; columns.len()];
            let mut targets = vec![0.0; sources.len()];
            let mut out = Vec::with_capacity(chunk.len());
            for (i, &r) in chunk.iter().enumerate() {
                let t = data.time[r];
                for (o, &c) in observed.iter_mut().zip(&columns) {
                    *o = data.positions[r][c];
                }
                for (v, s) in targets.iter_mut().zip(&sources) {
                    *v = match s {
                        Err(v) => *v,
                        Ok((table, col, deg)) => {
                            let x = table.interp(*col, t);
                            if *deg {
                                x.to_radians()
                            } else {
                                x
                            }
                        }
                    };
                }
                out.push((t, ik.solve(&observed, &targets, &mut q, i == 0)?));
            }
            Ok(out)
        })
        .collect();
    let mut frames = Vec::with_capacity(rows.len());
    let mut time = Vec::with_capacity(rows.len());
    for chunk in solved {
        for (t, f) in chunk? {
            time.push(t);
            frames.push(f);
        }
    }
    Ok(IkRun {
        markers: names,
        time,
        frames,
    })
}

/// `<dir>/<name>_<suffix>.sto`.
pub fn result_path(dir: &Path, name: &str, suffix: &str) -> PathBuf {
    dir.join(format!("{name}_{suffix}.sto"))
}
