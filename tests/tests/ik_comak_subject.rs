//! Inverse kinematics of COMAK's healthy-knee walking subject (`opensim-jam-clnsmith`,
//! overground_17, 0–2.36 s, 473 frames at 200 Hz) against COMAK's own IK result,
//! `results/comak-inverse-kinematics/overground_17_ik.mot`.
//!
//! The problem is COMAK's: the Lenhart 2015 model it ran (read for its geometry, since it
//! carries contact and ligament forces), the marker set `lenhart2015_markers.xml` beside it
//! (the same 39 markers as the model's own set), the trial's markers, and the `IKTaskSet` of
//! `inputs/comak_inverse_kinematics_settings.xml` verbatim (its marker weights: 10 on the
//! pelvis, knees and ankles, 5 on the thigh, shank and foot clusters, 1 on the arms and
//! torso; its hip-joint-centre tasks weigh 0). No coordinate task.
//!
//! The knee: COMAK's settings couple the 11 secondary knee coordinates to knee_flex_r by
//! the splines of its passive sweep (`secondary_coordinate_constraint_functions.xml`), but
//! the motion it wrote does not obey them (checked by
//! [`comaks_motion_does_not_follow_its_couplings`]): the patellofemoral coordinates stay at
//! the model's defaults in every frame, where the coupling puts pf_flex_r at 0.08–1.2 rad,
//! and knee_rot_r differs by more than 10° between frames of about the same flexion, which no
//! function of flexion does. The tibiofemoral coordinates were fitted to the markers, free
//! within their ranges; the patella, which carries no marker, stayed where it started. So
//! here, as in the file: knee_add/rot/tx/ty/tz_r free within their clamped ranges, the six
//! pf_*_r coordinates locked at their defaults (no marker moves with them, so locking only
//! says so). With COMAK's couplings instead, the RMSE against the file is 1.6° (hip
//! flexion), 1.9° (knee flexion) and 3.7° (ankle flexion): the file cannot be matched by a
//! coupled knee. OpenSim 4.6 on the same uncoupled problem (the model without its JAM
//! forces) lands within 0.08° (hip flexion), 0.09° (knee flexion) and 0.38° (ankle flexion)
//! RMSE of the file.
//!
//! Solved at every second frame (100 Hz), to keep the test within a second (pro_sup_l/r,
//! seen only through one wrist marker, make a direction the cost hardly changes in; the
//! solver's relative cost tolerance stops the creep there). At all 473
//! frames the RMSEs are 0.076° (hip flexion), 0.124° (knee flexion) and 0.628° (ankle
//! flexion).

use std::path::{Path, PathBuf};

use kneeplan_tests::{compare, refdata};
use msfe::io::markers::read_markers;
use msfe::io::osim::{read_function_set, read_marker_set, read_osim_geometry};
use msfe::io::setup::{read_inverse_kinematics_setup, IkTaskSet};
use msfe::io::sto::Table;
use msfe::io::trc::MarkerTrajectories;
use msfe::ms::function::Function;
use msfe::ms::inverse_kinematics::IkSettings;
use msfe::ms::kinematics::Kinematics;
use msfe::ms::model::{JointKind, Model, MotionType};
use msfe::ms::tools::{inverse_kinematics, IkRun};

const WALKING: &str = "opensim-jam-clnsmith/examples/walking";
const MODEL: &str = "opensim-jam-clnsmith/models/lenhart2015";

fn comak_motion(d: &Path) -> Table {
    kneeplan_tests::read(
        &d.join(WALKING)
            .join("results/comak-inverse-kinematics/overground_17_ik.mot"),
    )
}

