//! kneeplan against OpenSim on the shipped reference data (`KNEEPLAN_REFDATA`).

use std::path::Path;

use kneeplan_tests::{compare, read, refdata};
use msfe::io::setup::read_analyze_setup;
use msfe::ms::static_optimization::{SoSettings, OPENSIM_CENTRAL_PATH_PER_CRITERION};
use msfe::ms::tools::{self, TrialFiles};

fn muscle_analysis_case(
    files: TrialFiles,
    coords: &[&str],
    reference: &Path,
    prefix: &str,
    tol_mm: f64,
) {
    let trial = files.load().unwrap();
    let coords: Vec<String> = coords.iter().map(|s| s.to_string()).collect();
    let res = tools::muscle_analysis(&trial, &[], &coords, 1).unwrap();
    let mut suffixes = vec!["Length".to_string()];
    suffixes.extend(coords.iter().map(|c| format!("MomentArm_{c}")));
    for s in suffixes {
        let ours = &res.iter().find(|(k, _)| *k == s).unwrap().1;
        let theirs = read(&reference.join(format!("{prefix}_MuscleAnalysis_{s}.sto")));
        let c = compare(ours, &theirs, |_| false);
        assert!(c.missing.is_empty(), "{s}: missing {:?}", c.missing);
        let (col, worst, t) = c.worst_max();
        println!(
            "{prefix} {s}: {} muscles, worst |difference| {:.2e} mm ({col} at {t:.3} s)",
            c.columns,
            worst * 1e3
        );
        for (col, _, mx, t) in &c.per_column {
            assert!(
                mx * 1e3 <= tol_mm,
                "{s} {col}: {:.3} mm at {t:.3} s (limit {tol_mm} mm)",
                mx * 1e3
            );
        }
    }
}

#[test]
fn ankle_spring_lengths_and_moment_arms_match_opensim() {
    let Some(d) = refdata() else { return };
    let g = d.join("opensim-generated/ankle_spring_muscle_analysis");
    let setup = read_analyze_setup(&g.join("muscleanalysis_spring_Setup.xml")).unwrap();
    let files = TrialFiles::from_analyze(&setup);
    // 0.5 mm at every frame: the bound (a tenth of a typical moment-arm error that
    // changes a joint moment by 1 %).
    muscle_analysis_case(
        files,
        &[
            "hip_flexion_r",
            "knee_angle_r",
            "hip_flexion_l",
            "knee_angle_l",
            "ankle_angle_r",
            "ankle_angle_l",
        ],
        &g,
        "walk_subject01_ankle_spring_MA",
        0.5,
    );
}

#[test]
fn gait2354_lengths_and_moment_arms_match_opensim() {
    let Some(d) = refdata() else { return };
    let m = d.join("opensim-models/Gait2354_Simbody");
    let files = TrialFiles {
        name: "gait2354_walk1_MA".into(),
        model: m.join("subject01_simbody.osim"),
        coordinates: m.join("OutputReference/subject01_walk1_ik.mot"),
        lowpass_hz: -1.0,
        precision: 10,
        ..Default::default()
    };
    muscle_analysis_case(
        files,
        &[
            "hip_flexion_r",
            "hip_adduction_r",
            "hip_rotation_r",
            "knee_angle_r",
            "ankle_angle_r",
        ],
        &d.join("opensim-generated/gait2354_subject01_walk1"),
        "gait2354_walk1_MA",
        0.5,
    );
}

#[test]
fn rajagopal_wrapped_paths_match_opensim() {
    let Some(d) = refdata() else { return };
    let r = d.join("opensim-generated/rajagopal2016_rom");
    let files = TrialFiles {
        name: "rajagopal2016_rom_MA".into(),
        model: d.join("opensim-models/Models/Rajagopal/Rajagopal2016.osim"),
        coordinates: r.join("rajagopal2016_rom_MA_StatesReporter_states.sto"),
        lowpass_hz: -1.0,
        precision: 10,
        ..Default::default()
    };
    // 0.5 mm at every frame, wrapped paths included (two cylinders on the gastrocnemii).
    muscle_analysis_case(
        files,
        &[
            "hip_flexion_r",
            "hip_adduction_r",
            "knee_angle_r",
            "ankle_angle_r",
        ],
        &r,
        "rajagopal2016_rom_MA",
        0.5,
    );
}

