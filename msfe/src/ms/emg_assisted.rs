//! EMG-assisted muscle forces, after CEINMS (Pizzolato et al. 2015; hybrid solver of Sartori
//! et al. 2014): EMG envelopes drive calibrated Hill-type units through activation dynamics
//! ([`crate::ms::activation::lloyd_besier_2003`], [`crate::ms::muscle::lloyd_besier_2003`]);
//! a calibration tunes the subject's parameters to track inverse-dynamics moments; the
//! hybrid solver adjusts activations per frame to
//!
//! ```text
//! minimise  α Σ_d ((τ_ID,d − τ_d(a)) / τ_peak,d)² + β Σ_m a_m² + γ Σ_{m with EMG} (a_m − a_EMG,m)²
//! subject to 0 ≤ a ≤ 1,   τ_d(a) = Σ_m r_dm (a_m F_m^act + F_m^pass),
//! ```
//!
//! a quadratic programme per frame (Clarabel). Its two limits are offered by name:
//! EMG-driven (a = a_EMG, no adjustment) and static optimisation (γ = 0).
//!
//! # Departures from CEINMS
//! * The hybrid solver adjusts activations, not excitations, so each frame is a convex QP;
//!   the active force is linearised at the EMG-driven activation, where the optimal fibre
//!   length is taken (CEINMS anneals excitations through the activation dynamics).
//! * Tendons are stiff by default; elastic tendons are solved in static equilibrium per
//!   frame ([`crate::ms::muscle::lloyd_besier_2003`]), and the hybrid solver then uses the
//!   force's tangent in activation.
//! * Calibration moves the tendon slack length by a factor k ∈ [0.85, 1.15] and the optimal
//!   fibre length by the opposite amount, so that l_opt + l_ts is kept.

use std::path::{Path, PathBuf};

use argmin::core::{CostFunction, Error as ArgminError, Executor};
use argmin::solver::simulatedannealing::{Anneal, SATempFunc, SimulatedAnnealing};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::activation::{ActivationParams, LloydBesier2003};
use super::emg::{envelopes, normalise, EmgProcessing};
use super::model::{CoordId, Model};
use super::motion::{AccelerationMethod, Motion, MotionSettings};
use super::muscle::lloyd_besier_2003::{
    LloydBesier2003Mtu, LloydCurves, LloydForce, LloydMtuParams, TendonModel,
};
use super::muscle_analysis::PathEvaluator;
use crate::io::ceinms::{CeinmsMuscle, CeinmsMuscleDefault, CeinmsSubject, MuscleGroup};
use crate::io::sto::{read_sto, read_table, Table};
use crate::{MsfeError, Result};

/// Version of the subject file layout.
pub const SUBJECT_SCHEMA_VERSION: u32 = 1;

/// What a calibration did.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CalibrationRecord {
    pub trials: Vec<String>,
    pub t0: f64,
    pub t1: f64,
    pub dofs: Vec<String>,
    /// Cost (mean over the degrees of freedom of 1 − R² of the moments) at the start (the
    /// subject's parameters brought within the calibration bounds) and after.
    pub cost_before: f64,
    pub cost_after: f64,
    pub evaluations: u64,
}

/// An EMG-informed subject: the model, the muscle-tendon units with their parameters, the
/// degrees of freedom, the EMG channels, and the activation dynamics. Written as TOML.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EmgSubject {
    pub schema_version: u32,
    /// The OpenSim model that gives the muscle paths.
    pub model_file: PathBuf,
    pub muscle_default: CeinmsMuscleDefault,
    pub muscles: Vec<CeinmsMuscle>,
    pub dofs: Vec<MuscleGroup>,
    pub channels: Vec<MuscleGroup>,
    /// Electromechanical delay [s], shared by all muscles. Default 0.01, bounds [0, 0.2].
    pub delay_s: f64,
    /// Stiff (default) or elastic tendons. Calibrate with stiff tendons: each elastic
    /// evaluation solves an equilibrium per muscle and frame.
    #[serde(default)]
    pub tendon: TendonModel,
    pub calibration: Option<CalibrationRecord>,
}

impl EmgSubject {
    pub fn from_ceinms(model_file: &Path, s: &CeinmsSubject) -> EmgSubject {
        EmgSubject {
            schema_version: SUBJECT_SCHEMA_VERSION,
            model_file: model_file.to_path_buf(),
            muscle_default: s.muscle_default.clone(),
            muscles: s.muscles.clone(),
            dofs: s.dofs.clone(),
            channels: s.channels.clone(),
            delay_s: ActivationParams::default().delay_s,
            tendon: TendonModel::Stiff,
            calibration: None,
        }
    }

    pub fn to_ceinms(&self) -> CeinmsSubject {
        CeinmsSubject {
            muscle_default: self.muscle_default.clone(),
            muscles: self.muscles.clone(),
            dofs: self.dofs.clone(),
            channels: self.channels.clone(),
        }
    }

