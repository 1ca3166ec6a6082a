//! A subject's EMG calibration carried onto the plan's musculoskeletal model: the calibrated
//! muscle-tendon parameters of `kneeplan ms calibrate` (or a CEINMS calibrated subject XML)
//! drive every template the plan evaluates.
//!
//! A calibration (Lloyd & Besier 2003; CEINMS, Pizzolato et al. 2015) adjusts each muscle's
//! strength coefficient, optimal fibre length and tendon slack length on the model it was run
//! on (the subject's own `.osim`). The plan solves muscle forces on kneeplan's generic model
//! scaled to the subject, whose muscles are named otherwise, so the calibration is carried as
//! what it changed, not as values:
//!
//! ```text
//! F_max,g ← F_max,g · s · F_max,c / F_max,ref      l_opt,g ← l_opt,g · l_opt,c / l_opt,ref
//! l_ts,g  ← l_ts,g · l_ts,c / l_ts,ref
//! ```
//!
//! with s the calibrated strength coefficient, c the calibrated and ref the calibrated model's
//! own values of the muscle, and g each generic muscle that stands for it
//! ([`exercises::muscle_names`]). A generic muscle several calibrated muscles stand for takes
//! the mean of their factors; generic muscles none stands for keep theirs. The factors are the
//! calibrated subject as a whole over its model, so they carry what its uncalibrated subject
//! set as well as what the calibration changed (CEINMS-RT's example subject starts most
//! strength coefficients at 0.1–0.6 and calibrates the ankle's four muscles). The activation
//! parameters (C1, C2, the shape factor A) are not carried: the templates' EMG is normalised
//! to its own peak and scaled by the hybrid solver's per-channel gain
//! ([`msfe::ms::sartori_2014`]).
//!
//! Lloyd DG, Besier TF. An EMG-driven musculoskeletal model to estimate muscle forces and knee
//! joint moments in vivo. *J Biomech* 36(6):765–776, 2003. Pizzolato C, Lloyd DG, Sartori M,
//! et al. CEINMS: a toolbox to investigate the influence of different neural control
//! solutions on the prediction of muscle excitation and joint moments during dynamic motor
//! tasks. *J Biomech* 48(14):3929–3936, 2015.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use exercises::muscle_names::MuscleNames;
use msfe::io::ceinms::CeinmsMuscle;
use msfe::ms::emg_assisted::EmgSubject;
use msfe::ms::model::Model;
use serde::{Deserialize, Serialize};

use crate::{PlannerError, Result};

/// A calibration as read: the calibrated muscles and the model they were calibrated on.
#[derive(Clone, Debug)]
pub struct Calibration {
    pub file: PathBuf,
    /// The file's bytes (they key the plan's models).
    pub bytes: Vec<u8>,
    pub muscles: Vec<CeinmsMuscle>,
    /// The model the calibration was run on.
    pub model_file: PathBuf,
    pub model: Model,
    /// Mean 1 − R² of the moments before and after, when the file records them.
    pub cost: Option<(f64, f64)>,
}

/// How one generic muscle took the calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CarriedMuscle {
    /// The generic model's muscle.
    pub muscle: String,
    /// The calibrated muscles that stand for it.
    pub from: Vec<String>,
    /// Factors applied to its F_max, l_opt and l_ts [-].
    pub strength_factor: f64,
    pub optimal_fiber_length_factor: f64,
    pub tendon_slack_length_factor: f64,
}

/// What carrying a calibration did (in `plan.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationSummary {
    pub file: String,
    /// The calibration's cost (mean 1 − R² of the moments) before and after, when recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost_before: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost_after: Option<f64>,
    pub muscles: Vec<CarriedMuscle>,
    /// Calibrated muscles no generic muscle stands for.
    pub not_carried: Vec<String>,
}

