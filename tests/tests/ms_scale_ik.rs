//! `ms scale` and `ms ik` against OpenSim 4.6 on OpenSim's own Gait2354 subject01 setups
//! (`opensim-generated/gait2354_subject01_scale_ik`, made by its `gen_scale_ik.py`).

use std::collections::HashMap;
use std::path::Path;

use kneeplan_tests::{compare, read, refdata};
use msfe::io::osim::{parse_osim, read_osim};
use msfe::io::setup::{read_inverse_kinematics_setup, read_scale_setup};
use msfe::io::sto::read_sto;
use msfe::io::trc::read_trc;
use msfe::ms::inverse_kinematics::IkSettings;
use msfe::ms::kinematics::Kinematics;
use msfe::ms::model::Model;
use msfe::ms::scale_tool;
use msfe::ms::tools;

/// (segment, factors) of an OpenSim `ScaleSet` file.
fn scale_set(p: &Path) -> Vec<(String, [f64; 3])> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut out = Vec::new();
    for block in text.split("<Scale>").skip(1) {
        let field = |tag: &str| {
            let a = block.find(&format!("<{tag}>")).unwrap() + tag.len() + 2;
            let b = block.find(&format!("</{tag}>")).unwrap();
            block[a..b].trim().to_string()
        };
        let v: Vec<f64> = field("scales")
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        out.push((field("segment"), [v[0], v[1], v[2]]));
    }
    out
}