/// An `InverseKinematicsTool` setup in `dir` with COMAK's model, marker file, time range
/// and `IKTaskSet` (copied from its settings as written).
fn setup_from_comak(d: &Path, dir: &Path) -> PathBuf {
    let settings = d
        .join(WALKING)
        .join("inputs/comak_inverse_kinematics_settings.xml");
    let text = std::fs::read_to_string(&settings).unwrap();
    let (a, b) = (
        text.find("<IKTaskSet").expect("an IKTaskSet"),
        text.find("</IKTaskSet>").expect("an IKTaskSet") + "</IKTaskSet>".len(),
    );
    let xml = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n\
         <InverseKinematicsTool name=\"overground_17\">\n\
         <model_file>{}</model_file>\n<marker_file>{}</marker_file>\n\
         <time_range>0 2.36</time_range>\n{}\n</InverseKinematicsTool>\n</OpenSimDocument>\n",
        d.join(MODEL).join("lenhart2015.osim").display(),
        d.join(MODEL)
            .join("motion_data/overground_17.trc")
            .display(),
        &text[a..b]
    );
    let p = dir.join("overground_17_Setup_IK.xml");
    std::fs::write(&p, xml).unwrap();
    p
}

/// The Lenhart model with the marker set file applied (its markers replace the model's of
/// the same name, as ScaleTool's `marker_set_file` does), the knee as the module says.
fn lenhart(d: &Path, model_file: &Path) -> Model {
    let mut m = read_osim_geometry(model_file).unwrap();
    for k in read_marker_set(&d.join(MODEL).join("lenhart2015_markers.xml"), &m).unwrap() {
        match m.markers.iter_mut().find(|x| x.name == k.name) {
            Some(x) => *x = k,
            None => m.markers.push(k),
        }
    }
    assert_eq!(m.markers.len(), 39);
    for c in [
        "pf_flex_r",
        "pf_rot_r",
        "pf_tilt_r",
        "pf_tx_r",
        "pf_ty_r",
        "pf_tz_r",
    ] {
        let i = m.coord_id(c).unwrap().index();
        m.coordinates[i].locked = true;
    }
    m
}

/// Every second frame of `data` (100 Hz of the 200 Hz trial), from the first.
fn every_other(data: &MarkerTrajectories) -> MarkerTrajectories {
    fn even<T: Clone>(v: &[T]) -> Vec<T> {
        v.iter().step_by(2).cloned().collect()
    }
    MarkerTrajectories {
        frame: even(&data.frame),
        time: even(&data.time),
        positions: even(&data.positions),
        data_rate_hz: data.data_rate_hz / 2.0,
        ..data.clone()
    }
}

/// Whether OpenSim counts coordinate `c` as rotational, and so writes it in degrees in an
/// `inDegrees=yes` file (OpenSim `CustomJoint`: the type of the last transform axis that
/// takes the coordinate through a linear function of slope ±1; with no such axis the
/// coordinate is `Coupled`, written in radians). The Lenhart model's left knee, ankle,
/// subtalar and mtp coordinates drive their axes through splines: COMAK's file has them in
/// radians. kneeplan's reader types a coordinate by the first axis that takes it.
fn opensim_rotational(m: &Model, c: usize) -> bool {
    let JointKind::Custom {
        rotations,
        translations,
    } = &m.joints[m.coordinates[c].joint].kind
    else {
        return false;
    };
    let mut rotational = false;
    for (k, a) in rotations.iter().chain(translations).enumerate() {
        if a.coordinate.map(|id| id.index()) == Some(c)
            && matches!(a.function, Function::Linear { slope, .. } if slope.abs() == 1.0)
        {
            rotational = k < 3;
        }
    }
    rotational
}

/// Σ wᵢ‖pᵢ(q) − xᵢ‖² / Σ wᵢ over the markers seen [m²]: the cost both tools minimise.
fn cost(
    m: &Model,
    kin: &Kinematics,
    weights: &[(usize, usize, f64)],
    x: &[Option<nalgebra::Vector3<f64>>],
    q: &[f64],
) -> f64 {
    let mut poses = Vec::new();
    kin.body_poses(m, q, &mut poses);
    let (mut s, mut w) = (0.0, 0.0);
    for &(marker, column, weight) in weights {
        if let Some(x) = x[column] {
            let mk = &m.markers[marker];
            s += weight * (poses[mk.body.index()].point(&mk.location) - x).norm_squared();
            w += weight;
        }
    }
    s / w
}

