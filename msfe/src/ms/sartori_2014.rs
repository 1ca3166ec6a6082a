//! EMG-assisted muscle forces on the whole model: the hybrid of Sartori, Farina & Lloyd
//! (2014), as CEINMS runs it, posed on static optimisation's problem
//! ([`crate::ms::static_optimization`]).
//!
//! Over the frames t of a trial, with x_t the controls of frame t (muscle activations, then
//! the reserve and residual controls) and A_t x_t = b_t static optimisation's equations of
//! motion (every free coordinate's moment met, by muscles or by weak reserves):
//!
//! ```text
//! minimise   Σ_t [ Σ_i x_ti²  +  γ Σ_{m tracked} (x_tm − ū_tm)² ]
//! subject to A_t x_t = b_t,   lb ≤ x_t ≤ ub,
//!            ū_tm = Σ_{c drives m} g_c u_tc / n_m,   g_lo ≤ g_c ≤ g_hi
//! ```
//!
//! u_c is the neural activation of EMG channel c: its envelope (the excitation) through the
//! activation dynamics of Lloyd & Besier (2003) ([`crate::ms::activation::lloyd_besier_2003`]);
//! a muscle driven by n_m channels takes their mean, as CEINMS's `<Channels>` do. Muscles
//! that no channel drives are synthesised by the first term alone (static optimisation).
//! The joint moments are tracked as static optimisation tracks them: equalities met by the
//! muscles, with weak reserve actuators whose squared controls are the moment error.
//!
//! The gain g_c says what the envelope's unit means:
//! * [`EmgGain::Free`]: envelopes normalised to their own peak in the activity (the
//!   normative EMG of a template) give timing and relative size, not amplitude, so each
//!   channel takes one gain over the trial, solved with the activations. The tracking then
//!   asks each muscle to follow its envelope's shape; it does not fix the level.
//! * [`EmgGain::Fixed`]: envelopes normalised as the subject's calibration was (the largest
//!   value over the subject's trials, CEINMS's convention), so g_c = 1 and the frames
//!   separate.
//!
//! The problem is convex (a quadratic programme) and solved in one piece with Clarabel.
//!
//! # Departures from Sartori et al. 2014 and CEINMS
//! * Activations, not excitations, are adjusted, and the activation's non-linearity (the
//!   shape factor A) is not applied: with a free gain it would not be separable from the
//!   level, and it keeps the problem a quadratic programme.
//! * The moment error is carried by reserve actuators inside static optimisation's
//!   equalities (their weight is their optimal force), not by a separate α term over the
//!   tracked degrees of freedom; every free coordinate of the model is tracked.
//! * Muscle forces are static optimisation's: rigid tendon, force–length–velocity at the
//!   frame's state (OpenSim's `use_muscle_physiology`), not CEINMS's Lloyd–Besier units.
//! * CEINMS anneals each frame; this solves all frames together (needed for the free gains).
//!
//! Sartori M, Farina D, Lloyd DG. Hybrid neuromusculoskeletal modeling to best track joint
//! moments using a balance between muscle excitations derived from electromyograms and
//! optimization. *J Biomech* 47(15):3613–3621, 2014.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::activation::{ActivationParams, LloydBesier2003};
use super::motion::AccelerationMethod;
use super::muscle_analysis::PathEvaluator;
use super::static_optimization::{
    FrameProblem, FrameStatus, SoFrame, SoSettings, StaticOptimization,
};
use super::tools::{external_loads_at, recorded_rows, Trial};
use crate::io::ceinms::MuscleGroup;
use crate::io::sto::Table;
use crate::{MsfeError, Result};

/// Weight of the EMG tracking against the summed squared activations: the ratio of the
/// weights in CEINMS's hybrid example (`β` = 2 on the tracking, `γ` = 3 on the squared
/// excitations; CEINMS manual, execution configuration file).
pub const CEINMS_TRACKING_WEIGHT: f64 = 2.0 / 3.0;