#[test]
fn ankle_spring_static_optimisation_matches_opensim() {
    let Some(d) = refdata() else { return };
    let c = d.join("opensim-core/so_ankle_spring");
    let setup = read_analyze_setup(&c.join("staticoptimization_spring_Setup.xml")).unwrap();
    let trial = TrialFiles::from_analyze(&setup).load().unwrap();
    // The setup's convergence criterion 1e-4, as `kneeplan ms so --setup` uses it.
    let settings = SoSettings {
        central_path_weight: Some(OPENSIM_CENTRAL_PATH_PER_CRITERION * 1e-4),
        ..Default::default()
    };
    let run = tools::static_optimization(&trial, &settings, 10).unwrap();
    assert!(run.failures().is_empty(), "{:?}", run.failures());
    // 84 recorded frames, as OpenSim's step_interval 10 gives.
    assert_eq!(run.activation.nrows(), 84);
    let a = compare(
        &run.activation,
        &read(&c.join("std_walk_subject01_ankle_spring_StaticOptimization_activation.sto")),
        |_| false,
    );
    let f = compare(
        &run.force,
        &read(&c.join("std_walk_subject01_ankle_spring_StaticOptimization_force.sto")),
        |_| false,
    );
    assert!(
        a.missing.is_empty() && f.missing.is_empty(),
        "{:?} {:?}",
        a.missing,
        f.missing
    );
    let (ac, ar) = a.worst_rms();
    let (fc, fr) = f.worst_rms();
    let (mc, mx, mt) = f.worst_max();
    println!("ankle spring SO: activation RMS {ar:.4} ({ac}), force RMS {fr:.2} N ({fc}), worst frame {mx:.2} N ({mc} at {mt:.3} s)");
    // 0.025: the tolerance of OpenSim's own test.
    assert!(ar <= 0.025, "activation RMS {ar} ({ac})");
    // 3 N: the tolerance of OpenSim's own test.
    assert!(fr <= 3.0, "force RMS {fr} N ({fc})");
    // The exact optimum differs from OpenSim's unconverged answer (its IPOPT stops at 1e-4 on
    // an objective dominated by the residuals) but meets the same joint moments with an
    // objective no larger.
    let exact = tools::static_optimization(&trial, &SoSettings::default(), 10).unwrap();
    let e = compare(&exact.force, &run.force, |_| false);
    println!(
        "exact optimum against OpenSim's stopping point: force RMS {:.2} N",
        e.worst_rms().1
    );
    let j =
        |f: &msfe::ms::static_optimization::SoFrame| f.controls.iter().map(|x| x * x).sum::<f64>();
    for (fx, fc) in exact.frames.iter().zip(&run.frames) {
        // 1e-9 relative: both are solved to 1e-8 or better.
        assert!(j(fx) <= j(fc) * (1.0 + 1e-9), "objective at {}", fx.time);
        assert!(
            fx.residual < 1e-5 && fc.residual < 1e-5,
            "{} {}",
            fx.residual,
            fc.residual
        );
    }
}

