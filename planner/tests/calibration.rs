//! A subject's EMG calibration drives the plan's muscle stage: CEINMS-RT's calibrated
//! Gait2392 subject (shared/data/ceinms-rt-lowerlimbmodel) carried onto the generic model.

use std::path::{Path, PathBuf};

use exercises::template::Dose;
use kneeplan_testkit::refdata;
use planner::evaluate::{joint_stages, EvaluationSettings};
use planner::plan::Diagnostics;
use planner::subject_models::{subject_knee, subject_models, subject_templates, KneeSource};

fn subject_file(dir: &Path, model: Option<&Path>, calibration: Option<&Path>) -> PathBuf {
    let mut text = String::from(
        "schema_version = 1\nid = \"ceinms\"\nside = \"right\"\nmass_kg = 73.0\nheight_m = 1.75\n",
    );
    if let Some(m) = model {
        text.push_str(&format!("model = {:?}\n", m.display().to_string()));
    }
    if let Some(c) = calibration {
        text.push_str(&format!("calibration = {:?}\n", c.display().to_string()));
    }
    let p = dir.join("subject.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn load(p: &Path) -> exercises::subject::Subject {
    exercises::subject::Subject::load(p, &exercises::library::names()).unwrap()
}

fn models(s: &exercises::subject::Subject) -> planner::evaluate::SubjectModels {
    let (entry, _) = subject_knee(s, &KneeSource::Parametric, None).unwrap();
    subject_models(s, entry, None).unwrap()
}

fn peak_walking_tf_bw(m: &planner::evaluate::SubjectModels) -> f64 {
    let t = subject_templates(&m.subject, &["level_walking".to_string()]).unwrap();
    let dose = t[0].resolve_dose(&Dose::new()).unwrap();
    let j = joint_stages(
        m,
        &t[0],
        &dose,
        &EvaluationSettings::default(),
        &mut Diagnostics::default(),
    )
    .unwrap();
    println!(
        "{} muscle frames failed of {}, {} knee frames of {}; max reserve residual {:.2}",
        j.muscles.failed_times.len(),
        j.muscles.frames,
        j.knee.failed_times.len(),
        j.knee.time.len(),
        j.muscles.max_residual
    );
    // Every muscle frame solves; the knee stage may stop above its tolerances at a few frames
    // (4 of 55 for the generic muscles), which the peak leaves out.
    assert!(j.muscles.failed_times.is_empty());
    assert!(j.knee.failed_times.len() * 10 <= j.knee.time.len());
    j.knee.peak_tf().0 / j.knee.body_weight_n
}

#[test]
fn a_ceinms_calibration_scales_the_generic_muscles_and_changes_the_loads() {
    let Some(data) = refdata() else { return };
    let c = data.join("ceinms-rt-lowerlimbmodel");
    let (model, xml) = (
        c.join("model/gait2392.osim"),
        c.join("data/subjectCalibrated.xml"),
    );
    let dir = tempfile::tempdir().unwrap();
    let plain = models(&load(&subject_file(dir.path(), Some(&model), None)));
    let calibrated = models(&load(&subject_file(dir.path(), Some(&model), Some(&xml))));
    let summary = calibrated.calibration.as_ref().unwrap();
    assert_ne!(plain.key, calibrated.key, "the calibration keys the models");
    // subjectCalibrated.xml's medial gastrocnemius: strength 0.50000659, F_max 1558 N as in
    // gait2392.osim, l_opt 0.0588682 of 0.06 m, l_ts 0.3714730 of 0.39 m.
    let gas = summary
        .muscles
        .iter()
        .find(|m| m.muscle == "gas_med_r")
        .unwrap();
    assert_eq!(gas.from, vec!["med_gas_r"]);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
    assert!(close(gas.strength_factor, 0.50000658823958));
    assert!(close(
        gas.optimal_fiber_length_factor,
        0.0588682449818936 / 0.06
    ));
    assert!(close(
        gas.tendon_slack_length_factor,
        0.371472993009162 / 0.39
    ));
    let f = |m: &planner::evaluate::SubjectModels, n: &str| {
        m.ms_model.muscles[m.ms_model.muscle_index(n).unwrap()]
            .params
            .max_isometric_force()
    };
    assert!(close(
        f(&calibrated, "gas_med_r"),
        gas.strength_factor * f(&plain, "gas_med_r")
    ));
    // Both legs were calibrated: each side's muscle takes its own side's factors.
    let left = summary
        .muscles
        .iter()
        .find(|m| m.muscle == "gas_med_l")
        .unwrap();
    assert_eq!(left.from, vec!["med_gas_l"]);
    // Gait2392's muscles without a generic counterpart are listed, not dropped silently.
    assert!(summary.not_carried.iter().any(|m| m == "pect_r"));
    assert!(summary.muscles.len() >= 30, "{}", summary.muscles.len());

    let (a, b) = (peak_walking_tf_bw(&plain), peak_walking_tf_bw(&calibrated));
    println!("walking peak TF: generic {a:.2} BW, with the CEINMS calibration {b:.2} BW");
    // The calibrated subject has the triceps surae at half Gait2392's strength and changes
    // 30-odd muscles: a load that does not move by 1 % would mean the stage did not use the
    // calibrated model.
    assert!((a - b).abs() > 0.01 * a, "{a} vs {b}");
}

#[test]
fn a_kneeplan_calibration_names_its_model() {
    let Some(data) = refdata() else { return };
    let c = data.join("ceinms-rt-lowerlimbmodel");
    let model = c.join("model/gait2392.osim");
    let xml = msfe::io::ceinms::read_ceinms_subject(&c.join("data/subjectCalibrated.xml")).unwrap();
    let s = msfe::ms::emg_assisted::EmgSubject::from_ceinms(&model, &xml);
    let dir = tempfile::tempdir().unwrap();
    let toml_file = dir.path().join("calibrated.toml");
    std::fs::write(&toml_file, toml::to_string_pretty(&s).unwrap()).unwrap();
    // No `model` in the subject file: the TOML names the model it was calibrated on.
    let m = models(&load(&subject_file(dir.path(), None, Some(&toml_file))));
    let summary = m.calibration.unwrap();
    assert_eq!(summary.file, toml_file.display().to_string());
    assert!(summary.muscles.iter().any(|m| m.muscle == "bifem_long_r"));
}

#[test]
fn a_ceinms_xml_without_the_subjects_model_is_refused() {
    let Some(data) = refdata() else { return };
    let xml = data.join("ceinms-rt-lowerlimbmodel/data/subjectCalibrated.xml");
    let dir = tempfile::tempdir().unwrap();
    let s = load(&subject_file(dir.path(), None, Some(&xml)));
    let (entry, _) = subject_knee(&s, &KneeSource::Parametric, None).unwrap();
    let e = subject_models(&s, entry, None).err().unwrap().to_string();
    assert!(
        e.contains("subjectCalibrated.xml") && e.contains("needs the `model`"),
        "{e}"
    );
}

#[test]
fn a_subject_with_emg_trials_is_calibrated_on_them_once() {
    let Some(data) = refdata() else { return };
    let c = data.join("ceinms-rt-lowerlimbmodel");
    let w = c.join("data/walk36");
    let dir = tempfile::tempdir().unwrap();
    // CEINMS-RT's subject 06 walking: coordinates, inverse dynamics and EMG envelopes, and
    // no calibration file.
    let text = format!(
        "schema_version = 1\nid = \"s06\"\nside = \"right\"\nmass_kg = 73.0\nheight_m = 1.75\nmodel = {:?}\n\n[[trial]]\nname = \"walk36\"\nik = {:?}\nid = {:?}\nemg = {:?}\n",
        c.join("model/gait2392.osim").display().to_string(),
        w.join("ik.sto").display().to_string(),
        w.join("id.sto").display().to_string(),
        w.join("emgFilt.sto").display().to_string(),
    );
    let p = dir.path().join("subject.toml");
    std::fs::write(&p, text).unwrap();
    let subject = load(&p);
    let cache = planner::cache::Cache::open(&dir.path().join("cache.sqlite")).unwrap();
    let model = exercises::generic_model::scaled(subject.height_m, subject.mass_kg).unwrap();
    let text = planner::subject_models::generic_model_text(&subject);
    // A short annealing (the plan's default runs 30000 evaluations): the cost must still fall.
    let short = msfe::ms::emg_assisted::CalibrationSettings {
        iterations: 2000,
        ..Default::default()
    };
    let calibrate = || {
        planner::calibration::calibrate_on_trials(
            &subject,
            &model,
            text.as_bytes(),
            Some(&cache),
            &short,
        )
        .unwrap()
        .expect("calibrated on the EMG trial")
    };
    let c = calibrate();
    let (before, after) = c.cost.unwrap();
    println!("{}: cost {before:.3} -> {after:.3}", c.file.display());
    assert!(after < before);
    let mut carried = model.clone();
    let summary = planner::calibration::apply(&mut carried, &c).unwrap();
    // The generic model's own muscles, each within the calibration's strength bounds.
    let gas = summary
        .muscles
        .iter()
        .find(|x| x.muscle == "gas_med_r")
        .unwrap();
    assert_eq!(gas.from, vec!["gas_med_r"]);
    // The calibration keeps l_opt + l_ts (CEINMS's rule), so l_opt takes what l_ts gives.
    for x in &summary.muscles {
        assert!(
            (0.5 - 1e-9..=2.5 + 1e-9).contains(&x.strength_factor),
            "{x:?}"
        );
        assert!(
            (0.85 - 1e-9..=1.15 + 1e-9).contains(&x.tendon_slack_length_factor),
            "{x:?}"
        );
        let i = carried.muscle_index(&x.muscle).unwrap();
        let p = &carried.muscles[i].params;
        let (lo, lt) = (p.optimal_fiber_length(), p.tendon_slack_length());
        let before = lo / x.optimal_fiber_length_factor + lt / x.tendon_slack_length_factor;
        assert!((lo + lt - before).abs() < 1e-9, "{x:?}");
    }
    // Kept in the cache: once.
    assert_eq!(calibrate().bytes, c.bytes);
    let rows: i64 = cache
        .connection()
        .query_row("SELECT COUNT(*) FROM calibrations", [], |r| r.get(0))
        .unwrap();
    assert_eq!(rows, 1);
    // The plan's models take the calibration stored under their key (here the short one, put
    // where the default settings' would go) and carry it.
    let key = planner::calibration::calibration_key(
        &subject,
        text.as_bytes(),
        &msfe::ms::emg_assisted::CalibrationSettings::default(),
    )
    .unwrap();
    cache
        .put_calibration(&key, std::str::from_utf8(&c.bytes).unwrap())
        .unwrap();
    let (entry, _) = subject_knee(&subject, &KneeSource::Parametric, Some(&cache)).unwrap();
    let m = subject_models(&subject, entry, Some(&cache)).unwrap();
    assert_eq!(m.calibration.as_ref(), Some(&summary));
    let f = |n: &str| {
        carried.muscles[carried.muscle_index(n).unwrap()]
            .params
            .max_isometric_force()
    };
    assert!(
        (m.ms_model.muscles[m.ms_model.muscle_index("gas_med_r").unwrap()]
            .params
            .max_isometric_force()
            - f("gas_med_r"))
        .abs()
            < 1e-9
    );
}