/// What an envelope's unit means for the tracking.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum EmgGain {
    /// One gain per channel over the trial, solved with the activations, within
    /// [`min`, `max`] (envelopes normalised to their own peak).
    Free {
        /// Smallest gain [-]. Default 0. Bounds [0, max].
        min: f64,
        /// Largest gain: the peak activation an envelope's peak may stand for [-]. Default 1.
        /// Bounds (0, 1].
        max: f64,
    },
    /// Gain 1: the envelopes are activations' inputs as they are (normalised as the
    /// subject's calibration was).
    Fixed,
}

impl Default for EmgGain {
    fn default() -> Self {
        EmgGain::Free { min: 0.0, max: 1.0 }
    }
}

/// Settings of the hybrid solver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HybridSettings {
    /// γ, the weight of the EMG tracking [-]. Default [`CEINMS_TRACKING_WEIGHT`]. Bounds
    /// [0, ∞); 0 is static optimisation.
    pub tracking_weight: f64,
    /// Activation dynamics of every channel (the shape factor is not used, see the module
    /// docs). Default CEINMS's (C₁ = C₂ = −0.5, d = 0.01 s).
    pub activation: ActivationParams,
}

impl Default for HybridSettings {
    fn default() -> Self {
        HybridSettings {
            tracking_weight: CEINMS_TRACKING_WEIGHT,
            activation: ActivationParams::default(),
        }
    }
}

impl HybridSettings {
    /// Checks the bounds; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |parameter: &'static str, value: f64, expected: &str| MsfeError::InvalidParameter {
                component: "hybrid solver".into(),
                parameter,
                value,
                expected: expected.into(),
            };
        if !(self.tracking_weight >= 0.0 && self.tracking_weight.is_finite()) {
            return Err(bad("tracking_weight", self.tracking_weight, ">= 0"));
        }
        self.activation.validate("hybrid solver")
    }
}

impl EmgGain {
    /// Checks the bounds; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        if let EmgGain::Free { min, max } = *self {
            let bad =
                |parameter: &'static str, value: f64, expected: &str| MsfeError::InvalidParameter {
                    component: "EMG gain".into(),
                    parameter,
                    value,
                    expected: expected.into(),
                };
            if !(max > 0.0 && max <= 1.0) {
                return Err(bad("gain.max", max, "in (0, 1]"));
            }
            if !(min >= 0.0 && min <= max) {
                return Err(bad("gain.min", min, "in [0, gain.max]"));
            }
        }
        Ok(())
    }
}

/// The EMG a trial's muscles are assisted by.
#[derive(Clone, Copy, Debug)]
pub struct EmgInput<'a> {
    /// Envelopes, one column per channel.
    pub envelopes: &'a Table,
    /// Each channel and the muscles it drives (model names).
    pub channels: &'a [MuscleGroup],
    /// What an envelope's unit means.
    pub gain: EmgGain,
}

/// Which limit of the EMG-assisted problem is solved.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Drive {
    /// The hybrid of the module docs.
    Hybrid,
    /// EMG-driven: every tracked muscle at its EMG's activation (ū), the others inactive,
    /// the reserves carrying what the EMG does not; with free gains, the gains that leave
    /// the reserves least.
    EmgDriven,
}

/// How one tracked muscle followed its EMG.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MuscleTracking {
    pub muscle: String,
    /// RMS of activation − ū over the frames [-].
    pub rms_error: f64,
    /// Pearson correlation of the activation with ū over the frames [-] (0 when either
    /// is constant).
    pub correlation: f64,
    /// Largest ū over the frames [-].
    pub peak_target: f64,
}