#[test]
fn gait2354_static_optimisation_matches_opensim() {
    let Some(d) = refdata() else { return };
    let m = d.join("opensim-models/Gait2354_Simbody");
    let g = d.join("opensim-generated/gait2354_subject01_walk1");
    let trial = TrialFiles {
        name: "gait2354_walk1_SO".into(),
        model: m.join("subject01_simbody.osim"),
        force_set_files: vec![m.join("gait2354_CMC_Actuators.xml")],
        coordinates: m.join("OutputReference/subject01_walk1_ik.mot"),
        external_loads: Some(m.join("subject01_walk1_grf.xml")),
        lowpass_hz: 6.0,
        precision: 10,
        ..Default::default()
    }
    .load()
    .unwrap();
    let run = tools::static_optimization(&trial, &SoSettings::default(), 1).unwrap();
    assert!(run.failures().is_empty());
    let a = compare(
        &run.activation,
        &read(&g.join("gait2354_walk1_SO_StaticOptimization_activation.sto")),
        |_| false,
    );
    let f = compare(
        &run.force,
        &read(&g.join("gait2354_walk1_SO_StaticOptimization_force.sto")),
        |_| false,
    );
    assert!(
        a.missing.is_empty() && f.missing.is_empty(),
        "{:?} {:?}",
        a.missing,
        f.missing
    );
    let (ac, ar) = a.worst_rms();
    let (fc, fr) = f.worst_rms();
    println!("Gait2354 SO: activation RMS {ar:.4} ({ac}), force RMS {fr:.2} N ({fc})");
    // The ankle-spring tolerances of OpenSim's test (0.025, 3 N).
    assert!(ar <= 0.025 && fr <= 3.0);
}

#[test]
fn gait2354_inverse_dynamics_matches_opensim() {
    let Some(d) = refdata() else { return };
    let m = d.join("opensim-models/Gait2354_Simbody");
    let setup = msfe::io::setup::read_inverse_dynamics_setup(
        &m.join("subject01_Setup_InverseDynamics.xml"),
    )
    .unwrap();
    let mut files = TrialFiles::from_inverse_dynamics(&setup);
    files.coordinates = m.join("OutputReference/subject01_walk1_ik.mot");
    let trial = files.load().unwrap();
    let ours = tools::inverse_dynamics(&trial).unwrap();
    let theirs = read(&m.join("OutputReference/ResultsInverseDynamics/inverse_dynamics.sto"));
    let c = compare(&ours, &theirs, |_| false);
    assert!(c.missing.is_empty(), "{:?}", c.missing);
    for (col, _, mx, t) in &c.per_column {
        let k = theirs.column_index(col).unwrap();
        let peak = theirs.columns[k].iter().fold(0.0f64, |a, b| a.max(b.abs()));
        // 2 % of the peak or 1 N·m: the bound.
        let lim = (0.02 * peak).max(1.0);
        assert!(*mx <= lim, "{col}: {mx} at {t} (limit {lim})");
    }
    let (col, mx, t) = c.worst_max();
    println!("Gait2354 ID: worst |difference| {mx:.2e} ({col} at {t:.3} s)");
}

/// OpenSim's `testArm26`: static optimisation of arm26 (and of its OpenSim 2.3 twin with
/// control bounds) against the standard of each muscle type, with the tolerances of that
/// test. The Millard standards were made by reading each `Thelen2003Muscle` as a
/// `Millard2012EquilibriumMuscle` (OpenSim's `renameType`); the test does the same to a copy.
fn arm26_case(bounds: bool, millard: bool) {
    let Some(d) = refdata() else { return };
    let src = d.join("opensim-core/so_arm26");
    let dir = tempfile::tempdir().unwrap();
    for f in std::fs::read_dir(&src).unwrap() {
        let p = f.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        let text = if millard && p.extension().is_some_and(|e| e == "osim") {
            text.replace("Thelen2003Muscle", "Millard2012EquilibriumMuscle")
        } else {
            text
        };
        std::fs::write(dir.path().join(p.file_name().unwrap()), text).unwrap();
    }
    let b = if bounds { "_bounds" } else { "" };
    let setup = read_analyze_setup(
        &dir.path()
            .join(format!("arm26{b}_Setup_StaticOptimization.xml")),
    )
    .unwrap();
    let trial = TrialFiles::from_analyze(&setup).load().unwrap();
    let settings = SoSettings {
        central_path_weight: Some(OPENSIM_CENTRAL_PATH_PER_CRITERION * 1e-4),
        ..Default::default()
    };
    let run = tools::static_optimization(&trial, &settings, 1).unwrap();
    assert!(run.failures().is_empty(), "{:?}", run.failures());
    let kind = if millard {
        "Millard2012EquilibriumMuscle"
    } else {
        "Thelen2003Muscle"
    };
    let std = |k: &str| read(&src.join(format!("std_{kind}_arm26{b}_StaticOptimization_{k}.sto")));
    let a = compare(&run.activation, &std("activation"), |_| false);
    let f = compare(&run.force, &std("force"), |_| false);
    assert!(a.missing.is_empty() && f.missing.is_empty());
    let (ac, ar) = a.worst_rms();
    let (fc, fr) = f.worst_rms();
    println!("arm26{b} {kind}: activation RMS {ar:.4} ({ac}), force RMS {fr:.2} N ({fc})");
    // The tolerances of OpenSim's testArm26 for each muscle type.
    let (ta, tf) = if millard { (0.04, 5.0) } else { (0.025, 4.0) };
    assert!(
        ar <= ta && fr <= tf,
        "activation {ar} ({ac}), force {fr} ({fc})"
    );
}