    /// The muscles that span the degrees of freedom named (all of them when empty).
    pub fn muscles_for(&self, dofs: &[String]) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for d in self
            .dofs
            .iter()
            .filter(|d| dofs.is_empty() || dofs.contains(&d.name))
        {
            for m in &d.muscles {
                if !out.contains(m) {
                    out.push(m.clone());
                }
            }
        }
        out
    }

    fn muscle(&self, name: &str) -> Result<&CeinmsMuscle> {
        self.muscles
            .iter()
            .find(|m| m.name == name)
            .ok_or_else(|| MsfeError::NotFound {
                path: PathBuf::from("subject"),
                what: "muscle",
                name: name.to_string(),
                context: " (named by a degree of freedom)".into(),
            })
    }

    fn mtu(m: &CeinmsMuscle) -> LloydMtuParams {
        LloydMtuParams {
            optimal_fiber_length_m: m.optimal_fiber_length_m,
            tendon_slack_length_m: m.tendon_slack_length_m,
            pennation_angle_rad: m.pennation_angle_deg.to_radians(),
            max_isometric_force_n: m.max_isometric_force_n,
            strength_coefficient: m.strength_coefficient,
        }
    }

    fn activation(&self, m: &CeinmsMuscle) -> ActivationParams {
        ActivationParams {
            c1: m.c1,
            c2: m.c2,
            shape_factor: m.shape_factor,
            delay_s: self.delay_s,
        }
    }
}

/// A trial prepared for the EMG-informed model: everything that does not depend on the
/// subject's parameters, per frame.
#[derive(Clone, Debug)]
pub struct PreparedTrial {
    pub name: String,
    /// Frame times [s], uniformly spaced by `dt`; the first `preroll` frames warm the
    /// activation filter and are not scored.
    pub time: Vec<f64>,
    pub dt: f64,
    pub preroll: usize,
    pub muscles: Vec<String>,
    pub dofs: Vec<String>,
    /// Excitation per muscle and frame (mean of the channels that drive it), `None` for a
    /// muscle without EMG.
    pub excitation: Vec<Option<Vec<f64>>>,
    /// `lmt[m][t]` [m], `vmt[m][t]` [m/s].
    pub lmt: Vec<Vec<f64>>,
    pub vmt: Vec<Vec<f64>>,
    /// `arms[d][m][t]` [m].
    pub arms: Vec<Vec<Vec<f64>>>,
    /// Inverse-dynamics moments `id[d][t]` [N·m].
    pub id: Vec<Vec<f64>>,
}

fn find_file(dir: &Path, names: &[&str], what: &'static str) -> Result<PathBuf> {
    for n in names {
        let p = dir.join(n);
        if p.exists() {
            return Ok(p);
        }
    }
    Err(MsfeError::NotFound {
        path: dir.to_path_buf(),
        what,
        name: names.join(" or "),
        context: " (a trial folder holds ik.sto, id.sto and emgFilt.sto or raw emg.sto/.mot/.csv)"
            .into(),
    })
}

/// Most negative envelope sample read as zero (normalised units): the ringing of an
/// envelope's low-pass filter, not a measurement.
pub const NEGATIVE_EMG_TOLERANCE: f64 = 0.01;

/// Seconds of data before t0 used to warm the activation filter, when the data has them.
pub const PREROLL_S: f64 = 0.3;

/// Reads and prepares a trial folder (`ik.sto`/`ik.mot`, `id.sto`, and `emgFilt.sto` with
/// processed envelopes or `emg.sto`/`emg.mot`/`emg.csv` with raw EMG) for the muscles of
/// `dofs`, between `t0` and `t1`.
pub fn prepare_trial(
    model: &Model,
    subject: &EmgSubject,
    dir: &Path,
    t0: f64,
    t1: f64,
    dofs: &[String],
) -> Result<PreparedTrial> {
    let ik = read_sto(&find_file(dir, &["ik.sto", "ik.mot"], "coordinates file")?)?;
    let id = read_sto(&find_file(
        dir,
        &["id.sto", "inverse_dynamics.sto"],
        "inverse dynamics file",
    )?)?;
    let emg = match find_file(dir, &["emgFilt.sto"], "EMG envelope file") {
        // Processed envelopes are taken as they are.
        Ok(p) => read_sto(&p)?,
        // Raw EMG is processed with the default settings and normalised to its peak.
        Err(_) => {
            let raw = read_table(&find_file(
                dir,
                &["emgFilt.sto", "emg.sto", "emg.mot", "emg.csv", "emg.c3d"],
                "EMG file",
            )?)?;
            let mut env = vec![envelopes(&raw, &EmgProcessing::default())?];
            normalise(&mut env, None)?;
            env.remove(0)
        }
    };
    let name = dir
        .file_name()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    prepare_tables(model, subject, &name, &ik, &id, &emg, t0, t1, dofs)
}