/// What the hybrid solver gave.
#[derive(Clone, Debug)]
pub struct HybridRun {
    /// Activations and controls (columns as static optimisation's).
    pub activation: Table,
    /// Forces of every control [N or N·m] (muscles, then actuators).
    pub force: Table,
    pub frames: Vec<SoFrame>,
    /// Gain of every channel, by name.
    pub gains: BTreeMap<String, f64>,
    pub tracking: Vec<MuscleTracking>,
    /// Interior-point iterations of the one solve.
    pub iterations: u32,
}

/// The channels' neural activations at `times`: each envelope column of `emg` through the
/// linear part of the activation dynamics at the table's own sampling, then interpolated.
fn neural_activations(
    emg: &Table,
    channels: &[MuscleGroup],
    p: &ActivationParams,
    times: &[f64],
) -> Result<Vec<Vec<f64>>> {
    let n = emg.nrows();
    if n < 2 {
        return Err(MsfeError::Parse {
            path: emg.path.clone(),
            line: 1,
            message: "EMG envelopes need at least two rows".into(),
        });
    }
    let dt = (emg.time[n - 1] - emg.time[0]) / (n - 1) as f64;
    if let (Some(&a), Some(&b)) = (times.first(), times.last()) {
        emg.check_range(a, b)?;
    }
    let linear = ActivationParams {
        shape_factor: 0.0,
        ..*p
    };
    channels
        .iter()
        .map(|ch| {
            let c = emg
                .column_index(&ch.name)
                .ok_or_else(|| MsfeError::NotFound {
                    path: emg.path.clone(),
                    what: "EMG channel",
                    name: ch.name.clone(),
                    context: " (the channel map names it)".into(),
                })?;
            let col = &emg.columns[c];
            if let Some(r) = col.iter().position(|v| !v.is_finite() || *v < 0.0) {
                return Err(MsfeError::Parse {
                    path: emg.path.clone(),
                    line: r + 1,
                    message: format!(
                        "EMG channel '{}' is {} at t = {} s; envelopes are finite and non-negative",
                        ch.name, col[r], emg.time[r]
                    ),
                });
            }
            let mut u = Vec::with_capacity(n);
            LloydBesier2003::activations(&linear, col, dt, &mut u);
            Ok(times
                .iter()
                .map(|&t| crate::io::sto::interp_linear(&emg.time, &u, t))
                .collect())
        })
        .collect()
}

/// Muscles of `so` driven by `channels`: per enabled muscle, the channel indices that drive
/// it. A channel naming a muscle the model does not have is an error.
fn drivers(so: &StaticOptimization, channels: &[MuscleGroup]) -> Result<Vec<Vec<usize>>> {
    let names = so.control_names();
    let nm = so.muscles().len();
    let mut out = vec![Vec::new(); nm];
    for (c, ch) in channels.iter().enumerate() {
        if ch.muscles.is_empty() {
            return Err(MsfeError::Invalid(format!(
                "EMG channel '{}' drives no muscle",
                ch.name
            )));
        }
        for m in &ch.muscles {
            let i = names[..nm]
                .iter()
                .position(|n| n == m)
                .ok_or_else(|| MsfeError::NotFound {
                    path: std::path::PathBuf::from("channel map"),
                    what: "muscle",
                    name: m.clone(),
                    context: format!(
                        " (EMG channel '{}' drives it; the model has no enabled muscle of that name)",
                        ch.name
                    ),
                })?;
            if !out[i].contains(&c) {
                out[i].push(c);
            }
        }
    }
    Ok(out)
}