#[test]
fn scaling_matches_opensim() {
    let Some(d) = refdata() else { return };
    let case = d.join("opensim-models/Gait2354_Simbody");
    let gen = d.join("opensim-generated/gait2354_subject01_scale_ik");
    let outcome =
        scale_tool::scale(&read_scale_setup(&case.join("subject01_Setup_Scale.xml")).unwrap())
            .unwrap();
    let ours: HashMap<&str, [f64; 3]> = outcome
        .factors
        .iter()
        .map(|(b, f)| (b.as_str(), [f.x, f.y, f.z]))
        .collect();
    let reference = scale_set(&gen.join("subject01_scaleSet_applied.xml"));
    assert!(reference.len() > 13);
    let mut worst: f64 = 0.0;
    for (seg, f) in &reference {
        let o = ours
            .get(seg.as_str())
            .unwrap_or_else(|| panic!("no scale for {seg}"));
        for k in 0..3 {
            worst = worst.max((o[k] - f[k]).abs() / f[k]);
        }
    }
    println!(
        "scale factors: {} segments, worst relative difference {worst:.2e}",
        reference.len()
    );
    // OpenSim writes 6 significant digits: rounding alone leaves up to 5e-6.
    assert!(worst < 1e-5, "worst {worst}");

    // The scaled model, body by body and muscle by muscle.
    let theirs = read_osim(&gen.join("subject01_scaledOnly.osim")).unwrap();
    let mine = &outcome.scaled.model;
    assert_eq!(mine.name, "subject01");
    for b in &theirs.bodies[1..] {
        let m = &mine.bodies[mine.body_id(&b.name).unwrap().index()];
        // Both compute the same products of the same doubles: round-off only.
        assert!((m.mass - b.mass).abs() <= 1e-9 * b.mass, "{} mass", b.name);
        assert!(
            (m.mass_center - b.mass_center).norm() < 1e-12,
            "{} com",
            b.name
        );
        assert!((m.inertia - b.inertia).norm() < 1e-9, "{} inertia", b.name);
    }
    let total: f64 = mine.bodies.iter().map(|b| b.mass).sum();
    assert!((total - 72.6).abs() < 1e-9, "total mass {total}");
    for m in &theirs.muscles {
        let k = mine.muscle_index(&m.name).unwrap();
        let (a, b) = (&mine.muscles[k].params, &m.params);
        // Path-length ratios from two implementations of the same wrapped paths: 1e-9 m.
        assert!(
            (a.optimal_fiber_length() - b.optimal_fiber_length()).abs() < 1e-9
                && (a.tendon_slack_length() - b.tendon_slack_length()).abs() < 1e-9,
            "{}",
            m.name
        );
    }
    // Joints and markers: the same poses at a flexed configuration.
    let q = |m: &Model| {
        let mut q = m.default_q();
        q[m.coord_id("knee_angle_r").unwrap().index()] = -1.0;
        q[m.coord_id("hip_flexion_r").unwrap().index()] = 0.6;
        q
    };
    let (mut pm, mut pt) = (Vec::new(), Vec::new());
    Kinematics::new(mine).body_poses(mine, &q(mine), &mut pm);
    Kinematics::new(&theirs).body_poses(&theirs, &q(&theirs), &mut pt);
    for mk in &theirs.markers {
        let k = &mine.markers[mine.marker_index(&mk.name).unwrap()];
        let (a, b) = (
            pm[k.body.index()].point(&k.location),
            pt[mk.body.index()].point(&mk.location),
        );
        assert!((a - b).norm() < 1e-9, "{}: {a} vs {b}", mk.name);
    }

    // Marker placement: OpenSim's assembler stops at its accuracy where the pose barely
    // changes the cost (the lumbar joint under four light torso markers); kneeplan goes to the
    // minimum. So: lower-limb and pelvis markers (weight 1000) as OpenSim places them, and a
    // static pose whose IK cost is no higher than that of OpenSim's pose.
    let placed = outcome.placement.as_ref().unwrap();
    let theirs = read_osim(&gen.join("subject01_simbody_markers_placed.osim")).unwrap();
    let setup = read_scale_setup(&case.join("subject01_Setup_Scale.xml")).unwrap();
    let tasks = setup.placer.unwrap().tasks;
    let heavy: Vec<&str> = tasks
        .markers
        .iter()
        .filter(|t| t.weight >= 1000.0)
        .map(|t| t.name.as_str())
        .collect();
    let mut worst_heavy: f64 = 0.0;
    for mk in &theirs.markers {
        let k = &placed.model.model.markers[placed.model.model.marker_index(&mk.name).unwrap()];
        let d = (k.location - mk.location).norm();
        if heavy.contains(&mk.name.as_str()) {
            worst_heavy = worst_heavy.max(d);
        }
    }
    println!(
        "placed markers of weight 1000: worst {:.2} mm from OpenSim's",
        1e3 * worst_heavy
    );
    // Half a millimetre: the pelvis and leg poses agree within 0.5°, 0.4 mm.
    assert!(worst_heavy < 1e-3, "{worst_heavy}");

    let static_trc = read_trc(&case.join("subject01_static.trc")).unwrap();
    let weights: HashMap<&str, f64> = tasks
        .markers
        .iter()
        .filter(|t| t.apply)
        .map(|t| (t.name.as_str(), t.weight))
        .collect();
    let model = &outcome.scaled.model;
    let cost = |q: &[f64]| -> f64 {
        let mut poses = Vec::new();
        Kinematics::new(model).body_poses(model, q, &mut poses);
        let row = static_trc
            .time
            .iter()
            .position(|t| (*t - 1.0).abs() < 1e-6)
            .unwrap();
        let (mut sum, mut wsum) = (0.0, 0.0);
        for mk in &model.markers {
            let (Some(i), Some(w)) = (
                static_trc.marker_index(&mk.name),
                weights.get(mk.name.as_str()),
            ) else {
                continue;
            };
            let Some(x) = static_trc.positions[row][i] else {
                continue;
            };
            sum += w * (poses[mk.body.index()].point(&mk.location) - x).norm_squared();
            wsum += w;
        }
        let coords: f64 = tasks
            .coordinates
            .iter()
            .filter(|t| t.apply)
            .map(|t| t.weight * q[model.coord_id(&t.name).unwrap().index()].powi(2))
            .sum();
        sum / wsum + coords
    };
    let pose = read_sto(&gen.join("subject01_static_output.mot")).unwrap();
    let mut q_osim = model.default_q();
    for (k, c) in model.coordinates.iter().enumerate() {
        let label = format!("/jointset/{}/{}/value", model.joints[c.joint].name, c.name);
        q_osim[k] = pose.column(&label).unwrap()[0];
    }
    let (ours, osim) = (cost(&placed.pose.frames[0].q), cost(&q_osim));
    println!("static pose IK cost: kneeplan {ours:.4e}, OpenSim {osim:.4e}");
    assert!(ours <= osim * (1.0 + 1e-9), "{ours} > {osim}");
}