/// Reads a calibration: a `kneeplan ms calibrate` TOML (which names its model), or a CEINMS
/// calibrated subject XML, calibrated on `subject_model` (the subject file's `model`).
pub fn read_calibration(path: &Path, subject_model: Option<&Path>) -> Result<Calibration> {
    let io = |p: &Path, e: std::io::Error| PlannerError::Io {
        path: p.to_path_buf(),
        message: e.to_string(),
    };
    let bytes = std::fs::read(path).map_err(|e| io(path, e))?;
    let is_xml = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("xml"));
    let (muscles, model_file, cost) = if is_xml {
        let s = msfe::io::ceinms::read_ceinms_subject(path)?;
        let model = subject_model.ok_or_else(|| PlannerError::Field {
            origin: path.display().to_string(),
            field: "calibration".into(),
            message: "a CEINMS subject XML does not name its model: the subject file needs the `model` it was calibrated on".into(),
        })?;
        (s.muscles, model.to_path_buf(), None)
    } else {
        let text = String::from_utf8(bytes.clone()).map_err(|e| PlannerError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let s = read_calibrated_subject(path, &text)?;
        let cost = s
            .calibration
            .as_ref()
            .map(|r| (r.cost_before, r.cost_after));
        (s.muscles, s.model_file, cost)
    };
    let model = msfe::io::osim::read_osim(&model_file)?;
    Ok(Calibration {
        file: path.to_path_buf(),
        bytes,
        muscles,
        model_file,
        model,
        cost,
    })
}

/// Parses a `kneeplan ms calibrate` subject (TOML) read from `path`; a relative model path is
/// taken from the file's folder.
pub fn read_calibrated_subject(path: &Path, text: &str) -> Result<EmgSubject> {
    let mut s: EmgSubject = toml::from_str(text).map_err(|e| PlannerError::Parse {
        path: path.to_path_buf(),
        message: format!("not a kneeplan calibrated subject: {e}"),
    })?;
    if s.model_file.is_relative() {
        s.model_file = path.parent().unwrap_or(Path::new(".")).join(&s.model_file);
    }
    Ok(s)
}

/// Carries `c` onto `model` (see the module docs).
pub fn apply(model: &mut Model, c: &Calibration) -> Result<CalibrationSummary> {
    let names = MuscleNames::embedded()?;
    let bad = |muscle: &str, message: String| PlannerError::Field {
        origin: c.file.display().to_string(),
        field: format!("muscle '{muscle}'"),
        message,
    };
    // Per generic muscle: the calibrated muscles and their factors.
    let mut carried: BTreeMap<String, Vec<(String, [f64; 3])>> = BTreeMap::new();
    let mut not_carried = Vec::new();
    for m in &c.muscles {
        let generic = names.on_generic(&m.name, model);
        if generic.is_empty() {
            not_carried.push(m.name.clone());
            continue;
        }
        let r = c
            .model
            .muscle_index(&m.name)
            .map(|i| &c.model.muscles[i].params)
            .ok_or_else(|| {
                bad(
                    &m.name,
                    format!(
                        "not a muscle of the model it was calibrated on ({})",
                        c.model_file.display()
                    ),
                )
            })?;
        let factors = [
            m.strength_coefficient * m.max_isometric_force_n / r.max_isometric_force(),
            m.optimal_fiber_length_m / r.optimal_fiber_length(),
            m.tendon_slack_length_m / r.tendon_slack_length(),
        ];
        if let Some(f) = factors.iter().find(|f| !(f.is_finite() && **f > 0.0)) {
            return Err(bad(
                &m.name,
                format!("calibrated parameters give a factor of {f} on its model's (expected a positive number)"),
            ));
        }
        for g in generic {
            carried
                .entry(g)
                .or_default()
                .push((m.name.clone(), factors));
        }
    }
    if carried.is_empty() {
        return Err(PlannerError::Field {
            origin: c.file.display().to_string(),
            field: "muscles".into(),
            message: format!(
                "no calibrated muscle stands for a muscle of the generic model (it has {})",
                not_carried.join(", ")
            ),
        });
    }
    let mut muscles = Vec::new();
    for (g, list) in carried {
        let n = list.len() as f64;
        let mean = |k: usize| list.iter().map(|(_, f)| f[k]).sum::<f64>() / n;
        let (s, lo, lt) = (mean(0), mean(1), mean(2));
        let i = model
            .muscle_index(&g)
            .ok_or_else(|| PlannerError::Invalid(format!("generic muscle {g} vanished")))?;
        let p = &mut model.muscles[i].params;
        p.set_max_isometric_force(p.max_isometric_force() * s);
        p.set_optimal_fiber_length(p.optimal_fiber_length() * lo);
        p.set_tendon_slack_length(p.tendon_slack_length() * lt);
        muscles.push(CarriedMuscle {
            muscle: g,
            from: list.into_iter().map(|(m, _)| m).collect(),
            strength_factor: s,
            optimal_fiber_length_factor: lo,
            tendon_slack_length_factor: lt,
        });
    }
    Ok(CalibrationSummary {
        file: c.file.display().to_string(),
        cost_before: c.cost.map(|c| c.0),
        cost_after: c.cost.map(|c| c.1),
        muscles,
        not_carried,
    })
}

