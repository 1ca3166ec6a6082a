//! One (subject, exercise, dose) through the pipeline (DESIGN.md data flow, steps 3–7): the
//! template is instantiated for the subject and made dynamically consistent on the subject's
//! musculoskeletal model ([`exercises::consistency`]), muscle forces come from the muscle
//! stage on that model (EMG-assisted where the trial has EMG, [`msfe::ms::sartori_2014`]),
//! the knee stage solves the secondary coordinates on the subject's atlas knee, and — for a
//! full evaluation — the finite element sub-models of the knee's cartilage give the tissue
//! metrics; [`msfe::regions`] reduces them per region. An EMG-assisted evaluation at the
//! template's default dose also runs static optimisation through the knee stage, for the
//! report's comparison.
//!
//! Every evaluation is keyed by [`evaluation_key`]: a SHA-256 over the subject's inputs (the
//! subject record, the bytes of its model file, the knee's meshes and ligaments, the
//! cartilage material), the template's full text, the resolved dose, the settings, whether the
//! tissue stage runs, and the code version; the [`crate::cache::Cache`] stores results under
//! it (see [`crate::planning`]).

use std::collections::BTreeMap;
use std::time::Instant;

use atlas::entry::Entry;
use exercises::instantiate::{instantiate_with, InstantiateSettings};
use exercises::subject::Subject;
use exercises::template::{Dose, Template};
use msfe::fe::material::Biphasic;
use msfe::knee::model::KneeModel;
use msfe::ms::fluit_2014::GrfSettings;
use msfe::ms::model::Model;
use msfe::ms::sartori_2014::EmgInput;
use msfe::pipeline::{
    contact_by_region, joint, JointInput, JointRun, MuscleSolver, PipelineSettings, StageStatus,
    TissueResult, TissueRun,
};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::plan::{Curves, Diagnostics, Evaluation, JointLoads, MuscleSummary, PlateauMap, Tissue};
use crate::Result;

/// The code version that enters every key: the crate version and, when built from a git
/// checkout, its commit.
pub fn code_version() -> String {
    format!(
        "{}+{}",
        env!("CARGO_PKG_VERSION"),
        env!("KNEEPLAN_GIT_COMMIT")
    )
}

/// Settings of an evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvaluationSettings {
    /// Sampling rate of the instantiated trials [Hz].
    pub sample_hz: f64,
    /// Most frames per repetition: a repetition longer than `max_frames / sample_hz` (a
    /// minute's hold) is sampled at `max_frames` over its duration, and the finite element
    /// stage's largest step grows in proportion, so that a slow trial costs no more than a
    /// quick one.
    pub max_frames: usize,
    /// The prediction of the trials' reactions that makes them dynamically consistent.
    pub grf: GrfSettings,
    pub pipeline: PipelineSettings,
}

impl EvaluationSettings {
    /// The sampling rate [Hz] and the pipeline settings for a repetition of `duration_s`.
    pub fn for_duration(&self, duration_s: f64) -> (f64, PipelineSettings) {
        let mut p = self.pipeline.clone();
        if !(duration_s > 0.0 && self.max_frames > 0) {
            return (self.sample_hz, p);
        }
        let hz = self.sample_hz.min(self.max_frames as f64 / duration_s);
        p.fe.dt_max *= self.sample_hz / hz;
        (hz, p)
    }
}

impl Default for EvaluationSettings {
    fn default() -> Self {
        let mut pipeline = PipelineSettings::default();
        // A coarse sub-model for planning, not a converged one: from 300×2 to 2400×4
        // elements the regional peaks move by up to 59 % (median 19 %; principal stress up to
        // 49 %, shear strain up to 44 %), nearly all upwards; 1200×3 is within 20 % (median
        // 4 %) of 2400×4 (`kneeplan fe convergence --knee`, default subject, level walking).
        pipeline.fe.elements = 300;
        pipeline.fe.layers = 2;
        pipeline.fe.dt_max = 0.04;
        pipeline.fe_frame_stride = 2;
        EvaluationSettings {
            sample_hz: 50.0,
            // 8 s at 50 Hz: every template but the single-leg stance's hold (up to 60 s).
            max_frames: 400,
            grf: GrfSettings::default(),
            pipeline,
        }
    }
}

/// A subject ready to evaluate: its models, its knee and the key of all of it.
pub struct SubjectModels {
    pub subject: Subject,
    /// The musculoskeletal model muscle forces are solved on.
    pub ms_model: Model,
    /// The knee model (the subject's atlas knee on a JAM-style chain).
    pub knee: KneeModel,
    pub entry: Entry,
    pub material: Biphasic,
    /// Hash of everything above.
    pub key: String,
    /// What building the models noted (kept muscle points, scale factors).
    pub notes: Vec<String>,
    /// The subject's EMG calibration, as carried onto `ms_model` (keyed through the bytes
    /// given to [`SubjectModels::new`]).
    pub calibration: Option<crate::calibration::CalibrationSummary>,
}