/// Per frame, the cost at kneeplan's solution and at COMAK's (its .mot at the same time).
fn costs(
    m: &Model,
    run: &IkRun,
    tasks: &IkTaskSet,
    data: &MarkerTrajectories,
    theirs: &Table,
) -> Vec<(f64, f64)> {
    let kin = Kinematics::new(m);
    let weights: Vec<(usize, usize, f64)> = run
        .markers
        .iter()
        .map(|n| {
            let w = tasks
                .markers
                .iter()
                .find(|t| t.name == *n)
                .map_or(1.0, |t| t.weight);
            (m.marker_index(n).unwrap(), data.marker_index(n).unwrap(), w)
        })
        .collect();
    let degrees: Vec<bool> = (0..m.nq()).map(|c| opensim_rotational(m, c)).collect();
    let columns: Vec<usize> = m
        .coordinates
        .iter()
        .map(|c| theirs.column_index(&c.name).unwrap())
        .collect();
    run.time
        .iter()
        .zip(&run.frames)
        .map(|(t, f)| {
            let row = data.time.iter().position(|s| (s - t).abs() < 1e-9).unwrap();
            let at = theirs
                .time
                .iter()
                .position(|s| (s - t).abs() < 1e-9)
                .unwrap();
            let q: Vec<f64> = columns
                .iter()
                .zip(&degrees)
                .map(|(&j, &deg)| {
                    let v = theirs.columns[j][at];
                    if deg {
                        v.to_radians()
                    } else {
                        v
                    }
                })
                .collect();
            let x = &data.positions[row];
            (
                cost(m, &kin, &weights, x, &f.q),
                cost(m, &kin, &weights, x, &q),
            )
        })
        .collect()
}

