//! Validation against loads measured in vivo (`kneeplan validate invivo`): a subject's
//! activities through the joint-level stages of the planner (the dynamically consistent
//! trial, the muscle stage, the knee stage), their peak tibiofemoral force beside the peaks
//! that instrumented knee implants measured (`data/in_vivo.toml`, every value with its
//! paper), and every template's pelvis residuals against the bounds of Hicks et al. (2015)
//! at its default dose and at each intensity parameter's extremes.

use std::path::Path;

use exercises::template::{Dose, Template, REPETITIONS};
use serde::{Deserialize, Serialize};

use crate::evaluate::{joint_stages, EvaluationSettings, SubjectModels};
use crate::plan::{Diagnostics, JointLoads};
use crate::{PlannerError, Result};

/// The in vivo data file, embedded.
pub const IN_VIVO: &str = include_str!("../data/in_vivo.toml");

/// The name errors give the embedded file.
pub const IN_VIVO_PATH: &str = "planner/data/in_vivo.toml";

/// A paper of the data file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Source {
    pub key: String,
    pub reference: String,
    /// Where in the paper the values were read.
    pub read: String,
}

/// One measured value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Value {
    /// A [`Source`] key.
    pub source: String,
    /// Peak tibiofemoral force [body weights].
    pub bw: f64,
    /// Its standard deviation [body weights], when the paper gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sd: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// An activity's measurements.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Activity {
    /// The template it corresponds to.
    pub exercise: String,
    /// Its dose (left out: the template's default).
    #[serde(default)]
    pub dose: Dose,
    /// Dose parameters in multiples of the subject's body mass [kg per kg].
    #[serde(default)]
    pub dose_body_mass: Dose,
    pub value: Vec<Value>,
}

/// The data file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InVivoData {
    pub schema_version: u32,
    /// Relative widening of every range on both sides [-].
    pub tolerance: f64,
    pub source: Vec<Source>,
    pub activity: Vec<Activity>,
}

impl InVivoData {
    /// The embedded data.
    pub fn embedded() -> Result<InVivoData> {
        InVivoData::parse(IN_VIVO, Path::new(IN_VIVO_PATH))
    }

    /// Parses and checks a data file's text: known sources, positive values, a tolerance in
    /// [0, 1).
    pub fn parse(text: &str, path: &Path) -> Result<InVivoData> {
        let bad = |m: String| PlannerError::Invalid(format!("{}: {m}", path.display()));
        let d: InVivoData = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        if d.schema_version != 1 {
            return Err(bad(format!(
                "schema_version {} (this version reads 1)",
                d.schema_version
            )));
        }
        if !(0.0..1.0).contains(&d.tolerance) {
            return Err(bad(format!("tolerance {} is outside [0, 1)", d.tolerance)));
        }
        for a in &d.activity {
            if a.value.is_empty() {
                return Err(bad(format!("activity '{}' has no value", a.exercise)));
            }
            for v in &a.value {
                if !d.source.iter().any(|s| s.key == v.source) {
                    return Err(bad(format!(
                        "activity '{}': no [[source]] with key '{}'",
                        a.exercise, v.source
                    )));
                }
                if !(v.bw > 0.0 && v.bw < 20.0) || v.sd.is_some_and(|s| s.is_nan() || s < 0.0) {
                    return Err(bad(format!(
                        "activity '{}': value {} BW (sd {:?}) is not a positive force below 20 BW",
                        a.exercise, v.bw, v.sd
                    )));
                }
            }
        }
        Ok(d)
    }

    /// The range of an activity: its smallest value (less its SD) to its largest (plus its
    /// SD), widened by the tolerance; and its sources' keys.
    pub fn range(&self, a: &Activity) -> InVivoRange {
        let lo = a
            .value
            .iter()
            .map(|v| v.bw - v.sd.unwrap_or(0.0))
            .fold(f64::INFINITY, f64::min);
        let hi = a
            .value
            .iter()
            .map(|v| v.bw + v.sd.unwrap_or(0.0))
            .fold(f64::NEG_INFINITY, f64::max);
        let mut keys: Vec<&str> = a.value.iter().map(|v| v.source.as_str()).collect();
        keys.dedup();
        let source = keys
            .iter()
            .filter_map(|k| self.source.iter().find(|s| s.key == *k))
            .map(|s| s.reference.clone())
            .collect::<Vec<_>>()
            .join("; ");
        InVivoRange {
            low: lo * (1.0 - self.tolerance),
            high: hi * (1.0 + self.tolerance),
            source,
        }
    }
}