/// Hex SHA-256 of `parts`, each length-prefixed.
pub fn digest(parts: &[&[u8]]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

impl SubjectModels {
    /// Keys the models: `model_bytes` are the bytes the models were read from (the subject's
    /// `.osim` or the embedded defaults' text).
    pub fn new(
        subject: Subject,
        ms_model: Model,
        knee: KneeModel,
        entry: Entry,
        material: Biphasic,
        model_bytes: &[&[u8]],
        notes: Vec<String>,
    ) -> Result<SubjectModels> {
        // The subject's goals, budget, lesions and description change no stage's result
        // (they enter the limits and the decision): a plan with other goals reuses the cache.
        let subject_json = json(&exercises::subject::Subject {
            description: String::new(),
            degenerations: Vec::new(),
            plan: Default::default(),
            ..subject.clone()
        });
        let attachments = json(&entry.attachments);
        let material_json = format!("{material:?}");
        let mut mesh_bytes = Vec::new();
        for (name, m) in &entry.meshes {
            mesh_bytes.extend_from_slice(name.as_bytes());
            for v in &m.vertices {
                for c in v.iter() {
                    mesh_bytes.extend_from_slice(&c.to_le_bytes());
                }
            }
            for t in &m.triangles {
                for i in t {
                    mesh_bytes.extend_from_slice(&i.to_le_bytes());
                }
            }
        }
        let mut parts: Vec<&[u8]> = vec![
            subject_json.as_bytes(),
            attachments.as_bytes(),
            material_json.as_bytes(),
            &mesh_bytes,
        ];
        parts.extend_from_slice(model_bytes);
        let key = digest(&parts);
        Ok(SubjectModels {
            subject,
            ms_model,
            knee,
            entry,
            material,
            key,
            notes,
            calibration: None,
        })
    }
}

/// Canonical JSON of a value, for hashing (serialising these types cannot fail).
fn json<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// The key of one evaluation.
pub fn evaluation_key(
    models: &SubjectModels,
    template: &Template,
    dose: &Dose,
    settings: &EvaluationSettings,
    tissue: bool,
) -> Result<String> {
    let text = template.to_toml()?;
    let dose = json(dose);
    let settings = json(settings);
    Ok(digest(&[
        models.key.as_bytes(),
        text.as_bytes(),
        dose.as_bytes(),
        settings.as_bytes(),
        &[u8::from(tissue)],
        code_version().as_bytes(),
    ]))
}

/// The name a finite element metric has in the plan, or None for one the plan does not judge.
pub fn plan_metric(fe_metric: &str) -> Option<&'static str> {
    msfe::fe::metrics::by_field(fe_metric)
        .filter(|m| m.judged)
        .map(|m| m.name)
}

/// `y` sampled at `t` (linear, held at the ends).
fn resample(tx: &[f64], y: &[f64], t: &[f64]) -> Vec<f64> {
    t.iter()
        .map(|&t| {
            let k = tx.partition_point(|x| *x <= t);
            match (k, tx.len()) {
                (_, 0) => f64::NAN,
                (0, _) => y[0],
                (k, n) if k >= n => y[n - 1],
                (k, _) => {
                    let s = (t - tx[k - 1]) / (tx[k] - tx[k - 1]);
                    y[k - 1] + s * (y[k] - y[k - 1])
                }
            }
        })
        .collect()
}

/// What the joint-level stages of an evaluation gave.
pub struct JointStages {
    /// The trial, dynamically consistent.
    pub trial: exercises::instantiate::Trial,
    /// The pipeline settings for this trial's duration.
    pub pipeline: PipelineSettings,
    pub muscles: msfe::pipeline::MuscleStage,
    pub knee: msfe::pipeline::KneeStage,
    pub summary: MuscleSummary,
    /// Static optimisation's joint loads, when an EMG-assisted solver ran at the default dose.
    pub static_optimization: Option<JointLoads>,
}

