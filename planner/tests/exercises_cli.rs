//! `kneeplan exercises …` end to end: JSON listings, import of a trial into a template that
//! the other verbs then use, and exit codes with messages that name the bad field.

use std::path::Path;

fn kneeplan(args: &[&str]) -> (i32, String, String) {
    kneeplan_testkit::cli::run(env!("CARGO_BIN_EXE_kneeplan"), args, &[])
}

const SUBJECT: &str =
    "schema_version = 1\nid = \"cli\"\nside = \"left\"\nmass_kg = 70.0\nheight_m = 1.75\n";

/// A periodic walking-like trial: 3 s of sagittal curves at 100 Hz.
fn write_kinematics(p: &Path) {
    let mut s = String::from("Coordinates\nversion=1\ninDegrees=yes\nendheader\ntime\tpelvis_tx\tpelvis_ty\thip_flexion_r\thip_flexion_l\tknee_angle_r\tknee_angle_l\tankle_angle_r\tankle_angle_l\n");
    let tau = std::f64::consts::TAU;
    for k in 0..=300 {
        let t = k as f64 * 0.01;
        let f = |x: f64| (tau * x / 1.0).cos();
        s.push_str(&format!(
            "{t}\t{}\t0.95\t{}\t{}\t{}\t{}\t{}\t{}\n",
            1.2 * t,
            20.0 * f(t),
            20.0 * f(t - 0.5),
            -30.0 + 25.0 * f(t),
            -30.0 + 25.0 * f(t - 0.5),
            5.0 * f(t),
            5.0 * f(t - 0.5)
        ));
    }
    std::fs::write(p, s).unwrap();
}

#[test]
fn list_show_import_instantiate() {
    let (rc, out, _) = kneeplan(&["exercises", "list", "--json"]);
    assert_eq!(rc, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 13);
    assert!(out.contains("\"level_walking\"") && out.contains("\"speed_m_s\""));

    let (rc, out, _) = kneeplan(&["exercises", "show", "double_leg_squat", "--json"]);
    assert_eq!(rc, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["dose"]["depth_deg"]["max"], 110.0);

    let dir = tempfile::tempdir().unwrap();
    let kin = dir.path().join("walk_ik.mot");
    write_kinematics(&kin);
    let tpl = dir.path().join("my_walk.toml");
    let (rc, out, err) = kneeplan(&[
        "exercises",
        "import",
        "--kinematics",
        kin.to_str().unwrap(),
        "--start",
        "0",
        "--end",
        "2",
        "--height",
        "1.75",
        "--name",
        "my_walk",
        "--out",
        tpl.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(rc, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["method"], "events");
    // Two periods of single harmonics, sampled at 100 Hz: the fit is exact to the
    // linear interpolation of the samples (1e-3 deg).
    assert!(v["fit_rms"]["knee_angle_r"].as_f64().unwrap() < 0.01);
    assert!(tpl.is_file());

    let subject = dir.path().join("subject.toml");
    std::fs::write(&subject, SUBJECT).unwrap();
    let trials = dir.path().join("trials");
    let (rc, out, err) = kneeplan(&[
        "exercises",
        "instantiate",
        "my_walk",
        "--dir",
        dir.path().to_str().unwrap(),
        "--subject",
        subject.to_str().unwrap(),
        "--out",
        trials.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(rc, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!((v["repetition_s"].as_f64().unwrap() - 2.0).abs() < 1e-9);
    assert!(trials.join("my_walk_ik.mot").is_file());
    // Written as the plan evaluates it: level walking made consistent on the generic model,
    // its pelvis residuals within Hicks et al.'s bounds (0.9 % and 0.85 % on main).
    let instantiate_walking = |extra: &[&str]| {
        let mut args = vec![
            "exercises",
            "instantiate",
            "level_walking",
            "--subject",
            subject.to_str().unwrap(),
            "--out",
            trials.to_str().unwrap(),
            "--json",
        ];
        args.extend_from_slice(extra);
        let (rc, out, err) = kneeplan(&args);
        assert_eq!(rc, 0, "{err}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        let grf = std::fs::read_to_string(trials.join("level_walking_grf.mot")).unwrap();
        (v, grf)
    };
    let (v, grf) = instantiate_walking(&[]);
    let c = &v["consistency"];
    let ratio = |k: &str, w: &str| c[k][w].as_f64().unwrap_or(f64::INFINITY);
    assert!(
        ratio("after", "force_ratio") <= 0.05 && ratio("after", "moment_ratio") <= 0.01,
        "{c}"
    );
    assert!(ratio("before", "moment_ratio") > 0.05, "{c}");
    assert!(grf.contains("Fluit"));
    // As authored: no consistency step, the template's own reactions.
    let (v, grf) = instantiate_walking(&["--as-authored"]);
    assert!(v["consistency"].is_null(), "{}", v["consistency"]);
    assert!(!grf.contains("Fluit"));

    // A dose out of range: exit code 2, the parameter named.
    let (rc, _, err) = kneeplan(&[
        "exercises",
        "instantiate",
        "double_leg_squat",
        "--subject",
        subject.to_str().unwrap(),
        "--dose",
        "depth_deg=150",
        "--out",
        trials.to_str().unwrap(),
    ]);
    assert_eq!(rc, 2);
    assert!(
        err.contains("'dose.depth_deg'") && err.contains("[30, 110]"),
        "{err}"
    );
    // A bad subject field: named with the file.
    std::fs::write(&subject, SUBJECT.replace("70.0", "-70.0")).unwrap();
    let (rc, _, err) = kneeplan(&[
        "exercises",
        "instantiate",
        "double_leg_squat",
        "--subject",
        subject.to_str().unwrap(),
        "--out",
        trials.to_str().unwrap(),
    ]);
    assert_eq!(rc, 2);
    assert!(
        err.contains("subject.toml") && err.contains("'mass_kg'"),
        "{err}"
    );
    // An unknown template.
    let (rc, _, err) = kneeplan(&["exercises", "show", "burpees"]);
    assert_eq!(rc, 2);
    assert!(
        err.contains("burpees") && err.contains("level_walking"),
        "{err}"
    );
}