/// The hybrid solver (or its EMG-driven limit, `drive`) over `trial` (every
/// `step_interval`-th frame, as static optimisation records them), assisted by `emg`, with
/// static optimisation's `so` settings (the activation exponent must be 2).
pub fn hybrid(
    trial: &Trial,
    emg: &EmgInput,
    so: &SoSettings,
    settings: &HybridSettings,
    drive: Drive,
    step_interval: usize,
) -> Result<HybridRun> {
    settings.validate()?;
    emg.gain.validate()?;
    let channels = emg.channels;
    if (so.activation_exponent - 2.0).abs() > 1e-12 {
        return Err(MsfeError::InvalidParameter {
            component: "hybrid solver".into(),
            parameter: "activation_exponent",
            value: so.activation_exponent,
            expected: "2 (the hybrid objective is quadratic)".into(),
        });
    }
    let model = &trial.model;
    let opt = StaticOptimization::new(model, so.clone())?;
    let motion = trial.motion(AccelerationMethod::SplineOfSpeeds)?;
    let rows = recorded_rows(&motion, trial.t0, trial.t1, step_interval);
    let times: Vec<f64> = rows.iter().map(|&r| motion.time[r]).collect();
    let drives = drivers(&opt, channels)?;
    let u = neural_activations(emg.envelopes, channels, &settings.activation, &times)?;
    let problems: Vec<FrameProblem> = rows
        .par_iter()
        .map_init(
            || PathEvaluator::new(model),
            |pe, &r| {
                let loads = match &trial.external_loads {
                    Some(e) => {
                        let fk = opt.inverse_dynamics().frame_kinematics(&motion.q[r]);
                        external_loads_at(model, e, motion.time[r], &fk.poses).0
                    }
                    None => Vec::new(),
                };
                opt.frame_problem(pe, &motion.q[r], &motion.u[r], &motion.udot[r], &loads)
            },
        )
        .collect();
    let free_gains = matches!(emg.gain, EmgGain::Free { .. });
    let nmus = opt.muscles().len();
    let (x, gains, status, iterations) = solve(
        &problems,
        &drives,
        nmus,
        &u,
        channels.len(),
        emg.gain,
        settings,
        drive,
    )?;
    let names = opt.control_names();
    let mut frames = Vec::with_capacity(problems.len());
    for (k, p) in problems.into_iter().enumerate() {
        frames.push(p.frame(times[k], x[k].clone(), status.clone(), iterations));
    }
    let mut activation = Table::new("Hybrid EMG-assisted optimisation", names.clone());
    activation.description = format!(
        "activations and controls of the {} solver (tracking weight {}, {} gains)",
        match drive {
            Drive::Hybrid => "hybrid",
            Drive::EmgDriven => "EMG-driven",
        },
        settings.tracking_weight,
        if free_gains { "free" } else { "fixed" }
    );
    let mut force = Table::new("Hybrid EMG-assisted optimisation", names.clone());
    force.description = "forces of the muscles [N] and actuators [N or N·m]".into();
    for f in &frames {
        activation.push_row(f.time, &f.controls);
        force.push_row(f.time, &f.forces);
    }
    let tracking = (0..nmus)
        .filter(|&i| !drives[i].is_empty())
        .map(|i| {
            let target: Vec<f64> = (0..frames.len())
                .map(|k| target_of(&drives[i], &gains, &u, k))
                .collect();
            let a: Vec<f64> = frames.iter().map(|f| f.controls[i]).collect();
            MuscleTracking {
                muscle: names[i].clone(),
                rms_error: (a
                    .iter()
                    .zip(&target)
                    .map(|(a, t)| (a - t).powi(2))
                    .sum::<f64>()
                    / a.len().max(1) as f64)
                    .sqrt(),
                correlation: correlation(&a, &target),
                peak_target: target.iter().copied().fold(0.0, f64::max),
            }
        })
        .collect();
    Ok(HybridRun {
        activation,
        force,
        frames,
        gains: channels
            .iter()
            .zip(&gains)
            .map(|(c, g)| (c.name.clone(), *g))
            .collect(),
        tracking,
        iterations,
    })
}

/// ū of a muscle driven by `by` at frame k.
fn target_of(by: &[usize], gains: &[f64], u: &[Vec<f64>], k: usize) -> f64 {
    by.iter().map(|&c| gains[c] * u[c][k]).sum::<f64>() / by.len() as f64
}

/// Pearson correlation (0 when either series is constant).
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().max(1) as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