/// The joint-level stages of `template` at `dose` (resolved) for `models`: the trial
/// instantiated and made consistent, the muscle stage (EMG-assisted where it has EMG) and
/// the knee stage; times go into `diagnostics`.
pub fn joint_stages(
    models: &SubjectModels,
    template: &Template,
    dose: &Dose,
    settings: &EvaluationSettings,
    diagnostics: &mut Diagnostics,
) -> Result<JointStages> {
    let started = Instant::now();
    let (sample_hz, pipeline) =
        settings.for_duration(template.duration_s(dose, models.subject.height_m));
    let trial = instantiate_with(
        template,
        &models.subject,
        dose,
        &InstantiateSettings {
            sample_hz,
            ..InstantiateSettings::default()
        },
    )?;
    let trial = exercises::consistency::consistent(&trial, &models.ms_model, &settings.grf)?;
    diagnostics
        .seconds
        .insert("instantiate".into(), started.elapsed().as_secs_f64());
    let p = &pipeline;
    let channels = match &trial.emg {
        Some(e) => Some(exercises::emg_channels::template_emg(e)?),
        None => None,
    };
    let emg = match (&trial.emg, &channels) {
        (Some(envelopes), Some((channels, gain))) => Some(EmgInput {
            envelopes,
            channels,
            gain: *gain,
        }),
        _ => None,
    };
    let ms_trial = trial.ms_trial(models.ms_model.clone());
    let input = JointInput {
        trial: &ms_trial,
        emg: emg.as_ref(),
        knee: &models.knee,
        kinematics: &trial.kinematics,
        external: Some(&trial.external_loads),
        entry: Some(&models.entry.manifest.id),
    };
    let JointRun {
        muscles: ms, knee, ..
    } = joint(&input, p)?;
    diagnostics.ms_frames = ms.frames;
    diagnostics.ms_failed_times_s = ms.failed_times.clone();
    diagnostics.ms_max_residual_nm = ms.max_residual;
    diagnostics.seconds.insert("muscles".into(), ms.seconds);
    let summary = MuscleSummary {
        solver: ms.solver.name().into(),
        has_emg: emg.is_some(),
        moments: ms.moments.clone(),
        emg_rms_error: mean(ms.emg.iter().map(|t| t.rms_error)),
        emg_correlation: mean(ms.emg.iter().map(|t| t.correlation)),
        gains: ms.gains.clone(),
        efforts: crate::strengthening::group_efforts(
            &ms_trial.model,
            &ms.activation,
            models.subject.side.suffix(),
        ),
    };
    diagnostics.knee_frames = knee.time.len();
    diagnostics.knee_failed_times_s = knee.failed_times.clone();
    diagnostics.knee_max_residual = knee.max_residual;
    diagnostics.seconds.insert("knee".into(), knee.seconds);
    // Static optimisation beside an EMG-assisted solver, at the template's default dose.
    let static_optimization = if ms.solver != MuscleSolver::StaticOptimization
        && template.resolve_dose(&Dose::new())? == *dose
    {
        let JointRun {
            muscles: so,
            knee: k,
            ..
        } = joint(&JointInput { emg: None, ..input }, p)?;
        let (peak, share) = k.peak_tf();
        diagnostics
            .seconds
            .insert("static_optimization".into(), so.seconds + k.seconds);
        Some(JointLoads {
            peak_tf_force_bw: peak / k.body_weight_n,
            medial_share: share,
            peak_pf_force_bw: k.pf_force_n.iter().copied().fold(0.0, f64::max) / k.body_weight_n,
        })
    } else {
        None
    };
    Ok(JointStages {
        trial,
        pipeline,
        muscles: ms,
        knee,
        summary,
        static_optimization,
    })
}