#[test]
fn inverse_kinematics_matches_opensim() {
    let Some(d) = refdata() else { return };
    let case = d.join("opensim-models/Gait2354_Simbody");
    let gen = d.join("opensim-generated/gait2354_subject01_scale_ik");
    let setup = read_inverse_kinematics_setup(&case.join("subject01_Setup_IK.xml")).unwrap();
    // IK alone, on the model OpenSim's marker placement produced.
    let model = read_osim(&gen.join("subject01_simbody_markers_placed.osim")).unwrap();
    let data = read_trc(&setup.marker_file).unwrap();
    let run = tools::inverse_kinematics(
        &model,
        &data,
        &setup.tasks,
        None,
        (setup.time_range[0], setup.time_range[1]),
        IkSettings::default(),
    )
    .unwrap();
    assert!(run.unconverged().is_empty());
    assert_eq!(run.frames.len(), 73);
    let ours = run.coordinates_table(&model);
    let theirs = read(&gen.join("subject01_walk1_ik_opensim46.mot"));
    let translation = |c: &str| matches!(c, "pelvis_tx" | "pelvis_ty" | "pelvis_tz");
    let rot = compare(&ours, &theirs, translation);
    assert!(
        rot.missing.is_empty() && rot.columns >= 20,
        "{:?}",
        rot.missing
    );
    let (col, rms) = rot.worst_rms();
    println!(
        "IK rotations: {} columns, worst RMSE {rms:.3} deg ({col})",
        rot.columns
    );
    // OpenSim stops at accuracy 1e-5; the weakest-determined coordinate (lumbar rotation,
    // three light torso markers) differs by 0.04°. A tenth of a degree is far below marker
    // noise (21 mm RMS here) and the 0.5°.
    assert!(rms < 0.1, "{col}: {rms}");
    let tra = compare(&ours, &theirs, |c| !translation(c));
    let (col, rms) = tra.worst_rms();
    println!("IK translations: worst RMSE {:.3} mm ({col})", 1e3 * rms);
    assert!(tra.columns == 3 && rms < 1e-4, "{col}: {rms}");
    // Marker errors as OpenSim reports them [m]: the same fit gives the same RMS.
    let errors = read_sto(&gen.join("subject01_ik_marker_errors.sto")).unwrap();
    let e = compare(&run.errors_table(), &errors, |c| c != "marker_error_RMS");
    let (_, rms) = e.worst_rms();
    println!(
        "marker RMS error: RMSE {:.4} mm against OpenSim's",
        1e3 * rms
    );
    assert!(rms < 1e-4);
}

#[test]
fn scale_and_ik_setups_refuse_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    // A setup of another tool.
    let p = write("a.xml", "<OpenSimDocument><AnalyzeTool/></OpenSimDocument>");
    let e = read_inverse_kinematics_setup(&p).unwrap_err().to_string();
    assert!(
        e.contains("InverseKinematicsTool") && e.contains("a.xml"),
        "{e}"
    );
    // A model file that does not exist.
    let p = write(
        "b.xml",
        "<OpenSimDocument><InverseKinematicsTool><model_file>none.osim</model_file><marker_file>m.trc</marker_file></InverseKinematicsTool></OpenSimDocument>",
    );
    let e = read_inverse_kinematics_setup(&p).unwrap_err().to_string();
    assert!(e.contains("none.osim") && e.contains("model_file"), "{e}");
    // A task weight that is not a number ≥ 0, and an unknown value type.
    write("m.osim", "<OpenSimDocument><Model/></OpenSimDocument>");
    write("m.trc", "x");
    for (task, what) in [
        (
            "<IKMarkerTask name=\"a\"><weight>-1</weight></IKMarkerTask>",
            "weight",
        ),
        (
            "<IKCoordinateTask name=\"c\"><value_type>guess</value_type></IKCoordinateTask>",
            "value_type",
        ),
    ] {
        let p = write(
            "c.xml",
            &format!("<OpenSimDocument><InverseKinematicsTool><model_file>m.osim</model_file><marker_file>m.trc</marker_file><IKTaskSet><objects>{task}</objects></IKTaskSet></InverseKinematicsTool></OpenSimDocument>"),
        );
        let e = read_inverse_kinematics_setup(&p).unwrap_err().to_string();
        assert!(e.contains(what) && e.contains("c.xml:1"), "{e}");
    }
    // A marker pair of three names and a manual scale of zero.
    for (body, what) in [
        (
            "<MeasurementSet><objects><Measurement name=\"t\"><MarkerPairSet><objects><MarkerPair><markers>a b c</markers></MarkerPair></objects></MarkerPairSet></Measurement></objects></MeasurementSet>",
            "2 marker names",
        ),
        (
            "<ScaleSet><objects><Scale><scales>0 1 1</scales><segment>x</segment></Scale></objects></ScaleSet>",
            "positive factors",
        ),
    ] {
        let p = write(
            "s.xml",
            &format!("<OpenSimDocument><ScaleTool><GenericModelMaker><model_file>m.osim</model_file></GenericModelMaker><ModelScaler>{body}</ModelScaler></ScaleTool></OpenSimDocument>"),
        );
        let e = read_scale_setup(&p).unwrap_err().to_string();
        assert!(e.contains(what), "{e}");
    }
    // A marker on a body the model does not have.
    let text = "<OpenSimDocument Version=\"40000\"><Model name=\"m\"><MarkerSet><objects><Marker name=\"k\"><socket_parent_frame>/bodyset/nope</socket_parent_frame><location>0 0 0</location></Marker></objects></MarkerSet></Model></OpenSimDocument>";
    let e = parse_osim(Path::new("k.osim"), text)
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope") && e.contains("k.osim"), "{e}");
}
