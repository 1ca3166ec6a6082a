//! A lab session (OpenSim's Gait2354 subject01: static trial, walk1 markers and ground
//! reactions) to a subject file whose measured trial the plan imports.

use std::path::Path;

use kneeplan_testkit::refdata;
use planner::session::prepare;

fn session_file(dir: &Path, data: &Path, extra: &str) -> std::path::PathBuf {
    let d = data.join("opensim-models/Gait2354_Simbody");
    let text = format!(
        r#"schema_version = 1
id = "subject01"
side = "right"
mass_kg = 72.6
height_m = 1.80

[session]
scale_setup = "{d}/subject01_Setup_Scale.xml"

[[session.trial]]
name = "walk1"
exercise = "level_walking"
markers = "{d}/subject01_walk1.trc"
ik_setup = "{d}/subject01_Setup_IK.xml"
external_loads = "{d}/subject01_walk1_grf.xml"
{extra}"#,
        d = d.display()
    );
    let p = dir.join("session.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn a_session_becomes_a_subject_with_its_measured_trial() {
    let Some(data) = refdata() else { return };
    let dir = tempfile::tempdir().unwrap();
    let file = session_file(dir.path(), &data, "");
    let work = dir.path().join("work");
    let s = prepare(&file, &work).unwrap();
    assert!(!s.reused);
    let t = &s.trials[0];
    println!(
        "walk1: {} frames, marker RMS {:.1} mm (worst {:.1}), residual force {:.3}, moment {:.3}",
        t.frames,
        t.marker_rms_mean_mm,
        t.marker_rms_max_mm,
        t.residual_force_ratio.unwrap(),
        t.residual_moment_ratio.unwrap()
    );
    // OpenSim's own IK of this trial reports 21 mm marker RMS (its marker errors file); the
    // same markers on the same scaled model cannot do much better or worse.
    assert!(t.frames == 73 && t.unconverged_frames == 0);
    assert!(
        (18.0..25.0).contains(&t.marker_rms_mean_mm),
        "{}",
        t.marker_rms_mean_mm
    );
    // Scaling as OpenSim's (the factors are checked against OpenSim in the tests crate).
    let femur = s
        .scale_factors
        .iter()
        .find(|(b, _)| b == "femur_r")
        .unwrap();
    assert!((femur.1[0] - 1.14724).abs() < 1e-9);
    assert!(t.residual_force_ratio.unwrap().is_finite());

    // The written subject file reads, and its trial imports as a template.
    let subject =
        exercises::subject::Subject::load(&s.subject_file, &exercises::library::names()).unwrap();
    assert_eq!(subject.trials.len(), 1);
    assert!(subject.trials[0].id.as_ref().unwrap().exists());
    let templates = planner::subject_models::measured_templates(&subject).unwrap();
    assert_eq!(templates.len(), 1);

    // Unchanged: reused. Changed: redone.
    assert!(prepare(&file, &work).unwrap().reused);
    let file = session_file(dir.path(), &data, "time_range = [0.5, 1.5]\n");
    let again = prepare(&file, &work).unwrap();
    assert!(!again.reused && again.trials[0].frames < 73);
}

#[test]
fn a_malformed_session_names_the_trial_and_what_is_missing() {
    let Some(data) = refdata() else { return };
    let dir = tempfile::tempdir().unwrap();
    let work = dir.path().join("work");
    // No [session] section.
    let p = dir.path().join("session.toml");
    std::fs::write(&p, "schema_version = 1\nid = \"s\"\n").unwrap();
    let e = prepare(&p, &work).unwrap_err().to_string();
    assert!(e.contains("[session]"), "{e}");
    // A trial whose marker file is not there.
    let file = session_file(dir.path(), &data, "");
    let text = std::fs::read_to_string(&file)
        .unwrap()
        .replace("subject01_walk1.trc", "missing.trc");
    std::fs::write(&file, text).unwrap();
    let e = prepare(&file, &work).unwrap_err().to_string();
    assert!(
        e.contains("'walk1'") && e.contains("markers") && e.contains("missing.trc"),
        "{e}"
    );
    // A backwards time range.
    let file = session_file(dir.path(), &data, "time_range = [1.5, 0.5]\n");
    let e = prepare(&file, &work).unwrap_err().to_string();
    assert!(e.contains("'walk1'") && e.contains("time_range"), "{e}");
    // An unknown key.
    let file = session_file(dir.path(), &data, "marker = \"x.trc\"\n");
    let e = prepare(&file, &work).unwrap_err().to_string();
    assert!(e.contains("marker"), "{e}");
}