/// Seconds of each trial an automatic calibration fits (after the activation's pre-roll): a
/// kneeplan choice of a few gait cycles, as CEINMS calibrates on a few trials of a few cycles
/// (Pizzolato et al. 2015); 5 s is about four strides.
pub const TRIAL_WINDOW_S: f64 = 5.0;

/// The subject's trials a calibration fits: those with EMG and inverse dynamics.
fn calibration_trials(
    subject: &exercises::subject::Subject,
) -> Vec<(&exercises::subject::MeasuredTrial, &PathBuf, &PathBuf)> {
    subject
        .trials
        .iter()
        .filter_map(|t| Some((t, t.emg.as_ref()?, t.id.as_ref()?)))
        .collect()
}

/// The cache key of [`calibrate_on_trials`]: the model, the subject's size and side, the
/// settings, the code version and the bytes of every trial file it reads.
pub fn calibration_key(
    subject: &exercises::subject::Subject,
    model_text: &[u8],
    settings: &msfe::ms::emg_assisted::CalibrationSettings,
) -> Result<String> {
    let read = |p: &Path| {
        std::fs::read(p).map_err(|e| PlannerError::Io {
            path: p.to_path_buf(),
            message: e.to_string(),
        })
    };
    let mut parts: Vec<Vec<u8>> = vec![
        model_text.to_vec(),
        format!(
            "{} {} {:?} {:?} {TRIAL_WINDOW_S}",
            subject.height_m, subject.mass_kg, subject.side, settings
        )
        .into_bytes(),
        crate::evaluate::code_version().into_bytes(),
    ];
    for (t, e, i) in calibration_trials(subject) {
        parts.push(read(&t.ik)?);
        parts.push(read(e)?);
        parts.push(read(i)?);
    }
    let refs: Vec<&[u8]> = parts.iter().map(|p| p.as_slice()).collect();
    Ok(crate::evaluate::digest(&refs))
}