/// Solution per frame, gains, status and iterations.
type Solution = (Vec<Vec<f64>>, Vec<f64>, FrameStatus, u32);

/// The quadratic programme of the module docs, in one piece: `drive[m]` the channels of
/// muscle m (the first `nmus` controls).
#[allow(clippy::too_many_arguments)]
fn solve(
    problems: &[FrameProblem],
    drive: &[Vec<usize>],
    nmus: usize,
    u: &[Vec<f64>],
    nc: usize,
    gain: EmgGain,
    s: &HybridSettings,
    mode: Drive,
) -> Result<Solution> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::*;
    let nt = problems.len();
    let n = problems.first().map_or(0, |p| p.controls());
    if nt == 0 || n == 0 {
        return Err(MsfeError::Invalid(
            "the hybrid solver needs at least one frame with controls".into(),
        ));
    }
    let (gmin, gmax, free) = match gain {
        EmgGain::Free { min, max } => (min, max, true),
        EmgGain::Fixed => (1.0, 1.0, false),
    };
    let ng = if free { nc } else { 0 };
    let nv = nt * n + ng;
    let driven = mode == Drive::EmgDriven;
    let gamma = if driven { 0.0 } else { s.tracking_weight };
    let g0 = nt * n;
    // Upper triangle of P as (row, col) → value; q.
    let mut p: BTreeMap<(usize, usize), f64> = BTreeMap::new();
    let mut q = vec![0.0; nv];
    let mut add = |i: usize, j: usize, v: f64| {
        let key = if i <= j { (i, j) } else { (j, i) };
        *p.entry(key).or_insert(0.0) += v;
    };
    for t in 0..nt {
        for i in 0..n {
            // EMG-driven: the muscles are fixed by their EMG or off; only the reserves cost.
            if !(driven && i < nmus) {
                add(t * n + i, t * n + i, 2.0);
            }
        }
        for (m, by) in drive.iter().enumerate() {
            if by.is_empty() || gamma == 0.0 {
                continue;
            }
            let xi = t * n + m;
            let w = 1.0 / by.len() as f64;
            add(xi, xi, 2.0 * gamma);
            if free {
                for &c in by {
                    add(xi, g0 + c, -2.0 * gamma * w * u[c][t]);
                    for &d in by {
                        // Both orders of (c, d) land here; halve the off-diagonal ones.
                        let v = 2.0 * gamma * w * w * u[c][t] * u[d][t];
                        add(g0 + c, g0 + d, if c == d { v } else { 0.5 * v });
                    }
                }
            } else {
                q[xi] -= 2.0 * gamma * target_of(by, &vec![1.0; nc], u, t);
            }
        }
    }
    // Constraints: equalities per frame, then bounds.
    let mut rows: Vec<Vec<(usize, f64)>> = Vec::new();
    let mut rhs = Vec::new();
    for (t, pr) in problems.iter().enumerate() {
        if pr.controls() != n {
            return Err(MsfeError::Invalid(
                "the frames of a hybrid solve have different controls".into(),
            ));
        }
        for r in 0..pr.rows() {
            rows.push(
                (0..n)
                    .filter(|&i| pr.a[r * n + i] != 0.0)
                    .map(|i| (t * n + i, pr.a[r * n + i]))
                    .collect(),
            );
            rhs.push(pr.b[r]);
        }
    }
    if driven {
        for (t, pr) in problems.iter().enumerate() {
            for (m, by) in drive.iter().enumerate().take(nmus) {
                let mut row = vec![(t * n + m, 1.0)];
                let mut b = 0.0;
                if by.is_empty() {
                    b = pr.lb[m].max(0.0);
                } else if free {
                    let w = 1.0 / by.len() as f64;
                    for &c in by {
                        row.push((g0 + c, -w * u[c][t]));
                    }
                } else {
                    b = target_of(by, &vec![1.0; nc], u, t);
                }
                rows.push(row);
                rhs.push(b);
            }
        }
    }
    let neq = rows.len();
    let finite = |v: f64| v.is_finite() && v.abs() < 1e299;
    for (t, pr) in problems.iter().enumerate() {
        for i in 0..n {
            if finite(pr.lb[i]) {
                rows.push(vec![(t * n + i, -1.0)]);
                rhs.push(-pr.lb[i]);
            }
            if finite(pr.ub[i]) {
                rows.push(vec![(t * n + i, 1.0)]);
                rhs.push(pr.ub[i]);
            }
        }
    }
    for c in 0..ng {
        rows.push(vec![(g0 + c, -1.0)]);
        rhs.push(-gmin);
        rows.push(vec![(g0 + c, 1.0)]);
        rhs.push(gmax);
    }
    let nin = rows.len() - neq;
    let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nv];
    for (r, row) in rows.iter().enumerate() {
        for &(c, v) in row {
            cols[c].push((r, v));
        }
    }
    let csc = |cols: Vec<Vec<(usize, f64)>>, nr: usize| {
        let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
        for c in &cols {
            for &(r, v) in c {
                rowval.push(r);
                nzval.push(v);
            }
            colptr.push(rowval.len());
        }
        CscMatrix::new(nr, cols.len(), colptr, rowval, nzval)
    };
    let amat = csc(cols, rows.len());
    let mut pcols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nv];
    for ((i, j), v) in p {
        pcols[j].push((i, v));
    }
    let pmat = csc(pcols, nv);
    let cones = [ZeroConeT(neq), NonnegativeConeT(nin)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .tol_gap_abs(1e-8)
        .tol_gap_rel(1e-8)
        .tol_feas(1e-8)
        .build()
        .unwrap_or_default();
    let mut solver = DefaultSolver::new(&pmat, &q, &amat, &rhs, &cones, settings)
        .map_err(|e| MsfeError::Invalid(format!("hybrid solver: {e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    let status = FrameStatus::of(sol.status);
    let x = (0..nt)
        .map(|t| sol.x[t * n..(t + 1) * n].to_vec())
        .collect();
    let gains = if free {
        sol.x[g0..g0 + ng].to_vec()
    } else {
        vec![1.0; nc]
    };
    Ok((x, gains, status, sol.iterations))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(a: Vec<f64>, b: Vec<f64>, n: usize) -> FrameProblem {
        FrameProblem {
            a,
            b,
            lb: vec![0.0; n],
            ub: vec![1.0; n],
            strength: vec![1.0; n],
            passive: Vec::new(),
        }
    }

    #[test]
    fn without_tracking_it_is_static_optimisation() {
        // min a1² + a2² s.t. 2 a1 + a2 = 1 → (0.4, 0.2) at every frame.
        let ps = vec![problem(vec![2.0, 1.0], vec![1.0], 2); 3];
        let s = HybridSettings {
            tracking_weight: 0.0,
            ..Default::default()
        };
        let (x, _, st, _) = solve(
            &ps,
            &[vec![0], vec![]],
            2,
            &[vec![0.5; 3]],
            1,
            EmgGain::default(),
            &s,
            Drive::Hybrid,
        )
        .unwrap();
        assert_eq!(st, FrameStatus::Solved);
        for xt in &x {
            assert!(
                (xt[0] - 0.4).abs() < 1e-6 && (xt[1] - 0.2).abs() < 1e-6,
                "{xt:?}"
            );
        }
    }

    #[test]
    fn fixed_gains_pull_a_tracked_muscle_to_its_emg_by_hand() {
        // min a1² + a2² + γ (a1 − û)² s.t. a1 + a2 = 1: stationarity 2a1 + 2γ(a1 − û) =
        // 2a2 gives a1 = (1 + γ û) / (2 + γ).
        let (gamma, uhat) = (0.5, 0.9);
        let ps = vec![problem(vec![1.0, 1.0], vec![1.0], 2)];
        let s = HybridSettings {
            tracking_weight: gamma,
            ..Default::default()
        };
        let (x, g, _, _) = solve(
            &ps,
            &[vec![0], vec![]],
            2,
            &[vec![uhat]],
            1,
            EmgGain::Fixed,
            &s,
            Drive::Hybrid,
        )
        .unwrap();
        let want = (1.0 + gamma * uhat) / (2.0 + gamma);
        // Interior point to a 1e-8 gap on an objective of order 1.
        assert!((x[0][0] - want).abs() < 1e-6, "{:?} vs {want}", x[0]);
        assert_eq!(g, vec![1.0]);
    }

    #[test]
    fn a_free_gain_follows_the_shape_and_sets_its_own_level() {
        // Two frames, one tracked muscle a1 with envelope (1, 0.5); a1 + a2 = d_t. With a
        // free gain the tracked muscle's activations stay proportional to its envelope when
        // that costs nothing: d = (0.8, 0.4) is met by a1 = g (1, 0.5), a2 = a1 at
        // g = 0.4 exactly (each frame's SO optimum a1 = a2 = d/2 is proportional).
        let ps = vec![
            problem(vec![1.0, 1.0], vec![0.8], 2),
            problem(vec![1.0, 1.0], vec![0.4], 2),
        ];
        let s = HybridSettings {
            tracking_weight: 1.0,
            ..Default::default()
        };
        let (x, g, _, _) = solve(
            &ps,
            &[vec![0], vec![]],
            2,
            &[vec![1.0, 0.5]],
            1,
            EmgGain::default(),
            &s,
            Drive::Hybrid,
        )
        .unwrap();
        assert!((g[0] - 0.4).abs() < 1e-5, "{g:?}");
        assert!(
            (x[0][0] - 0.4).abs() < 1e-5 && (x[1][0] - 0.2).abs() < 1e-5,
            "{x:?}"
        );
    }

    #[test]
    fn bad_settings_are_named() {
        let mut s = HybridSettings {
            tracking_weight: -1.0,
            ..Default::default()
        };
        assert!(format!("{}", s.validate().unwrap_err()).contains("tracking_weight"));
        s.tracking_weight = 1.0;
        assert!(s.validate().is_ok());
        let g = EmgGain::Free { min: 0.5, max: 0.2 };
        assert!(format!("{}", g.validate().unwrap_err()).contains("gain.min"));
        let g = EmgGain::Free { min: 0.0, max: 1.5 };
        assert!(format!("{}", g.validate().unwrap_err()).contains("gain.max"));
    }

    #[test]
    fn emg_driven_fixes_the_tracked_muscles_and_leaves_the_rest_to_the_reserve() {
        // Controls: muscle 0 (tracked, fixed gain, û = 0.3), muscle 1 (untracked), reserve 2;
        // 1·a0 + 1·a1 + 1·r = 1 → a0 = 0.3, a1 = 0 (its lower bound), r = 0.7.
        let ps = vec![FrameProblem {
            a: vec![1.0, 1.0, 1.0],
            b: vec![1.0],
            lb: vec![0.0, 0.0, -10.0],
            ub: vec![1.0, 1.0, 10.0],
            strength: vec![1.0; 3],
            passive: Vec::new(),
        }];
        let (x, _, _, _) = solve(
            &ps,
            &[vec![0], vec![]],
            2,
            &[vec![0.3]],
            1,
            EmgGain::Fixed,
            &HybridSettings::default(),
            Drive::EmgDriven,
        )
        .unwrap();
        // Interior point to a 1e-8 gap on an objective of order 1.
        assert!((x[0][0] - 0.3).abs() < 1e-6, "{:?}", x[0]);
        assert!(x[0][1].abs() < 1e-6, "{:?}", x[0]);
        assert!((x[0][2] - 0.7).abs() < 1e-6, "{:?}", x[0]);
    }
}