/// Evaluates `template` at `dose` (resolved) for `models` under the key `hash`
/// ([`evaluation_key`]); `tissue` runs the finite element stage. Caching is the caller's
/// (`crate::planning`), which also records failures.
pub fn evaluate(
    models: &SubjectModels,
    template: &Template,
    dose: &Dose,
    settings: &EvaluationSettings,
    tissue: bool,
    hash: String,
) -> Result<Evaluation> {
    let mut diagnostics = Diagnostics::default();
    let started = Instant::now();
    let JointStages {
        trial,
        pipeline,
        muscles: _,
        knee,
        summary,
        static_optimization,
    } = joint_stages(models, template, dose, settings, &mut diagnostics)?;
    let p = &pipeline;
    let bw = knee.body_weight_n;
    let (peak_tf, medial_share) = knee.peak_tf();
    let contact = contact_by_region(&models.entry, &knee.pressures)?;

    let mut regions: BTreeMap<String, BTreeMap<String, f64>> = BTreeMap::new();
    let mut curves = Curves {
        time_s: knee.time.clone(),
        tf_force_bw: knee.tf_force_n.iter().map(|f| f / bw).collect(),
        medial_force_bw: knee.medial_force_n.iter().map(|f| f / bw).collect(),
        lateral_force_bw: knee.lateral_force_n.iter().map(|f| f / bw).collect(),
        regions: BTreeMap::new(),
    };
    let pressure_times = knee.pressures.times();
    for (region, series) in &contact {
        let peak = series.iter().copied().fold(0.0, f64::max);
        let series = resample(&pressure_times, series, &knee.time);
        regions
            .entry(region.clone())
            .or_default()
            .insert("contact_pressure_mpa".into(), peak);
        curves
            .regions
            .entry(region.clone())
            .or_default()
            .insert("contact_pressure_mpa".into(), series);
    }
    let mut plateau = None;
    if tissue {
        let fe_started = Instant::now();
        let TissueRun { results, status } =
            msfe::pipeline::tissue(&models.entry, &knee.pressures, &models.material, p)?;
        if let StageStatus::Failed { what, at, status } = status {
            return Err(msfe::MsfeError::NotConverged { what, at, status }.into());
        }
        diagnostics
            .seconds
            .insert("tissue".into(), fe_started.elapsed().as_secs_f64());
        for r in &results {
            diagnostics.fe_steps += r.results.run.steps;
            diagnostics.fe_cuts += r.results.run.step_cuts;
            diagnostics.fe_dofs += r.dofs;
            for rr in r.results.regions.values() {
                for (region, qs) in &rr.regions {
                    for (q, s) in qs {
                        let Some(name) = plan_metric(q) else { continue };
                        let (peak, _) = s.peak_p95();
                        if !peak.is_finite() {
                            continue;
                        }
                        regions
                            .entry(region.clone())
                            .or_default()
                            .insert(name.into(), peak);
                        curves
                            .regions
                            .entry(region.clone())
                            .or_default()
                            .insert(name.into(), resample(&rr.time, &s.p95, &knee.time));
                    }
                }
            }
            if r.results.structure == "tibial_cartilage" {
                plateau = plateau_map(&models.entry, r);
            }
        }
    }
    diagnostics
        .seconds
        .insert("total".into(), started.elapsed().as_secs_f64());
    Ok(Evaluation {
        exercise: template.name.clone(),
        dose: dose.clone(),
        hash,
        repetition_s: trial.repetition_s,
        peak_tf_force_bw: peak_tf / bw,
        medial_share,
        peak_pf_force_bw: knee.pf_force_n.iter().copied().fold(0.0, f64::max) / bw,
        tissue: if tissue { Tissue::Fe } else { Tissue::KneeOnly },
        regions,
        curves,
        plateau,
        diagnostics,
        muscles: summary,
        static_optimization,
        consistency: trial.consistency.clone(),
    })
}

/// The mean of `v` (0 when empty).
fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n > 0 {
        s / n as f64
    } else {
        0.0
    }
}

/// The tibial surface in the plateau frame with its peak stresses.
fn plateau_map(entry: &Entry, r: &TissueResult) -> Option<PlateauMap> {
    let frame = &entry.manifest.landmarks.tibial.as_ref()?.frame;
    Some(PlateauMap {
        structure: r.results.structure.clone(),
        points_mm: r
            .surface
            .vertices
            .iter()
            .map(|v| {
                let l = frame.local(v) * 1e3;
                [l.x, l.y]
            })
            .collect(),
        triangles: r.surface.triangles.clone(),
        peak_max_principal_stress_mpa: r.peak_max_principal_stress_mpa.clone(),
        region: r.region.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_repetitions_are_sampled_at_most_max_frames_times() {
        let s = EvaluationSettings::default();
        let (hz, p) = s.for_duration(1.2);
        assert!((hz - s.sample_hz).abs() < 1e-12);
        assert!((p.fe.dt_max - s.pipeline.fe.dt_max).abs() < 1e-15);
        // A minute's hold: 400 frames, and finite element steps as far apart as its frames.
        let (hz, p) = s.for_duration(60.0);
        assert!((hz * 60.0 - s.max_frames as f64).abs() < 1e-9);
        assert!((p.fe.dt_max - s.pipeline.fe.dt_max * 7.5).abs() < 1e-12);
        // A duration the template cannot give keeps the settings.
        let (hz, _) = s.for_duration(f64::NAN);
        assert!((hz - s.sample_hz).abs() < 1e-12);
    }

    #[test]
    fn resampling_interpolates_and_holds_the_ends() {
        let tx = [0.0, 1.0, 2.0];
        let y = [0.0, 10.0, 0.0];
        let r = resample(&tx, &y, &[-1.0, 0.5, 1.0, 1.5, 3.0]);
        let want = [0.0, 5.0, 10.0, 5.0, 0.0];
        for (a, b) in r.iter().zip(want) {
            // Piecewise-linear data: exact up to rounding.
            assert!((a - b).abs() < 1e-12, "{r:?}");
        }
    }

    #[test]
    fn digests_separate_their_parts() {
        // Length prefixes: ("ab", "c") and ("a", "bc") must not collide.
        assert_ne!(digest(&[b"ab", b"c"]), digest(&[b"a", b"bc"]));
        assert_eq!(digest(&[b"x"]).len(), 64);
    }
}