/// Calibrates `model` (kneeplan's generic model scaled to the subject) on the subject's
/// measured trials that have EMG and inverse dynamics, when the subject names no calibration
/// of its own: the hip flexion, knee and ankle of the subject's side, the muscles that span
/// them ([`msfe::ms::emg_subject`]), the EMG read through the templates' channel map
/// ([`exercises::emg_channels`]), and CEINMS's simulated-annealing calibration of strength and
/// tendon slack length (`msfe::ms::emg_assisted::calibrate`, its default settings) over the
/// first [`TRIAL_WINDOW_S`] of each trial. The result is kept in `cache` under the hash of the
/// model, the trials' files and the code version; `None` when no trial has EMG and inverse
/// dynamics. The trials' moments are their own inverse dynamics (on the subject's model).
pub fn calibrate_on_trials(
    subject: &exercises::subject::Subject,
    model: &Model,
    model_text: &[u8],
    cache: Option<&crate::cache::Cache>,
    settings: &msfe::ms::emg_assisted::CalibrationSettings,
) -> Result<Option<Calibration>> {
    use msfe::ms::emg_assisted::{self as emg, PREROLL_S};
    let trials = calibration_trials(subject);
    if trials.is_empty() {
        return Ok(None);
    }
    let key = calibration_key(subject, model_text, settings)?;
    let file = PathBuf::from(format!(
        "calibration of the generic model on {}'s trials ({})",
        subject.id,
        trials
            .iter()
            .map(|(t, _, _)| t.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    ));
    let finish = |text: String| -> Result<Calibration> {
        let s: EmgSubject = toml::from_str(&text).map_err(|e| PlannerError::Parse {
            path: file.clone(),
            message: e.to_string(),
        })?;
        Ok(Calibration {
            file: file.clone(),
            cost: s
                .calibration
                .as_ref()
                .map(|r| (r.cost_before, r.cost_after)),
            bytes: text.into_bytes(),
            muscles: s.muscles,
            model_file: s.model_file,
            model: model.clone(),
        })
    };
    if let Some(c) = cache {
        if let Some(text) = c.calibration(&key)? {
            return finish(text).map(Some);
        }
    }
    let side = match subject.side {
        atlas::dimensions::Side::Right => "_r",
        atlas::dimensions::Side::Left => "_l",
    };
    let dofs: Vec<String> = ["hip_flexion", "knee_angle", "ankle_angle"]
        .iter()
        .map(|d| format!("{d}{side}"))
        .collect();
    let map = exercises::emg_channels::channel_map()?;
    let mut channels: Vec<msfe::io::ceinms::MuscleGroup> = Vec::new();
    let mut tables = Vec::new();
    for (t, e, i) in &trials {
        let ik = msfe::io::sto::read_table(&t.ik)?;
        let id = msfe::io::sto::read_table(i)?;
        let emg_table = msfe::io::sto::read_table(e)?;
        for ch in exercises::emg_channels::channels_for(&emg_table, &map)? {
            if !channels.iter().any(|c| c.name == ch.name) {
                channels.push(ch);
            }
        }
        tables.push((t.name.clone(), ik, id, emg_table));
    }
    let base = msfe::ms::emg_subject::subject_from_model(&file, model, &dofs, channels)?;
    let prepared = tables
        .iter()
        .map(|(name, ik, id, e)| {
            let start = ik.time[0].max(id.time[0]).max(e.time[0]) + PREROLL_S;
            let end = ik.time[ik.nrows() - 1]
                .min(id.time[id.nrows() - 1])
                .min(e.time[e.nrows() - 1]);
            emg::prepare_tables(
                model,
                &base,
                name,
                ik,
                id,
                e,
                start,
                end.min(start + TRIAL_WINDOW_S),
                &dofs,
            )
            .map_err(|err| PlannerError::Field {
                origin: subject.id.clone(),
                field: format!("trial '{name}'"),
                message: format!("cannot be calibrated on: {err}"),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let calibrated = emg::calibrate(&base, &prepared, settings)?;
    let text =
        toml::to_string_pretty(&calibrated).map_err(|e| PlannerError::Invalid(e.to_string()))?;
    if let Some(c) = cache {
        c.put_calibration(&key, &text)?;
    }
    finish(text).map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;
    use msfe::io::ceinms::CeinmsMuscle;

    fn muscle(name: &str, s: f64, f: f64, lo: f64, lt: f64) -> CeinmsMuscle {
        CeinmsMuscle {
            name: name.into(),
            c1: -0.5,
            c2: -0.5,
            shape_factor: 0.1,
            optimal_fiber_length_m: lo,
            pennation_angle_deg: 0.0,
            tendon_slack_length_m: lt,
            max_isometric_force_n: f,
            strength_coefficient: s,
        }
    }

    /// A calibration "run" on the generic model itself, under Gait2392 names where they
    /// differ.
    fn calibration(muscles: Vec<CeinmsMuscle>) -> (Model, Calibration) {
        let mut reference = exercises::generic_model::generic_model().unwrap();
        // The reference model calls the medial gastrocnemius as Gait2392 does.
        let i = reference.muscle_index("gas_med_r").unwrap();
        reference.muscles[i].name = "med_gas_r".into();
        let generic = exercises::generic_model::generic_model().unwrap();
        (
            generic,
            Calibration {
                file: "calibrated.toml".into(),
                bytes: Vec::new(),
                muscles,
                model_file: "reference.osim".into(),
                model: reference,
                cost: Some((0.4, 0.1)),
            },
        )
    }

    #[test]
    fn factors_carry_by_name_and_by_the_correspondence() {
        let g = exercises::generic_model::generic_model().unwrap();
        let p = |m: &str| g.muscles[g.muscle_index(m).unwrap()].params.clone();
        let (sol, gas) = (p("soleus_r"), p("gas_med_r"));
        let (mut model, c) = calibration(vec![
            muscle(
                "soleus_r",
                0.5,
                sol.max_isometric_force(),
                1.1 * sol.optimal_fiber_length(),
                0.95 * sol.tendon_slack_length(),
            ),
            // Its own F_max doubled and a strength of 0.75: a factor of 1.5.
            muscle(
                "med_gas_r",
                0.75,
                2.0 * gas.max_isometric_force(),
                gas.optimal_fiber_length(),
                gas.tendon_slack_length(),
            ),
            muscle("pect_r", 1.0, 100.0, 0.1, 0.1),
        ]);
        let s = apply(&mut model, &c).unwrap();
        let q = |m: &str| model.muscles[model.muscle_index(m).unwrap()].params.clone();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
        assert!(close(
            q("soleus_r").max_isometric_force(),
            0.5 * sol.max_isometric_force()
        ));
        assert!(close(
            q("soleus_r").optimal_fiber_length(),
            1.1 * sol.optimal_fiber_length()
        ));
        assert!(close(
            q("soleus_r").tendon_slack_length(),
            0.95 * sol.tendon_slack_length()
        ));
        assert!(close(
            q("gas_med_r").max_isometric_force(),
            1.5 * gas.max_isometric_force()
        ));
        assert!(close(
            q("gas_med_l").max_isometric_force(),
            p("gas_med_l").max_isometric_force()
        ));
        assert_eq!(s.not_carried, vec!["pect_r"]);
        assert_eq!(s.muscles.len(), 2);
        assert_eq!(s.cost_after, Some(0.1));
    }

    #[test]
    fn peronei_take_the_mean_of_both() {
        let g = exercises::generic_model::generic_model().unwrap();
        let f = g.muscles[g.muscle_index("peronei_r").unwrap()]
            .params
            .clone();
        let mut reference = g.clone();
        let i = reference.muscle_index("peronei_r").unwrap();
        reference.muscles[i].name = "per_brev_r".into();
        let mut long = reference.muscles[i].clone();
        long.name = "per_long_r".into();
        reference.muscles.push(long);
        let (lo, lt, fm) = (
            f.optimal_fiber_length(),
            f.tendon_slack_length(),
            f.max_isometric_force(),
        );
        let c = Calibration {
            file: "c.toml".into(),
            bytes: Vec::new(),
            muscles: vec![
                muscle("per_brev_r", 0.5, fm, lo, lt),
                muscle("per_long_r", 1.5, fm, lo, lt),
            ],
            model_file: "r.osim".into(),
            model: reference,
            cost: None,
        };
        let mut model = g.clone();
        let s = apply(&mut model, &c).unwrap();
        assert_eq!(s.muscles[0].from, vec!["per_brev_r", "per_long_r"]);
        assert!((s.muscles[0].strength_factor - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_calibrations_are_refused_with_the_muscle() {
        let (mut model, c) = calibration(vec![muscle("tib_ant_r", 1.0, 0.0, 0.1, 0.1)]);
        let e = apply(&mut model, &c).unwrap_err().to_string();
        assert!(
            e.contains("calibrated.toml") && e.contains("tib_ant_r") && e.contains("factor of 0"),
            "{e}"
        );
        let (mut model, mut c) = calibration(vec![muscle("soleus_r", f64::NAN, 1.0, 0.1, 0.1)]);
        let e = apply(&mut model, &c).unwrap_err().to_string();
        assert!(e.contains("NaN"), "{e}");
        c.muscles = vec![muscle("pect_r", 1.0, 1.0, 0.1, 0.1)];
        let e = apply(&mut model, &c).unwrap_err().to_string();
        assert!(e.contains("no calibrated muscle stands for"), "{e}");
        let i = c.model.muscle_index("soleus_r").unwrap();
        c.model.muscles.remove(i);
        c.muscles = vec![muscle("soleus_r", 1.0, 1.0, 0.1, 0.1)];
        let e = apply(&mut model, &c).unwrap_err().to_string();
        assert!(
            e.contains("not a muscle of the model it was calibrated on"),
            "{e}"
        );
        let e = read_calibrated_subject(Path::new("x.toml"), "schema_version = 1").unwrap_err();
        assert!(
            e.to_string()
                .contains("x.toml: not a kneeplan calibrated subject"),
            "{e}"
        );
    }
}