#[test]
fn arm26_thelen_matches_opensim() {
    arm26_case(false, false);
}

#[test]
fn arm26_bounds_thelen_matches_opensim() {
    arm26_case(true, false);
}

#[test]
fn arm26_millard_matches_opensim() {
    arm26_case(false, true);
}

#[test]
fn arm26_bounds_millard_matches_opensim() {
    arm26_case(true, true);
}

#[test]
fn reads_the_shipped_marker_files() {
    let Some(d) = refdata() else { return };
    let t = msfe::io::trc::read_trc(&d.join("opensim-models/Gait2354_Simbody/subject01_walk1.trc"))
        .unwrap();
    // The header says 151 frames of 41 markers at 60 Hz, in mm.
    assert_eq!((t.time.len(), t.markers.len()), (151, 41));
    assert!((t.data_rate_hz - 60.0).abs() < 1e-12 && t.file_units == "mm");
    // R.ASIS in the first frame: 617.24762 mm forward.
    let asis = t.marker_index("R.ASIS").unwrap();
    assert!((t.positions[0][asis].unwrap().x - 0.61724762).abs() < 1e-9);
    let j = msfe::io::trc::read_trc(
        &d.join("opensim-jam-clnsmith/models/lenhart2015/motion_data/overground_17.trc"),
    )
    .unwrap();
    assert_eq!((j.time.len(), j.markers.len()), (515, 40));
}

mod emg_assisted {
    use super::*;
    use msfe::io::ceinms::read_ceinms_subject;
    use msfe::ms::emg_assisted::{
        self as emg, AssistMode, CalibrationSettings, EmgSubject, HybridWeights,
    };

    fn knee(subject: &EmgSubject, d: &std::path::Path) -> emg::TrackingStats {
        let model = msfe::io::osim::read_osim(&subject.model_file).unwrap();
        let t = emg::prepare_trial(
            &model,
            subject,
            &d.join("ceinms-rt-lowerlimbmodel/data/walk45"),
            19.0,
            24.0,
            &[],
        )
        .unwrap();
        let run = emg::assist(subject, &t, AssistMode::Hybrid, HybridWeights::default()).unwrap();
        let k = t.dofs.iter().position(|x| x == "knee_angle_r").unwrap();
        emg::tracking(&run.moment[k], &t.id[k][t.preroll..])
    }

