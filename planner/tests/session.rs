//! A lab session (OpenSim's Gait2354 subject01: static trial, walk1 markers and ground
//! reactions) to a subject file whose measured trial the plan imports.

use std::path::Path;

use kneeplan_testkit::refdata;
use planner::session::prepare;

fn session_file(dir: &Path, data: &Path, extra: &str) -> std::path::PathBuf {
    let d = data.join("opensim-models/Gait2354_Simbody");
    let loads = format!(
        "external_loads = \"{}\"",
        d.join("subject01_walk1_grf.xml").display()
    );
    session_file_with(dir, data, "", &loads, extra)
}

/// subject01's session with `session_extra` in `[session]`, `loads` naming walk1's ground
/// reactions and `extra` added to the trial.
fn session_file_with(
    dir: &Path,
    data: &Path,
    session_extra: &str,
    loads: &str,
    extra: &str,
) -> std::path::PathBuf {
    let d = data.join("opensim-models/Gait2354_Simbody");
    let text = format!(
        r#"schema_version = 1
id = "subject01"
side = "right"
mass_kg = 72.6
height_m = 1.80

[session]
scale_setup = "{d}/subject01_Setup_Scale.xml"
{session_extra}

[[session.trial]]
name = "walk1"
exercise = "level_walking"
markers = "{d}/subject01_walk1.trc"
ik_setup = "{d}/subject01_Setup_IK.xml"
{loads}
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

/// Force plates whose loads are subject01_walk1's measured ground reactions, one plate per
/// foot as the .mot gives them, in the model's (Y-up) ground.
fn walk1_plates(data: &Path) -> msfe::io::force_plates::GroundReactions {
    use msfe::io::force_plates::{
        ForcePlate, GrfSettings, GroundReactions, PlateLoads, PlateType, Stance,
    };
    use nalgebra::{Matrix3, Vector3};
    let path = data.join("opensim-models/Gait2354_Simbody/subject01_walk1_grf.mot");
    let t = msfe::io::sto::read_sto(&path).unwrap();
    let col = |n: &str| t.column(n).unwrap().to_vec();
    let v3 = |p: &str| -> Vec<Vector3<f64>> {
        let (x, y, z) = (
            col(&format!("{p}x")),
            col(&format!("{p}y")),
            col(&format!("{p}z")),
        );
        (0..t.nrows())
            .map(|k| Vector3::new(x[k], y[k], z[k]))
            .collect()
    };
    // Plate axes: x̂ forward, ẑ down into the plate (so up is +y), ŷ = ẑ × x̂.
    let axes = Matrix3::from_columns(&[Vector3::x(), Vector3::z(), -Vector3::y()]);
    let mut plates = Vec::new();
    let mut stances = Vec::new();
    for (k, prefix) in ["", "1_"].iter().enumerate() {
        let force = v3(&format!("{prefix}ground_force_v"));
        let cop = v3(&format!("{prefix}ground_force_p"));
        let loaded: Vec<bool> = force.iter().map(|f| f.y > 20.0).collect();
        // Each contiguous loaded run is a stance.
        let mut i = 0;
        while i < loaded.len() {
            if !loaded[i] {
                i += 1;
                continue;
            }
            let first = i;
            while i < loaded.len() && loaded[i] {
                i += 1;
            }
            let last = i - 1;
            let w: f64 = (first..=last).map(|j| force[j].y).sum();
            stances.push(Stance {
                plate: k,
                first,
                last,
                start_s: t.time[first],
                end_s: t.time[last],
                mean_cop_m: (first..=last)
                    .map(|j| cop[j] * force[j].y)
                    .sum::<Vector3<f64>>()
                    / w,
                peak_normal_n: (first..=last).map(|j| force[j].y).fold(0.0, f64::max),
            });
        }
        let c = Vector3::new(k as f64, 0.0, 0.0);
        let corner = |dx: f64, dz: f64| c + Vector3::new(dx, 0.0, dz);
        plates.push(PlateLoads {
            plate: ForcePlate {
                number: k + 1,
                plate_type: PlateType::Type2,
                corners_m: [
                    corner(0.3, 0.2),
                    corner(-0.3, 0.2),
                    corner(-0.3, -0.2),
                    corner(0.3, -0.2),
                ],
                centre_m: c,
                axes,
                origin_m: Vector3::new(0.0, 0.0, -0.04),
                channels: (6 * k..6 * k + 6).collect(),
                cal_matrix: None,
                moment_to_n_m: 1.0,
                moment_unit: "N.m".into(),
            },
            moment_n_m: vec![Vector3::zeros(); force.len()],
            free_moment_n_m: vec![Vector3::zeros(); force.len()],
            force_n: force,
            cop_m: cop,
            negated: false,
            loaded,
        });
    }
    GroundReactions {
        path,
        settings: GrfSettings::default(),
        rate_hz: 600.0,
        time: t.time.clone(),
        plates,
        stances,
        notes: Vec::new(),
    }
}

#[test]
fn force_plate_stances_go_to_the_feet_the_kinematics_put_there() {
    use msfe::io::force_plates::{assign_stances, OutputAxes};
    use msfe::ms::motion::{AccelerationMethod, Motion, MotionSettings};
    let Some(data) = refdata() else { return };
    let dir = tempfile::tempdir().unwrap();
    let file = session_file(dir.path(), &data, "");
    let work = dir.path().join("work");
    let s = prepare(&file, &work).unwrap();
    let model = msfe::io::osim::read_osim(&s.model).unwrap();
    let ik = msfe::io::sto::read_sto(&work.join("walk1_ik.mot")).unwrap();
    let motion = Motion::from_table(
        &model,
        &ik,
        MotionSettings {
            lowpass_hz: -1.0,
            window: None,
            acceleration: AccelerationMethod::SecondDerivative,
        },
    )
    .unwrap();
    let feet = planner::session::feet_from_kinematics(
        &model,
        &motion.time,
        &motion.q,
        &OutputAxes::default(),
    )
    .unwrap();
    assert_eq!(feet.len(), 2);
    let gr = walk1_plates(&data);
    let a = assign_stances(&gr, &feet).unwrap();
    print!("{a}");
    // Every stance the IK window sees goes to the foot OpenSim's ExternalLoads gives that
    // column to (ground_force_*: calcn_r, 1_ground_force_*: calcn_l); the CoP lies within a
    // foot's half width (5 cm) plus the shoe of that foot's heel–toe line.
    let (t0, t1) = (motion.time[0], *motion.time.last().unwrap());
    let mut seen = 0;
    for st in &a.stances {
        let s = &gr.stances[st.stance];
        if s.end_s < t0 || s.start_s > t1 {
            continue;
        }
        seen += 1;
        let foot = &a.feet[st.foot.expect("a stance the kinematics see has a foot")].0;
        assert_eq!(foot, if s.plate == 0 { "r" } else { "l" }, "{st:?}");
        let d = st.distances_m[st.foot.unwrap()].unwrap();
        assert!(d < 0.08, "{st:?}");
    }
    assert!(seen >= 2, "{seen}");
}

#[test]
fn a_trial_with_both_external_loads_and_force_plates_is_refused() {
    let Some(data) = refdata() else { return };
    let dir = tempfile::tempdir().unwrap();
    let file = session_file(
        dir.path(),
        &data,
        &format!(
            "force_plates = \"{}\"\n",
            data.join("ezc3d-samples/Qualisys.c3d").display()
        ),
    );
    let e = prepare(&file, &dir.path().join("work"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("'walk1'") && e.contains("force_plates"), "{e}");
    // Plate settings out of their bounds are named.
    let d = data.join("opensim-models/Gait2354_Simbody");
    let loads = format!(
        "external_loads = \"{}\"",
        d.join("subject01_walk1_grf.xml").display()
    );
    let file = session_file_with(
        dir.path(),
        &data,
        "plates = { threshold_n = -1.0 }",
        &loads,
        "",
    );
    let e = prepare(&file, &dir.path().join("work"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("session.plates") && e.contains("threshold_n"),
        "{e}"
    );
}

#[test]
fn force_plates_that_miss_the_trials_time_are_refused() {
    let Some(data) = refdata() else { return };
    let dir = tempfile::tempdir().unwrap();
    // subject01's markers (0.4–1.6 s) with another recording's plates (ezc3d's Qualisys
    // sample, 3.52–5.22 s, Z up).
    let plates = format!(
        "force_plates = \"{}\"",
        data.join("ezc3d-samples/Qualisys.c3d").display()
    );
    let file = session_file_with(
        dir.path(),
        &data,
        r#"plates = { output_axes = ["x", "z", "-y"] }"#,
        &plates,
        "",
    );
    let work = dir.path().join("work");
    let e = prepare(&file, &work).unwrap_err().to_string();
    assert!(
        e.contains("'walk1'") && e.contains("force_plates") && e.contains("Qualisys.c3d"),
        "{e}"
    );
    assert!(!work.join("walk1_grf.mot").exists() && !work.join("session.key").exists());
}

#[test]
fn raw_emg_becomes_normalised_envelopes_named_by_channel() {
    let Some(data) = refdata() else { return };
    let dir = tempfile::tempdir().unwrap();
    // Two raw channels at 1 kHz over walk1: broadband noise under a Gaussian burst at 0.8 s
    // (EMG1) and 1.2 s (EMG2), EMG2's twice EMG1's; a deterministic pseudo-random carrier.
    let mut text = String::from(
        "raw\nversion=1\nnRows=1301\nnColumns=4\ninDegrees=no\nendheader\ntime\tEMG1\tEMG2\tEMG3\n",
    );
    let mut seed: u64 = 12345;
    let mut noise = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 33) as f64 / (1u64 << 31) as f64) - 1.0
    };
    for k in 0..=1300 {
        let t = 0.35 + k as f64 / 1000.0;
        let burst = |c: f64| (-0.5 * ((t - c) / 0.05f64).powi(2)).exp();
        text.push_str(&format!(
            "{t}\t{}\t{}\t{}\n",
            burst(0.8) * noise(),
            2.0 * burst(1.2) * noise(),
            noise()
        ));
    }
    let raw = dir.path().join("walk1_raw_emg.sto");
    std::fs::write(&raw, text).unwrap();
    let extra = format!(
        "emg = \"{}\"\nemg_raw = true\nemg_channels = {{ EMG1 = \"med_gas_r\", EMG2 = \"soleus_r\" }}\n",
        raw.display()
    );
    let file = session_file(dir.path(), &data, &extra);
    let work = dir.path().join("work");
    let s = prepare(&file, &work).unwrap();
    let t = &s.trials[0];
    assert!(t.emg_processed && t.has_emg);
    assert_eq!(t.emg_channels, vec!["med_gas_r", "soleus_r"]);
    let env = msfe::io::sto::read_sto(&work.join("walk1_emg.sto")).unwrap();
    assert_eq!(
        env.labels,
        vec!["med_gas_r", "soleus_r"],
        "EMG3 is not mapped: dropped"
    );
    let peak = |c: &str| {
        let col = env.column(c).unwrap();
        let (i, v) = col.iter().enumerate().fold(
            (0, f64::MIN),
            |a, (i, v)| if *v > a.1 { (i, *v) } else { a },
        );
        (env.time[i], v)
    };
    let ((t1, v1), (t2, v2)) = (peak("med_gas_r"), peak("soleus_r"));
    // Each envelope peaks at its burst (the 6 Hz envelope spreads a 50 ms burst, not moves it:
    // zero-lag filters), and each is normalised to its own channel's peak.
    assert!(
        (t1 - 0.8).abs() < 0.03 && (t2 - 1.2).abs() < 0.03,
        "{t1} {t2}"
    );
    assert!(
        (v1 - 1.0).abs() < 1e-9 && (v2 - 1.0).abs() < 1e-9,
        "{v1} {v2}"
    );
    // The subject file names the processed envelopes.
    let subject =
        exercises::subject::Subject::load(&s.subject_file, &exercises::library::names()).unwrap();
    assert_eq!(
        subject.trials[0].emg.as_deref(),
        Some(work.join("walk1_emg.sto").as_path())
    );
    // A map naming a label the file lacks is refused, naming it.
    let bad = format!(
        "emg = \"{}\"\nemg_raw = true\nemg_channels = {{ EMG9 = \"soleus_r\" }}\n",
        raw.display()
    );
    let file = session_file(dir.path(), &data, &bad);
    let e = prepare(&file, &dir.path().join("work2"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("emg_channels") && e.contains("EMG9"), "{e}");
}