/// [`prepare_trial`] on tables already read: coordinates `ik`, inverse dynamics `id` and EMG
/// envelopes `emg` (normalised, one column per channel the subject names).
#[allow(clippy::too_many_arguments)]
pub fn prepare_tables(
    model: &Model,
    subject: &EmgSubject,
    name: &str,
    ik: &Table,
    id: &Table,
    emg: &Table,
    t0: f64,
    t1: f64,
    dofs: &[String],
) -> Result<PreparedTrial> {
    let dofs: Vec<String> = if dofs.is_empty() {
        subject.dofs.iter().map(|d| d.name.clone()).collect()
    } else {
        dofs.to_vec()
    };
    for d in &dofs {
        if !subject.dofs.iter().any(|x| &x.name == d) {
            return Err(MsfeError::Invalid(format!(
                "degree of freedom '{d}' is not in the subject (it has {})",
                subject
                    .dofs
                    .iter()
                    .map(|x| x.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    }
    let muscles = subject.muscles_for(&dofs);
    ik.check_range(t0, t1)?;
    id.check_range(t0, t1)?;
    emg.check_range(t0, t1)?;
    // Envelopes are non-negative: within the analysed window a sample below
    // −NEGATIVE_EMG_TOLERANCE is an error; smaller negatives (the ringing of the envelope's
    // low-pass filter) are read as zero.
    for (c, col) in emg.columns.iter().enumerate() {
        let bad = (0..emg.nrows()).find(|&r| {
            emg.time[r] >= t0 - PREROLL_S && emg.time[r] <= t1 && col[r] < -NEGATIVE_EMG_TOLERANCE
        });
        if let Some(r) = bad {
            return Err(MsfeError::Parse {
                path: emg.path.clone(),
                line: r + 1,
                message: format!(
                    "EMG channel '{}' is negative ({}) at t = {} s; envelopes are non-negative",
                    emg.labels[c], col[r], emg.time[r]
                ),
            });
        }
    }
    // Frames: the coordinates' samples from t0 − preroll to t1.
    let start = (t0 - PREROLL_S).max(ik.time[0]).max(emg.time[0]);
    let motion = Motion::from_table(
        model,
        ik,
        MotionSettings {
            lowpass_hz: -1.0,
            acceleration: AccelerationMethod::SplineOfSpeeds,
            window: Some((start, t1)),
        },
    )?;
    let rows = motion.rows_in(start, t1);
    if rows.len() < 3 {
        return Err(MsfeError::Invalid(format!(
            "{}: fewer than three frames in [{start}, {t1}] s",
            ik.path.display()
        )));
    }
    let time: Vec<f64> = rows.iter().map(|&r| motion.time[r]).collect();
    let dt = (time[time.len() - 1] - time[0]) / (time.len() - 1) as f64;
    let preroll = time.iter().take_while(|&&t| t < t0 - 1e-9).count();
    // Muscle paths for the subject's muscles only.
    let mut sub = model.clone();
    let midx: Vec<usize> = muscles
        .iter()
        .map(|n| {
            model.muscle_index(n).ok_or_else(|| MsfeError::NotFound {
                path: PathBuf::from(&subject.model_file),
                what: "muscle",
                name: n.clone(),
                context: " (the subject names it; the model has no such muscle)".into(),
            })
        })
        .collect::<Result<_>>()?;
    sub.muscles = midx.iter().map(|&i| model.muscles[i].clone()).collect();
    let dof_ids: Vec<CoordId> = dofs
        .iter()
        .map(|d| {
            model.coord_id(d).ok_or_else(|| MsfeError::NotFound {
                path: PathBuf::from(&subject.model_file),
                what: "coordinate",
                name: d.clone(),
                context: " (a degree of freedom of the subject)".into(),
            })
        })
        .collect::<Result<_>>()?;
    let independent: Vec<CoordId> = (0..model.nq())
        .map(|i| CoordId(i as u32))
        .filter(|&c| !model.is_dependent(c))
        .collect();
    // Row of each degree of freedom among the independent coordinates.
    let dof_rows: Vec<usize> = dof_ids
        .iter()
        .zip(&dofs)
        .map(|(d, name)| {
            independent.iter().position(|c| c == d).ok_or_else(|| {
                MsfeError::Invalid(format!("degree of freedom '{name}' is set by a constraint; track its independent coordinate"))
            })
        })
        .collect::<Result<_>>()?;
    let nm = muscles.len();
    let per_frame: Vec<(Vec<f64>, Vec<Vec<f64>>)> = rows
        .par_iter()
        .map_init(
            || PathEvaluator::new(&sub),
            |pe, &r| {
                let mut l = vec![0.0; nm];
                pe.lengths(&motion.q[r], &mut l);
                let mut arms = vec![vec![0.0; nm]; independent.len()];
                pe.moment_arms(&motion.q[r], &independent, &mut arms);
                let v: Vec<f64> = (0..nm)
                    .map(|m| {
                        -independent
                            .iter()
                            .enumerate()
                            .map(|(k, c)| arms[k][m] * motion.u[r][c.index()])
                            .sum::<f64>()
                    })
                    .collect();
                let dof_arms: Vec<Vec<f64>> = dof_rows.iter().map(|&k| arms[k].clone()).collect();
                (
                    l.into_iter().zip(v).flat_map(|(a, b)| [a, b]).collect(),
                    dof_arms,
                )
            },
        )
        .collect();
    let nt = rows.len();
    let mut lmt = vec![vec![0.0; nt]; nm];
    let mut vmt = vec![vec![0.0; nt]; nm];
    let mut arms = vec![vec![vec![0.0; nt]; nm]; dofs.len()];
    for (t, (lv, da)) in per_frame.iter().enumerate() {
        for m in 0..nm {
            lmt[m][t] = lv[2 * m];
            vmt[m][t] = lv[2 * m + 1];
            for d in 0..dofs.len() {
                arms[d][m][t] = da[d][m];
            }
        }
    }
    let idm = dofs
        .iter()
        .map(|d| {
            let c = id
                .column_index(&format!("{d}_moment"))
                .or_else(|| id.column_index(d))
                .ok_or_else(|| MsfeError::NotFound {
                    path: id.path.clone(),
                    what: "column",
                    name: format!("{d}_moment"),
                    context: " (inverse-dynamics moment of a calibrated degree of freedom)".into(),
                })?;
            Ok(time.iter().map(|&t| id.interp(c, t)).collect())
        })
        .collect::<Result<Vec<Vec<f64>>>>()?;
    let excitation = muscles
        .iter()
        .map(|m| {
            let chans: Vec<usize> = subject
                .channels
                .iter()
                .filter(|ch| ch.muscles.contains(m))
                .map(|ch| {
                    emg.column_index(&ch.name)
                        .ok_or_else(|| MsfeError::NotFound {
                            path: emg.path.clone(),
                            what: "EMG channel",
                            name: ch.name.clone(),
                            context: " (the subject maps it to muscles)".into(),
                        })
                })
                .collect::<Result<_>>()?;
            if chans.is_empty() {
                return Ok(None);
            }
            Ok(Some(
                time.iter()
                    .map(|&t| {
                        chans
                            .iter()
                            .map(|&c| emg.interp(c, t).max(0.0))
                            .sum::<f64>()
                            / chans.len() as f64
                    })
                    .collect(),
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    for ch in &subject.channels {
        if ch.muscles.is_empty() {
            return Err(MsfeError::Invalid(format!(
                "EMG channel '{}' drives no muscle",
                ch.name
            )));
        }
    }
    Ok(PreparedTrial {
        name: name.to_string(),
        time,
        dt,
        preroll,
        muscles,
        dofs,
        excitation,
        lmt,
        vmt,
        arms,
        id: idm,
    })
}

/// Activations, forces and moments of one run.
#[derive(Clone, Debug)]
pub struct MuscleRun {
    /// `activation[m][t]`, `excitation[m][t]` (EMG-driven activation's input; 0 without EMG),
    /// `force[m][t]` [N], `moment[d][t]` [N·m], all over the scored frames.
    pub activation: Vec<Vec<f64>>,
    pub emg_activation: Vec<Option<Vec<f64>>>,
    pub excitation: Vec<Vec<f64>>,
    pub force: Vec<Vec<f64>>,
    pub moment: Vec<Vec<f64>>,
}

/// EMG-driven activations of the muscles of a trial (`None` for muscles without EMG).
fn emg_activations(subject: &EmgSubject, trial: &PreparedTrial) -> Result<Vec<Option<Vec<f64>>>> {
    trial
        .muscles
        .iter()
        .zip(&trial.excitation)
        .map(|(name, e)| {
            let m = subject.muscle(name)?;
            let p = subject.activation(m);
            p.validate(name)?;
            Ok(e.as_ref().map(|e| {
                let mut a = Vec::new();
                LloydBesier2003::activations(&p, e, trial.dt, &mut a);
                a
            }))
        })
        .collect()
}

/// Values per muscle (or degree of freedom) and frame.
type Series = Vec<Vec<f64>>;

/// Forces from activations, and the moments they produce.
fn forces_and_moments(
    subject: &EmgSubject,
    curves: &LloydCurves,
    trial: &PreparedTrial,
    act: &[Vec<f64>],
) -> Result<(Series, Series)> {
    let nt = trial.time.len();
    // Muscles in parallel: each one's forces over the trial.
    let force = trial
        .muscles
        .par_iter()
        .enumerate()
        .map(|(m, name)| {
            let p = EmgSubject::mtu(subject.muscle(name)?);
            Ok((0..nt)
                .map(|t| {
                    let (a, l, v) = (act[m][t], trial.lmt[m][t], trial.vmt[m][t]);
                    match subject.tendon {
                        TendonModel::Stiff => {
                            let f = LloydBesier2003Mtu::force(&p, curves, a, l, v);
                            a * f.per_activation + f.passive
                        }
                        TendonModel::Elastic => {
                            LloydBesier2003Mtu::force_elastic(&p, curves, a, l, v)
                        }
                    }
                })
                .collect())
        })
        .collect::<Result<Series>>()?;
    let moment = (0..trial.dofs.len())
        .map(|d| {
            (0..nt)
                .map(|t| {
                    (0..trial.muscles.len())
                        .map(|m| trial.arms[d][m][t] * force[m][t])
                        .sum()
                })
                .collect()
        })
        .collect();
    Ok((force, moment))
}

fn score<T: Clone>(v: &[T], preroll: usize) -> Vec<T> {
    v[preroll..].to_vec()
}

/// The EMG-driven model: activations from EMG alone (muscles without EMG inactive).
pub fn emg_driven(subject: &EmgSubject, trial: &PreparedTrial) -> Result<MuscleRun> {
    let curves = LloydCurves::new(&subject.muscle_default)?;
    let ea = emg_activations(subject, trial)?;
    let nt = trial.time.len();
    let act: Vec<Vec<f64>> = ea
        .iter()
        .map(|a| a.clone().unwrap_or_else(|| vec![0.0; nt]))
        .collect();
    let (force, moment) = forces_and_moments(subject, &curves, trial, &act)?;
    let p = trial.preroll;
    Ok(MuscleRun {
        activation: act.iter().map(|a| score(a, p)).collect(),
        emg_activation: ea.iter().map(|a| a.as_ref().map(|a| score(a, p))).collect(),
        excitation: trial
            .excitation
            .iter()
            .map(|e| {
                e.as_ref()
                    .map(|e| score(e, p))
                    .unwrap_or_else(|| vec![0.0; nt - p])
            })
            .collect(),
        force: force.iter().map(|f| score(f, p)).collect(),
        moment: moment.iter().map(|m| score(m, p)).collect(),
    })
}

/// Moment-tracking statistics of one degree of freedom.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct TrackingStats {
    /// Coefficient of determination of the model moment against inverse dynamics [-].
    pub r2: f64,
    /// Root-mean-square error [N·m].
    pub rmse: f64,
    /// Peak |inverse-dynamics moment| [N·m].
    pub peak: f64,
}

/// R², RMSE and peak of `model` against `reference`.
pub fn tracking(model: &[f64], reference: &[f64]) -> TrackingStats {
    let n = reference.len().max(1) as f64;
    let mean = reference.iter().sum::<f64>() / n;
    let ss_res: f64 = model
        .iter()
        .zip(reference)
        .map(|(m, r)| (m - r) * (m - r))
        .sum();
    let ss_tot: f64 = reference.iter().map(|r| (r - mean) * (r - mean)).sum();
    TrackingStats {
        r2: if ss_tot > 0.0 {
            1.0 - ss_res / ss_tot
        } else {
            0.0
        },
        rmse: (ss_res / n).sqrt(),
        peak: reference.iter().fold(0.0f64, |a, b| a.max(b.abs())),
    }
}

/// Settings of the hybrid solver.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct HybridWeights {
    /// Weight of the moment error, normalised by each degree of freedom's peak. Default 1.
    pub alpha: f64,
    /// Weight of the summed squared activations. Default 0.001.
    pub beta: f64,
    /// Weight of the deviation from the EMG-driven activations. Default 0.05.
    pub gamma: f64,
}

impl Default for HybridWeights {
    fn default() -> Self {
        HybridWeights {
            alpha: 1.0,
            beta: 0.001,
            gamma: 0.05,
        }
    }
}

/// How muscle activations are found.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AssistMode {
    /// Activations from EMG alone.
    EmgDriven,
    /// The hybrid solver with the given weights.
    Hybrid,
    /// The hybrid solver without EMG tracking (γ = 0): static optimisation of the same model.
    StaticOptimization,
}

/// The hybrid (EMG-assisted) solver, or one of its limits.
pub fn assist(
    subject: &EmgSubject,
    trial: &PreparedTrial,
    mode: AssistMode,
    weights: HybridWeights,
) -> Result<MuscleRun> {
    let driven = emg_driven(subject, trial)?;
    if mode == AssistMode::EmgDriven {
        return Ok(driven);
    }
    let w = match mode {
        AssistMode::StaticOptimization => HybridWeights {
            gamma: 0.0,
            ..weights
        },
        _ => weights,
    };
    let curves = LloydCurves::new(&subject.muscle_default)?;
    let p = trial.preroll;
    let nt = trial.time.len() - p;
    let nm = trial.muscles.len();
    let nd = trial.dofs.len();
    let peaks: Vec<f64> = trial
        .id
        .iter()
        .map(|v| v[p..].iter().fold(1.0f64, |a, b| a.max(b.abs())))
        .collect();
    let params: Vec<LloydMtuParams> = trial
        .muscles
        .iter()
        .map(|n| subject.muscle(n).map(EmgSubject::mtu))
        .collect::<Result<_>>()?;
    let frames: Vec<Vec<f64>> = (0..nt)
        .into_par_iter()
        .map(|k| {
            let t = k + p;
            let a_ref: Vec<f64> = (0..nm).map(|m| driven.activation[m][k]).collect();
            let f: Vec<LloydForce> = (0..nm)
                .map(|m| {
                    unit_force(
                        subject.tendon,
                        &params[m],
                        &curves,
                        a_ref[m],
                        trial.lmt[m][t],
                        trial.vmt[m][t],
                    )
                })
                .collect();
            // Rows: normalised moment equations.
            let mut a = vec![0.0; nd * nm];
            let mut b = vec![0.0; nd];
            for d in 0..nd {
                let s = 1.0 / peaks[d];
                b[d] = s
                    * (trial.id[d][t]
                        - (0..nm)
                            .map(|m| trial.arms[d][m][t] * f[m].passive)
                            .sum::<f64>());
                for m in 0..nm {
                    a[d * nm + m] = s * trial.arms[d][m][t] * f[m].per_activation;
                }
            }
            let target: Vec<Option<f64>> = (0..nm)
                .map(|m| driven.emg_activation[m].as_ref().map(|v| v[k]))
                .collect();
            hybrid_qp(&a, &b, nd, nm, &target, w)
        })
        .collect::<Result<_>>()?;
    let mut act = vec![vec![0.0; nt]; nm];
    for (k, x) in frames.iter().enumerate() {
        for m in 0..nm {
            act[m][k] = x[m];
        }
    }
    // Forces and moments at the adjusted activations (the unscored pre-roll frames at rest).
    let full: Vec<Vec<f64>> = (0..nm)
        .map(|m| {
            (0..trial.time.len())
                .map(|t| if t < p { 0.0 } else { act[m][t - p] })
                .collect()
        })
        .collect();
    let (force, moment) = forces_and_moments(subject, &curves, trial, &full)?;
    Ok(MuscleRun {
        activation: act,
        emg_activation: driven.emg_activation,
        excitation: driven.excitation,
        force: force.iter().map(|f| score(f, p)).collect(),
        moment: moment.iter().map(|m| score(m, p)).collect(),
    })
}

/// The force of a unit as F ≈ a·F_act + F_pass around `a_ref`: exact for a stiff tendon at
/// the reference's optimal length; for an elastic tendon the tangent at `a_ref` by central
/// differences (step 1e-4).
fn unit_force(
    tendon: TendonModel,
    p: &LloydMtuParams,
    c: &LloydCurves,
    a_ref: f64,
    lmt: f64,
    vmt: f64,
) -> LloydForce {
    match tendon {
        TendonModel::Stiff => LloydBesier2003Mtu::force(p, c, a_ref, lmt, vmt),
        TendonModel::Elastic => {
            let h = 1e-4;
            let (lo, hi) = ((a_ref - h).max(0.0), (a_ref + h).min(1.0));
            let slope = (LloydBesier2003Mtu::force_elastic(p, c, hi, lmt, vmt)
                - LloydBesier2003Mtu::force_elastic(p, c, lo, lmt, vmt))
                / (hi - lo);
            let f = LloydBesier2003Mtu::force_elastic(p, c, a_ref, lmt, vmt);
            LloydForce {
                per_activation: slope,
                passive: f - slope * a_ref,
            }
        }
    }
}

/// min α‖A a − b‖² + β‖a‖² + γ Σ_{targets} (a − â)² over 0 ≤ a ≤ 1.
fn hybrid_qp(
    a: &[f64],
    b: &[f64],
    nd: usize,
    nm: usize,
    target: &[Option<f64>],
    w: HybridWeights,
) -> Result<Vec<f64>> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::*;
    // P = 2(α AᵀA + βI + γ E), q = −2(α Aᵀb + γ E â), upper triangle in CSC.
    let mut p = vec![0.0; nm * nm];
    let mut q = vec![0.0; nm];
    for i in 0..nm {
        for j in 0..nm {
            p[i * nm + j] =
                2.0 * w.alpha * (0..nd).map(|d| a[d * nm + i] * a[d * nm + j]).sum::<f64>();
        }
        p[i * nm + i] += 2.0 * w.beta;
        q[i] = -2.0 * w.alpha * (0..nd).map(|d| a[d * nm + i] * b[d]).sum::<f64>();
        if let Some(t) = target[i] {
            p[i * nm + i] += 2.0 * w.gamma;
            q[i] -= 2.0 * w.gamma * t;
        }
    }
    let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
    for j in 0..nm {
        for i in 0..=j {
            rowval.push(i);
            nzval.push(p[i * nm + j]);
        }
        colptr.push(rowval.len());
    }
    let pm = CscMatrix::new(nm, nm, colptr, rowval, nzval);
    // −a ≤ 0 and a ≤ 1.
    let am = CscMatrix::new(
        2 * nm,
        nm,
        (0..=nm).map(|j| 2 * j).collect(),
        (0..nm).flat_map(|j| [j, nm + j]).collect(),
        (0..nm).flat_map(|_| [-1.0, 1.0]).collect(),
    );
    let rhs: Vec<f64> = (0..2 * nm)
        .map(|r| if r < nm { 0.0 } else { 1.0 })
        .collect();
    let cones = [NonnegativeConeT(2 * nm)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .unwrap_or_default();
    let mut solver = DefaultSolver::new(&pm, &q, &am, &rhs, &cones, settings)
        .map_err(|e| MsfeError::Invalid(format!("hybrid QP: {e:?}")))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver.solution.x.clone()),
        s => Err(MsfeError::Invalid(format!(
            "hybrid QP did not converge: {s:?}"
        ))),
    }
}

/// Settings of the calibration.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct CalibrationSettings {
    /// Simulated-annealing iterations. Default 30000 (about 17 s for a 5 s walking trial
    /// on 2 cores).
    pub iterations: u64,
    /// Initial temperature. Default 0.05 (costs are 1 − R², of order 0.1–1).
    pub initial_temperature: f64,
    /// Random seed (runs are reproducible). Default 1.
    pub seed: u64,
    /// Strength coefficient bounds [-]. Default [0.5, 2.5].
    pub strength_bounds: [f64; 2],
    /// Tendon slack length factor bounds [-]. Default [0.85, 1.15].
    pub tendon_slack_bounds: [f64; 2],
}

impl Default for CalibrationSettings {
    fn default() -> Self {
        CalibrationSettings {
            iterations: 30000,
            initial_temperature: 0.05,
            seed: 1,
            strength_bounds: [0.5, 2.5],
            tendon_slack_bounds: [0.85, 1.15],
        }
    }
}

/// Calibration parameter vector: per muscle (strength, tendon slack factor), then C1, C2,
/// shape factor and delay shared by all muscles.
struct CalibrationProblem<'a> {
    base: &'a EmgSubject,
    trials: &'a [PreparedTrial],
    muscles: Vec<String>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    rng: std::sync::Mutex<rand::rngs::StdRng>,
}

impl CalibrationProblem<'_> {
    fn subject(&self, x: &[f64]) -> EmgSubject {
        let mut s = self.base.clone();
        let n = self.muscles.len();
        for (k, name) in self.muscles.iter().enumerate() {
            if let Some(m) = s.muscles.iter_mut().find(|m| &m.name == name) {
                let b = self
                    .base
                    .muscle(name)
                    .ok()
                    .cloned()
                    .unwrap_or_else(|| m.clone());
                m.strength_coefficient = x[2 * k];
                m.tendon_slack_length_m = b.tendon_slack_length_m * x[2 * k + 1];
                m.optimal_fiber_length_m =
                    b.optimal_fiber_length_m + b.tendon_slack_length_m * (1.0 - x[2 * k + 1]);
                m.c1 = x[2 * n];
                m.c2 = x[2 * n + 1];
                m.shape_factor = x[2 * n + 2];
            }
        }
        s.delay_s = x[2 * n + 3];
        s
    }

    fn evaluate(&self, x: &[f64]) -> f64 {
        let s = self.subject(x);
        let costs: Vec<f64> = self
            .trials
            .iter()
            .map(|t| match emg_driven(&s, t) {
                Ok(run) => {
                    let p = t.preroll;
                    let c: f64 = run
                        .moment
                        .iter()
                        .zip(&t.id)
                        .map(|(m, id)| (1.0 - tracking(m, &id[p..]).r2).max(0.0))
                        .sum();
                    c / t.dofs.len() as f64
                }
                Err(_) => f64::INFINITY,
            })
            .collect();
        costs.iter().sum::<f64>() / costs.len() as f64
    }
}

impl CostFunction for CalibrationProblem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Self::Param) -> std::result::Result<f64, ArgminError> {
        Ok(self.evaluate(x))
    }
}