/// An activity's in vivo range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InVivoRange {
    /// [body weights]
    pub low: f64,
    pub high: f64,
    /// The papers, joined.
    pub source: String,
}

/// One activity beside its in vivo range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActivityResult {
    pub exercise: String,
    /// The dose evaluated, every parameter resolved.
    pub dose: Dose,
    /// Peak resultant tibiofemoral force [body weights] and the medial compartment's share
    /// there.
    pub peak_tf_force_bw: f64,
    pub medial_share: f64,
    pub peak_pf_force_bw: f64,
    /// The muscle stage's solver, and whether the trial had EMG.
    pub muscle_solver: String,
    pub has_emg: bool,
    /// Static optimisation's loads beside an EMG-assisted solver's.
    pub static_optimization: Option<JointLoads>,
    pub in_vivo: InVivoRange,
    /// The peak within the range.
    pub passed: bool,
}

/// A template's pelvis residuals at one dose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DoseResiduals {
    /// `default` or `<parameter>=min|max`.
    pub dose_label: String,
    pub force_ratio: f64,
    pub moment_ratio: f64,
    /// With the template's own reactions, before they were predicted.
    pub template_force_ratio: f64,
    pub template_moment_ratio: f64,
    pub passed: bool,
}

/// A template's pelvis residuals over its doses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TemplateResiduals {
    pub exercise: String,
    /// The largest over the doses, against the bounds (5 % and 1 %).
    pub max_force_ratio: f64,
    pub max_moment_ratio: f64,
    pub force_bound: f64,
    pub moment_bound: f64,
    pub passed: bool,
    pub doses: Vec<DoseResiduals>,
}

/// What `kneeplan validate invivo` reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InVivoReport {
    pub subject: String,
    pub activities: Vec<ActivityResult>,
    pub residuals: Vec<TemplateResiduals>,
    /// The reference data's measured subjects through the same chain (empty without it).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub measured: Vec<MeasuredResult>,
    /// The data file's papers.
    pub sources: Vec<Source>,
    pub tolerance: f64,
}

/// The doses a template's residuals are checked at: the default, and every intensity
/// parameter (not the volume) at its minimum and maximum.
pub fn residual_doses(t: &Template) -> Vec<(String, Dose)> {
    let mut out = vec![("default".to_string(), Dose::new())];
    for (k, p) in &t.dose {
        if k == REPETITIONS || k == "sets" {
            continue;
        }
        out.push((format!("{k}=min"), Dose::from([(k.clone(), p.min)])));
        out.push((format!("{k}=max"), Dose::from([(k.clone(), p.max)])));
    }
    out
}

/// The residuals of `template` on `models` at its [`residual_doses`].
pub fn template_residuals(
    models: &SubjectModels,
    template: &Template,
    settings: &EvaluationSettings,
) -> Result<TemplateResiduals> {
    use exercises::consistency::{consistent, HICKS_FORCE_FRACTION, HICKS_MOMENT_FRACTION};
    use exercises::instantiate::{instantiate_with, InstantiateSettings};
    let mut doses = Vec::new();
    for (label, d) in residual_doses(template) {
        let dose = template.resolve_dose(&d)?;
        let (hz, _) = settings.for_duration(template.duration_s(&dose, models.subject.height_m));
        let trial = instantiate_with(
            template,
            &models.subject,
            &dose,
            &InstantiateSettings {
                sample_hz: hz,
                ..InstantiateSettings::default()
            },
        )?;
        let c = consistent(&trial, &models.ms_model, &settings.grf)?
            .consistency
            .ok_or_else(|| PlannerError::Invalid("the consistent trial has no record".into()))?;
        doses.push(DoseResiduals {
            dose_label: label,
            force_ratio: c.after.force_ratio,
            moment_ratio: c.after.moment_ratio,
            template_force_ratio: c.before.force_ratio,
            template_moment_ratio: c.before.moment_ratio,
            passed: c.after.passed,
        });
    }
    let max = |f: fn(&DoseResiduals) -> f64| doses.iter().map(f).fold(0.0, f64::max);
    Ok(TemplateResiduals {
        exercise: template.name.clone(),
        max_force_ratio: max(|d| d.force_ratio),
        max_moment_ratio: max(|d| d.moment_ratio),
        force_bound: HICKS_FORCE_FRACTION,
        moment_bound: HICKS_MOMENT_FRACTION,
        passed: doses.iter().all(|d| d.passed),
        doses,
    })
}