#[test]
fn right_leg_angles_match_comaks_inverse_kinematics() {
    let Some(d) = refdata() else { return };
    let dir = tempfile::tempdir().unwrap();
    let setup = read_inverse_kinematics_setup(&setup_from_comak(&d, dir.path())).unwrap();
    let m = lenhart(&d, &setup.model_file);
    // Every second frame (see the module's doc).
    let data = every_other(&read_markers(&setup.marker_file).unwrap());
    let t = std::time::Instant::now();
    let run = inverse_kinematics(
        &m,
        &data,
        &setup.tasks,
        None,
        (setup.time_range[0], setup.time_range[1]),
        IkSettings::default(),
    )
    .unwrap();
    let elapsed = t.elapsed().as_secs_f64();
    let all = comak_motion(&d);
    let mut reference = all.clone();
    reference.time = all.time.iter().step_by(2).copied().collect();
    for (c, a) in reference.columns.iter_mut().zip(&all.columns) {
        *c = a.iter().step_by(2).copied().collect();
    }
    assert_eq!(run.frames.len(), 237);
    assert_eq!(run.markers.len(), 39);
    let rms: Vec<f64> = run.frames.iter().map(|f| f.rms_error()).collect();
    println!(
        "IK of {} frames in {elapsed:.1} s ({} at the iteration limit), marker RMS mean {:.2} mm, worst {:.2} mm",
        run.frames.len(),
        run.unconverged().len(),
        1e3 * rms.iter().sum::<f64>() / rms.len() as f64,
        1e3 * rms.iter().copied().fold(0.0, f64::max)
    );

    let right_leg = ["hip_", "knee_", "ankle_", "subt_"];
    let c = compare(&run.coordinates_table(&m), &reference, |l| {
        !(l.ends_with("_r") && right_leg.iter().any(|p| l.starts_with(p)))
    });
    for (name, rms, max, at) in &c.per_column {
        let (s, unit) = match m.coordinates[m.coord_id(name).unwrap().index()].motion_type {
            MotionType::Translational => (1e3, "mm"),
            _ => (1.0, "deg"),
        };
        println!(
            "{name:<14} RMSE {:6.3} {unit}, max {:6.3} {unit} at {at:.3} s",
            s * rms,
            s * max
        );
    }
    let rmse = |n: &str| c.per_column.iter().find(|x| x.0 == n).unwrap().1;
    // The same least squares on the same markers: what differs is where each solver stops
    // in directions the markers hardly fix. Thigh and shank carry four and five markers:
    // 0.5° of hip or knee flexion moves a marker 0.4 m from the joint by 3.5 mm, a third of
    // the 12.7 mm marker RMS both fits leave, and a different model, marker set, weighting
    // or knee constraint shows as more (a coupled knee: 1.6° and 1.9°).
    assert!(
        rmse("hip_flex_r") < 0.5,
        "hip_flex_r {}",
        rmse("hip_flex_r")
    );
    assert!(
        rmse("knee_flex_r") < 0.5,
        "knee_flex_r {}",
        rmse("knee_flex_r")
    );
    // The foot carries two markers (heel, fifth metatarsal), so its rotation about the line
    // through them is not observed and ankle flexion trades against subtalar rotation along
    // it (both differ most at the same frames): 1.5°, three times the thigh's and shank's.
    assert!(
        rmse("ankle_flex_r") < 1.5,
        "ankle_flex_r {}",
        rmse("ankle_flex_r")
    );

    // The coordinates COMAK's file holds in radians: those OpenSim 4.6 types Coupled.
    let coupled: Vec<&str> = (0..m.nq())
        .filter(|&c| {
            m.coordinates[c].motion_type != MotionType::Translational && !opensim_rotational(&m, c)
        })
        .map(|c| m.coordinates[c].name.as_str())
        .collect();
    assert_eq!(
        coupled,
        ["knee_flex_l", "ankle_flex_l", "subt_angle_l", "mtp_angle_l"]
    );
    // On COMAK's own cost, kneeplan's solution is at least as good as COMAK's at every frame
    // (a relative 1e-6 for round-off): the differences above are COMAK's solver stopping
    // short (its accuracy 1e-5), not a minimum kneeplan missed.
    let costs = costs(&m, &run, &setup.tasks, &data, &reference);
    let worse = costs.iter().filter(|(a, b)| *a > b * (1.0 + 1e-6)).count();
    let mean = |k: usize| {
        costs
            .iter()
            .map(|c| if k == 0 { c.0 } else { c.1 })
            .sum::<f64>()
            / costs.len() as f64
    };
    println!(
        "weighted mean squared marker error, mean over frames: kneeplan {:.4e} m², COMAK {:.4e} m² ({worse} frames where kneeplan's is higher)",
        mean(0),
        mean(1)
    );
    assert_eq!(worse, 0);
}

/// COMAK's motion is not the coupled knee its settings describe (see the module's doc).
#[test]
fn comaks_motion_does_not_follow_its_couplings() {
    let Some(d) = refdata() else { return };
    let mot = comak_motion(&d);
    let functions = read_function_set(
        &d.join(WALKING)
            .join("results/comak-inverse-kinematics/secondary_coordinate_constraint_functions.xml"),
    )
    .unwrap();
    let f = |n: &str| {
        &functions
            .iter()
            .find(|(name, _)| name.ends_with(n))
            .unwrap()
            .1
    };
    let col = |n: &str| mot.column(n).unwrap();
    let flex = col("knee_flex_r");
    // pf_flex_r is 0 in every frame; over the trial's flexion (−6.6° to 61°) the coupling
    // gives at least 0.081 rad (4.7°).
    assert!(col("pf_flex_r").iter().all(|v| *v == 0.0));
    assert!(flex
        .iter()
        .all(|q| f("pf_flex_r").value(q.to_radians()) > 0.08));
    // Two frames within 3° of flexion whose knee_rot_r differ by more than 10°.
    let rot = col("knee_rot_r");
    let spread = (0..flex.len())
        .flat_map(|i| (0..flex.len()).map(move |j| (i, j)))
        .filter(|&(i, j)| (flex[i] - flex[j]).abs() < 3.0)
        .map(|(i, j)| (rot[i] - rot[j]).abs())
        .fold(0.0, f64::max);
    assert!(spread > 10.0, "knee_rot_r spread {spread}°");
}