impl Anneal for CalibrationProblem<'_> {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    type Float = f64;
    /// Moves a few parameters by up to `extent` of their range, within the bounds.
    fn anneal(&self, x: &Vec<f64>, extent: f64) -> std::result::Result<Vec<f64>, ArgminError> {
        let mut y = x.clone();
        let mut rng = self
            .rng
            .lock()
            .map_err(|_| ArgminError::msg("calibration random state poisoned"))?;
        let moves = 1 + (extent * 4.0).ceil() as usize;
        for _ in 0..moves.min(y.len()) {
            let i = rng.random_range(0..y.len());
            let span = self.upper[i] - self.lower[i];
            let step = rng.random_range(-1.0..1.0) * span * extent.clamp(0.01, 1.0) * 0.5;
            y[i] = (y[i] + step).clamp(self.lower[i], self.upper[i]);
        }
        Ok(y)
    }
}

/// Calibrates `subject` on `trials`: strength coefficients and tendon slack lengths of the
/// muscles of the trials' degrees of freedom, and the shared activation parameters, by
/// simulated annealing (argmin) on the moment tracking of the EMG-driven model.
pub fn calibrate(
    subject: &EmgSubject,
    trials: &[PreparedTrial],
    settings: &CalibrationSettings,
) -> Result<EmgSubject> {
    let first = trials
        .first()
        .ok_or_else(|| MsfeError::Invalid("calibration needs at least one trial".into()))?;
    let muscles = first.muscles.clone();
    let mut x0 = Vec::new();
    let (mut lower, mut upper) = (Vec::new(), Vec::new());
    for name in &muscles {
        let m = subject.muscle(name)?;
        x0.push(
            m.strength_coefficient
                .clamp(settings.strength_bounds[0], settings.strength_bounds[1]),
        );
        x0.push(1.0);
        lower.extend([settings.strength_bounds[0], settings.tendon_slack_bounds[0]]);
        upper.extend([settings.strength_bounds[1], settings.tendon_slack_bounds[1]]);
    }
    let m0 = subject.muscle(&muscles[0])?;
    x0.extend([
        m0.c1.clamp(-0.95, 0.95),
        m0.c2.clamp(-0.95, 0.95),
        m0.shape_factor.clamp(-3.0, 0.12),
        subject.delay_s.clamp(0.0, 0.2),
    ]);
    lower.extend([-0.95, -0.95, -3.0, 0.0]);
    upper.extend([0.95, 0.95, 0.12, 0.1]);
    let problem = CalibrationProblem {
        base: subject,
        trials,
        muscles,
        lower,
        upper,
        rng: std::sync::Mutex::new(rand::rngs::StdRng::seed_from_u64(settings.seed)),
    };
    let cost_before = problem.evaluate(&x0);
    let solver = SimulatedAnnealing::new_with_rng(
        settings.initial_temperature,
        rand::rngs::StdRng::seed_from_u64(settings.seed ^ 0x9e37),
    )
    .map_err(|e| MsfeError::Invalid(format!("calibration: {e}")))?
    .with_temp_func(SATempFunc::Boltzmann)
    .with_stall_best(settings.iterations / 4)
    .with_reannealing_best(settings.iterations / 8);
    let res = Executor::new(problem, solver)
        .configure(|state| state.param(x0.clone()).max_iters(settings.iterations))
        .run()
        .map_err(|e| MsfeError::Invalid(format!("calibration: {e}")))?;
    let best = res.state.best_param.clone().unwrap_or(x0);
    let cost_after = res.state.best_cost;
    let evaluations = res
        .state
        .counts
        .get("cost_count")
        .copied()
        .unwrap_or(res.state.iter);
    let problem = res
        .problem
        .problem
        .as_ref()
        .ok_or_else(|| MsfeError::Invalid("calibration: problem lost".into()))?;
    let mut out = problem.subject(&best);
    out.calibration = Some(CalibrationRecord {
        trials: trials.iter().map(|t| t.name.clone()).collect(),
        t0: first.time[first.preroll],
        t1: first.time[first.time.len() - 1],
        dofs: first.dofs.clone(),
        cost_before,
        cost_after,
        evaluations,
    });
    Ok(out)
}