/// One activity of `data` through the joint-level stages on `models`.
pub fn activity(
    models: &SubjectModels,
    templates: &[Template],
    data: &InVivoData,
    a: &Activity,
    settings: &EvaluationSettings,
) -> Result<ActivityResult> {
    let t = templates
        .iter()
        .find(|t| t.name == a.exercise)
        .ok_or_else(|| {
            PlannerError::Invalid(format!(
                "{IN_VIVO_PATH}: activity '{}' is not a template",
                a.exercise
            ))
        })?;
    let mut dose = a.dose.clone();
    for (k, v) in &a.dose_body_mass {
        dose.insert(k.clone(), v * models.subject.mass_kg);
    }
    let dose = t.resolve_dose(&dose)?;
    let mut diagnostics = Diagnostics::default();
    let j = joint_stages(models, t, &dose, settings, &mut diagnostics)?;
    let bw = j.knee.body_weight_n;
    let (peak, share) = j.knee.peak_tf();
    let range = data.range(a);
    let tf = peak / bw;
    Ok(ActivityResult {
        exercise: a.exercise.clone(),
        dose,
        peak_tf_force_bw: tf,
        medial_share: share,
        peak_pf_force_bw: j.knee.pf_force_n.iter().copied().fold(0.0, f64::max) / bw,
        muscle_solver: j.summary.solver.clone(),
        has_emg: j.summary.has_emg,
        static_optimization: j.static_optimization,
        passed: (range.low..=range.high).contains(&tf),
        in_vivo: range,
    })
}

/// The in vivo validation of `models` (see the module docs); `progress` is told each
/// finished item.
pub fn in_vivo(
    models: &SubjectModels,
    templates: &[Template],
    data: &InVivoData,
    settings: &EvaluationSettings,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<InVivoReport> {
    let mut activities = Vec::new();
    for a in &data.activity {
        activities.push(activity(models, templates, data, a, settings)?);
        progress(&a.exercise);
    }
    let mut residuals = Vec::new();
    for t in templates {
        residuals.push(template_residuals(models, t, settings)?);
        progress(&t.name);
    }
    Ok(InVivoReport {
        subject: models.subject.id.clone(),
        activities,
        residuals,
        measured: Vec::new(),
        sources: data.source.clone(),
        tolerance: data.tolerance,
    })
}

/// A measured subject's walking trial through the same chain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasuredResult {
    pub subject: String,
    /// The measured trial's template (`measured_<trial>`).
    pub exercise: String,
    pub description: String,
    /// Body mass (the model's) [kg] and stature (its thigh over de Leva's 0.2425 H) [m].
    pub mass_kg: f64,
    pub height_m: f64,
    pub peak_tf_force_bw: f64,
    pub medial_share: f64,
    pub muscle_solver: String,
    pub has_emg: bool,
    /// Mean 1 − R² of the calibration's moments, before and after (calibrated subjects).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration_cost: Option<(f64, f64)>,
    pub static_optimization: Option<JointLoads>,
    /// Level walking's in vivo range.
    pub in_vivo: InVivoRange,
    pub passed: bool,
}

/// Thigh length over stature in de Leva (1996)'s male sample (42.22 cm of 174.1 cm).
pub const DE_LEVA_THIGH_FRACTION: f64 = 0.4222 / 1.741;

/// A model's body mass [kg] and the stature its right thigh (hip to knee joint centre at the
/// default pose) gives with [`DE_LEVA_THIGH_FRACTION`] [m].
pub fn model_anthropometry(model: &msfe::ms::model::Model) -> Result<(f64, f64)> {
    let mass: f64 = model.bodies.iter().map(|b| b.mass).sum();
    let kin = msfe::ms::kinematics::Kinematics::new(model);
    let mut poses = Vec::new();
    kin.body_poses(model, &model.default_q(), &mut poses);
    let at = |names: &[&str]| {
        names
            .iter()
            .find_map(|n| model.body_id(n))
            .map(|b| poses[b.index()].p)
    };
    match (at(&["femur_r"]), at(&["tibia_r", "tibia_proximal_r"])) {
        (Some(h), Some(k)) => Ok((mass, (h - k).norm() / DE_LEVA_THIGH_FRACTION)),
        _ => Err(PlannerError::Invalid(format!(
            "model '{}': no femur_r and tibia_r (or tibia_proximal_r) to measure the thigh",
            model.name
        ))),
    }
}