    /// Calibrate the shipped CEINMS subject on walk36 and run the EMG-assisted solver on
    /// walk45, which calibration never saw.
    #[test]
    fn calibrated_on_walk36_tracks_unseen_walk45() {
        let Some(d) = refdata() else { return };
        let c = d.join("ceinms-rt-lowerlimbmodel");
        let xml = read_ceinms_subject(&c.join("data/gait2392_simbody_marker_ankle_knee_hip_r.xml"))
            .unwrap();
        let base = EmgSubject::from_ceinms(&c.join("model/gait2392.osim"), &xml);
        let model = msfe::io::osim::read_osim(&base.model_file).unwrap();
        let dofs: Vec<String> = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let walk36 =
            emg::prepare_trial(&model, &base, &c.join("data/walk36"), 19.0, 24.0, &dofs).unwrap();
        let settings = CalibrationSettings {
            iterations: 20000,
            ..Default::default()
        };
        let calibrated = emg::calibrate(&base, &[walk36], &settings).unwrap();
        let rec = calibrated.calibration.clone().unwrap();
        println!(
            "calibration on walk36: cost {:.3} -> {:.3} ({} evaluations)",
            rec.cost_before, rec.cost_after, rec.evaluations
        );
        assert!(rec.cost_after < rec.cost_before);
        let after = knee(&calibrated, &d);
        let before = knee(&base, &d);
        println!("walk45 knee moment: calibrated R² {:.3}, RMSE {:.1} N·m of peak {:.1}; uncalibrated R² {:.3}, RMSE {:.1}", after.r2, after.rmse, after.peak, before.r2, before.rmse);
        // The bounds: R² ≥ 0.9 and RMSE ≤ 10 % of the peak inverse-dynamics moment.
        assert!(
            after.r2 >= 0.9 && after.rmse <= 0.1 * after.peak,
            "{after:?}"
        );
        assert!(
            after.rmse < before.rmse,
            "calibrated {after:?} vs uncalibrated {before:?}"
        );
        // The same subject with elastic tendons (static equilibrium per frame) meets the
        // bounds too.
        let mut elastic = calibrated.clone();
        elastic.tendon = msfe::ms::muscle::lloyd_besier_2003::TendonModel::Elastic;
        let e = knee(&elastic, &d);
        println!(
            "walk45 knee moment, elastic tendons: R² {:.3}, RMSE {:.1} N·m",
            e.r2, e.rmse
        );
        assert!(e.r2 >= 0.9 && e.rmse <= 0.1 * e.peak, "{e:?}");
    }

    /// A subject made from the model alone (its muscles, De Groote's curves, CEINMS-RT's
    /// electrode map) calibrates on walk36 and tracks walk45 as the shipped subject does.
    #[test]
    fn a_subject_made_from_the_model_calibrates_and_tracks_unseen_walk45() {
        let Some(d) = refdata() else { return };
        let c = d.join("ceinms-rt-lowerlimbmodel");
        let xml = read_ceinms_subject(&c.join("data/gait2392_simbody_marker_ankle_knee_hip_r.xml"))
            .unwrap();
        let model_file = c.join("model/gait2392.osim");
        let model = msfe::io::osim::read_osim(&model_file).unwrap();
        let dofs: Vec<String> = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let base = msfe::ms::emg_subject::subject_from_model(
            &model_file,
            &model,
            &dofs,
            xml.channels.clone(),
        )
        .unwrap();
        // Every muscle CEINMS-RT's subject puts on a degree of freedom spans it here too.
        for g in &xml.dofs {
            let ours = base.dofs.iter().find(|x| x.name == g.name).unwrap();
            for m in &g.muscles {
                assert!(
                    ours.muscles.contains(m),
                    "{}: {m} missing from {:?}",
                    g.name,
                    ours.muscles
                );
            }
        }
        let walk36 =
            emg::prepare_trial(&model, &base, &c.join("data/walk36"), 19.0, 24.0, &dofs).unwrap();
        let settings = CalibrationSettings {
            iterations: 5000,
            ..Default::default()
        };
        let calibrated = emg::calibrate(&base, &[walk36], &settings).unwrap();
        let rec = calibrated.calibration.clone().unwrap();
        let after = knee(&calibrated, &d);
        println!(
            "from the model: {} muscles; walk36 cost {:.3} -> {:.3}; walk45 knee R² {:.3}, RMSE {:.1} N·m of peak {:.1}",
            base.muscles.len(), rec.cost_before, rec.cost_after, after.r2, after.rmse, after.peak
        );
        assert!(rec.cost_after < rec.cost_before);
        // The bounds the shipped subject meets: R² ≥ 0.9, RMSE ≤ 10 % of the peak moment.
        assert!(
            after.r2 >= 0.9 && after.rmse <= 0.1 * after.peak,
            "{after:?}"
        );
    }
}
