//! One test per kind of bad input: each gets an error that names the file, the place and
//! what was expected, and nothing is written.

use std::fs;

use msfe::io::osim::parse_osim;
use msfe::io::setup::read_analyze_setup;
use msfe::io::sto::parse_sto;
use msfe::ms::tools::TrialFiles;

const MODEL: &str = include_str!("../../planner/data/generic_knee.osim");

#[test]
fn malformed_xml_names_the_file() {
    let e = parse_osim(
        "bad.osim".as_ref(),
        "<OpenSimDocument><Model name='x'><BodySet>",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("bad.osim") && e.contains("malformed XML"), "{e}");
}

#[test]
fn unsupported_component_is_named() {
    let text = MODEL.replace(
        "<CoordinateActuator name=\"knee_reserve\">",
        "<ExpressionBasedCoordinateForce name=\"odd\"></ExpressionBasedCoordinateForce><CoordinateActuator name=\"knee_reserve\">",
    );
    let e = parse_osim("m.osim".as_ref(), &text)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("m.osim") && e.contains("ExpressionBasedCoordinateForce") && e.contains("odd"),
        "{e}"
    );
}

#[test]
fn unknown_body_reference_is_named() {
    let text = MODEL.replace(
        "<socket_parent_frame>/bodyset/shank</socket_parent_frame><location>0.04",
        "<socket_parent_frame>/bodyset/tibia</socket_parent_frame><location>0.04",
    );
    let e = parse_osim("m.osim".as_ref(), &text)
        .unwrap_err()
        .to_string();
    assert!(e.contains("tibia") && e.contains("line"), "{e}");
}

fn write_trial(dir: &std::path::Path, motion: &str) -> TrialFiles {
    fs::write(dir.join("m.osim"), MODEL).unwrap();
    fs::write(dir.join("q.mot"), motion).unwrap();
    TrialFiles {
        name: "t".into(),
        model: dir.join("m.osim"),
        coordinates: dir.join("q.mot"),
        lowpass_hz: -1.0,
        precision: 8,
        ..Default::default()
    }
}

const MOTION: &str = "q\nversion=1\ninDegrees=yes\nendheader\ntime\tknee_angle\n0\t0\n0.5\t30\n1.0\t60\n1.5\t30\n2.0\t0\n";

#[test]
fn missing_coordinate_column_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let files = write_trial(dir.path(), &MOTION.replace("knee_angle", "hip_angle"));
    let t = files.load().unwrap();
    let e = msfe::ms::tools::static_optimization(&t, &Default::default(), 1)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("knee_angle") && e.contains("q.mot"), "{e}");
}

#[test]
fn time_range_outside_the_data_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut files = write_trial(dir.path(), MOTION);
    files.t1 = Some(3.0);
    let e = files.load().err().unwrap().to_string();
    assert!(e.contains("q.mot") && e.contains("outside the data"), "{e}");
}

#[test]
fn nan_is_refused_with_its_line_and_column() {
    let e = parse_sto("q.mot".as_ref(), &MOTION.replace("0.5\t30", "0.5\tNaN"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("q.mot:7") && e.contains("knee_angle"), "{e}");
}

#[test]
fn setup_pointing_at_a_missing_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("setup.xml");
    fs::write(&p, "<OpenSimDocument Version=\"30000\"><AnalyzeTool name=\"a\"><model_file>nowhere.osim</model_file><coordinates_file>q.mot</coordinates_file></AnalyzeTool></OpenSimDocument>").unwrap();
    let e = read_analyze_setup(&p).unwrap_err().to_string();
    assert!(
        e.contains("nowhere.osim") && e.contains("model_file") && e.contains("setup.xml"),
        "{e}"
    );
}