/// Writes a run as OpenSim storage tables: (suffix, table).
pub fn run_tables(trial: &PreparedTrial, run: &MuscleRun) -> Vec<(String, Table)> {
    let times = &trial.time[trial.preroll..];
    let mk = |name: &str, labels: Vec<String>, cols: &[Vec<f64>]| {
        let mut t = Table::new(name, labels);
        for (k, &time) in times.iter().enumerate() {
            let row: Vec<f64> = cols.iter().map(|c| c[k]).collect();
            t.push_row(time, &row);
        }
        t
    };
    let dof_labels: Vec<String> = trial.dofs.iter().map(|d| format!("{d}_moment")).collect();
    vec![
        (
            "MuscleForces".into(),
            mk("Muscle forces", trial.muscles.clone(), &run.force),
        ),
        (
            "Activations".into(),
            mk("Activations", trial.muscles.clone(), &run.activation),
        ),
        (
            "Excitations".into(),
            mk("Excitations", trial.muscles.clone(), &run.excitation),
        ),
        (
            "JointMoments".into(),
            mk("Model joint moments", dof_labels, &run.moment),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracking_of_a_perfect_and_an_offset_model() {
        let reference = [0.0, 10.0, -20.0, 5.0];
        let t = tracking(&reference, &reference);
        assert!((t.r2 - 1.0).abs() < 1e-15 && t.rmse.abs() < 1e-15);
        assert!((t.peak - 20.0).abs() < 1e-15);
        // An offset of 2 N·m: RMSE 2, R² = 1 − n·4 / Σ(r − r̄)².
        let offset: Vec<f64> = reference.iter().map(|r| r + 2.0).collect();
        let t = tracking(&offset, &reference);
        let mean = reference.iter().sum::<f64>() / 4.0;
        let ss: f64 = reference.iter().map(|r| (r - mean).powi(2)).sum();
        assert!((t.rmse - 2.0).abs() < 1e-12);
        assert!((t.r2 - (1.0 - 16.0 / ss)).abs() < 1e-12);
        // A flat reference has no variance to explain: R² is 0, not NaN.
        assert_eq!(tracking(&[1.0, 1.0], &[0.0, 0.0]).r2, 0.0);
    }

    // Two muscles of unit moment on one degree of freedom, demand b. The interior-point
    // solver stops at a gap of 1e-8: activations agree to 1e-6.
    const W: HybridWeights = HybridWeights {
        alpha: 1.0,
        beta: 0.001,
        gamma: 0.05,
    };

    #[test]
    fn without_emg_the_demand_is_shared_equally() {
        let a = hybrid_qp(&[1.0, 1.0], &[0.6], 1, 2, &[None, None], W).unwrap();
        // ∂/∂a_i: 2α(a₁ + a₂ − b) + 2β a_i = 0, so a₁ = a₂ = αb / (2α + β).
        let expected = W.alpha * 0.6 / (2.0 * W.alpha + W.beta);
        assert!(
            (a[0] - expected).abs() < 1e-6 && (a[1] - expected).abs() < 1e-6,
            "{a:?}"
        );
    }

    #[test]
    fn a_muscle_with_emg_is_drawn_towards_it() {
        let target = 0.5;
        let a = hybrid_qp(&[1.0, 1.0], &[0.6], 1, 2, &[Some(target), None], W).unwrap();
        // The stationarity conditions, linear in (a₁, a₂):
        // (α + β + γ) a₁ + α a₂ = αb + γâ,  α a₁ + (α + β) a₂ = αb.
        let (m11, m12, m22) = (W.alpha + W.beta + W.gamma, W.alpha, W.alpha + W.beta);
        let (r1, r2) = (W.alpha * 0.6 + W.gamma * target, W.alpha * 0.6);
        let det = m11 * m22 - m12 * m12;
        let a1 = (r1 * m22 - m12 * r2) / det;
        let a2 = (m11 * r2 - m12 * r1) / det;
        assert!(
            (a[0] - a1).abs() < 1e-6 && (a[1] - a2).abs() < 1e-6,
            "{a:?}"
        );
        assert!(a[0] > a[1], "the tracked muscle carries more: {a:?}");
    }

    #[test]
    fn activations_stay_within_zero_and_one() {
        // A demand of 5 cannot be met: both muscles saturate; a negative one: both rest.
        let a = hybrid_qp(&[1.0, 1.0], &[5.0], 1, 2, &[None, None], W).unwrap();
        assert!(a.iter().all(|x| (x - 1.0).abs() < 1e-6), "{a:?}");
        let a = hybrid_qp(&[1.0, 1.0], &[-1.0], 1, 2, &[None, None], W).unwrap();
        assert!(a.iter().all(|x| x.abs() < 1e-6), "{a:?}");
    }

    #[test]
    fn the_scored_part_leaves_out_the_preroll() {
        assert_eq!(score(&[1, 2, 3, 4], 2), vec![3, 4]);
        assert_eq!(score(&[1, 2], 0), vec![1, 2]);
    }
}