/// The reference data's measured subjects through the joint-level stages: CEINMS-RT's subject
/// 06 (Gait2392), calibrated automatically on its 3.6 km/h treadmill trial (walk36) and
/// evaluated on its 4.5 km/h trial (walk45), which the calibration never saw. Files the chain
/// needs (an ExternalLoads for its ground reactions, the subject file) are written into
/// `work`. Empty without the reference data.
pub fn measured_subjects(
    root: &Path,
    work: &Path,
    data: &InVivoData,
    settings: &EvaluationSettings,
    cache: Option<&crate::cache::Cache>,
) -> Result<Vec<MeasuredResult>> {
    let mut out = Vec::new();
    if root.join("ceinms-rt-lowerlimbmodel").is_dir() {
        out.push(ceinms_subject(root, work, data, settings, cache)?);
    }
    Ok(out)
}

/// Level walking's in vivo range.
fn walking_range(data: &InVivoData) -> Result<InVivoRange> {
    let walking = data
        .activity
        .iter()
        .find(|a| a.exercise == "level_walking")
        .ok_or_else(|| {
            PlannerError::Invalid(format!("{IN_VIVO_PATH}: no level_walking activity"))
        })?;
    Ok(data.range(walking))
}

/// CEINMS-RT's subject 06 (see [`measured_subjects`]).
fn ceinms_subject(
    root: &Path,
    work: &Path,
    data: &InVivoData,
    settings: &EvaluationSettings,
    cache: Option<&crate::cache::Cache>,
) -> Result<MeasuredResult> {
    let c = root.join("ceinms-rt-lowerlimbmodel");
    // The subject file written in `work` names the data by absolute paths.
    let c = std::fs::canonicalize(&c).unwrap_or(c);
    let io = |p: &Path, e: std::io::Error| PlannerError::Io {
        path: p.to_path_buf(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(work).map_err(|e| io(work, e))?;
    let model_file = c.join("model/gait2392.osim");
    let model = msfe::io::osim::read_osim(&model_file)?;
    let (mass, height) = model_anthropometry(&model)?;
    let mut trials = String::new();
    for (name, calibrate) in [("walk36", true), ("walk45", false)] {
        let d = c.join("data").join(name);
        // The trials' XLD.mot: right foot `ground_force_*`, left `l_ground_force_*`.
        let loads = work.join(format!("{name}_ext_loads.xml"));
        let force = |side: &str, body: &str, p: &str| msfe::io::external_loads::ExternalForceSpec {
            name: side.into(),
            applied_to_body: body.into(),
            force_expressed_in_body: "ground".into(),
            point_expressed_in_body: "ground".into(),
            force_identifier: Some(format!("{p}ground_force_v")),
            point_identifier: Some(format!("{p}ground_force_p")),
            torque_identifier: Some(format!("{p}ground_torque_")),
        };
        msfe::io::external_loads::write_external_loads(
            &loads,
            name,
            &[
                force("right", "calcn_r", ""),
                force("left", "calcn_l", "l_"),
            ],
            &d.join("XLD.mot").display().to_string(),
        )?;
        trials.push_str(&format!(
            "\n[[trial]]\nname = {name:?}\nexercise = \"level_walking\"\nik = {:?}\nexternal_loads = {:?}\nemg = {:?}\n",
            d.join("ik.sto").display().to_string(),
            loads.display().to_string(),
            d.join("emgFilt.sto").display().to_string(),
        ));
        // Inverse dynamics only where the calibration is to fit.
        if calibrate {
            trials.push_str(&format!(
                "id = {:?}\n",
                d.join("id.sto").display().to_string()
            ));
        }
    }
    let file = work.join("ceinms_s06.toml");
    let text = format!(
        "# CEINMS-RT subject 06 (written by kneeplan validate invivo)\nschema_version = 1\nid = \"ceinms_s06\"\nside = \"right\"\nmass_kg = {mass}\nheight_m = {height}\nmodel = {:?}\n{trials}",
        model_file.display().to_string()
    );
    std::fs::write(&file, text).map_err(|e| io(&file, e))?;
    let subject = exercises::subject::Subject::load(&file, &exercises::library::names())?;
    let (entry, _) = crate::subject_models::subject_knee(
        &subject,
        &crate::subject_models::KneeSource::Parametric,
        cache,
    )?;
    let models = crate::subject_models::subject_models(&subject, entry, cache)?;
    let templates = crate::subject_models::measured_templates(&subject)?;
    let t = templates
        .iter()
        .find(|t| t.name == "measured_walk45")
        .ok_or_else(|| PlannerError::Invalid("walk45 did not import as a template".into()))?;
    let dose = t.resolve_dose(&Dose::new())?;
    let j = joint_stages(&models, t, &dose, settings, &mut Diagnostics::default())?;
    let (peak, share) = j.knee.peak_tf();
    let tf = peak / j.knee.body_weight_n;
    let range = walking_range(data)?;
    Ok(MeasuredResult {
        subject: subject.id.clone(),
        exercise: t.name.clone(),
        description:
            "CEINMS-RT subject 06, treadmill 4.5 km/h (walk45), calibrated on 3.6 km/h (walk36)"
                .into(),
        mass_kg: mass,
        height_m: height,
        peak_tf_force_bw: tf,
        medial_share: share,
        muscle_solver: j.summary.solver.clone(),
        has_emg: j.summary.has_emg,
        calibration_cost: models
            .calibration
            .as_ref()
            .and_then(|c| Some((c.cost_before?, c.cost_after?))),
        static_optimization: j.static_optimization,
        passed: (range.low..=range.high).contains(&tf),
        in_vivo: range,
    })
}

/// Counts of what passed: (activities, templates' residuals).
pub fn passed(r: &InVivoReport) -> (usize, usize) {
    (
        r.activities.iter().filter(|a| a.passed).count(),
        r.residuals.iter().filter(|t| t.passed).count(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generic_model_measures_as_de_levas_reference_subject() {
        // The generic model is de Leva's male reference subject: 73.0 kg, 1.741 m, a thigh of
        // 0.4222 m; mass to the model file's 4 decimals per body.
        let m = exercises::generic_model::scaled(1.741, 73.0).unwrap();
        let (mass, height) = model_anthropometry(&m).unwrap();
        assert!((mass - 73.0).abs() < 1e-2, "{mass}");
        assert!((height - 1.741).abs() < 1e-3, "{height}");
        // Scaled to another stature, the thigh follows.
        let m = exercises::generic_model::scaled(1.60, 60.0).unwrap();
        let (mass, height) = model_anthropometry(&m).unwrap();
        assert!(
            (mass - 60.0).abs() < 1e-2 && (height - 1.60).abs() < 2e-3,
            "{mass} {height}"
        );
    }

    #[test]
    fn the_embedded_data_parses_and_names_its_papers() {
        let d = InVivoData::embedded().unwrap();
        assert!(d.activity.len() >= 8);
        let walk = d
            .activity
            .iter()
            .find(|a| a.exercise == "level_walking")
            .unwrap();
        let r = d.range(walk);
        // 2.1 − 0.2 = 1.9 and 2.8 widened by 17 %.
        assert!((r.low - 1.9 * 0.83).abs() < 1e-12, "{r:?}");
        assert!((r.high - 2.8 * 1.17).abs() < 1e-12, "{r:?}");
        assert!(r.source.contains("Kutzner"), "{}", r.source);
        for a in &d.activity {
            assert!(
                exercises::library::names().contains(&a.exercise),
                "{}",
                a.exercise
            );
        }
    }

    #[test]
    fn bad_data_is_named() {
        let base = "schema_version = 1\ntolerance = 0.1\n[[source]]\nkey = \"a\"\nreference = \"r\"\nread = \"x\"\n";
        for (extra, want) in [
            (
                "[[activity]]\nexercise = \"level_walking\"\n[[activity.value]]\nsource = \"b\"\nbw = 2.0\n",
                "no [[source]] with key 'b'",
            ),
            (
                "[[activity]]\nexercise = \"level_walking\"\n[[activity.value]]\nsource = \"a\"\nbw = -2.0\n",
                "not a positive force",
            ),
            (
                "[[activity]]\nexercise = \"level_walking\"\nvalue = []\n",
                "has no value",
            ),
        ] {
            let e = InVivoData::parse(&format!("{base}{extra}"), Path::new("v.toml"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("v.toml") && e.contains(want), "{e}");
        }
        let e = InVivoData::parse(
            "schema_version = 1\ntolerance = 1.5\nsource = []\nactivity = []\n",
            Path::new("v.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("tolerance"), "{e}");
    }
}
