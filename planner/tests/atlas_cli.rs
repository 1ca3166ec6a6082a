//! `kneeplan atlas build` end to end: each source recognised by its content, the parametric
//! knee always indexed, a folder that is no knee source refused by name.

fn kneeplan(args: &[&str]) -> (i32, String, String) {
    kneeplan_testkit::cli::run(env!("CARGO_BIN_EXE_kneeplan"), args, &[])
}

#[test]
fn a_folder_that_is_no_knee_source_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("holiday_photos");
    std::fs::create_dir_all(&src).unwrap();
    let (code, _, stderr) = kneeplan(&[
        "atlas",
        "build",
        "--from",
        src.to_str().unwrap(),
        "--out",
        dir.path().join("atlas").to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("holiday_photos")
            && stderr.contains("OpenSim-JAM model folders")
            && stderr.contains("segmented NRRD label maps"),
        "{stderr}"
    );
}

#[test]
fn a_label_map_and_a_thickness_map_are_each_recognised() {
    let Some(d) = kneeplan_testkit::refdata() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("atlas");
    let knees = d.join("atlas/pymskt_knee");
    let (code, stdout, stderr) = kneeplan(&[
        "atlas",
        "build",
        "--from",
        knees.join("knee1_SAG_3D_DESS").to_str().unwrap(),
        "--from",
        knees.join("knee2_right_knee_example").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["entries"], 3);
    let index = std::fs::read_to_string(out.join("atlas.toml")).unwrap();
    for id in [
        "labelmap_knee1_SAG_3D_DESS",
        "pymskt_knee2",
        "parametric_generic",
    ] {
        assert!(
            index.contains(&format!("id = \"{id}\"")),
            "{id} not in {index}"
        );
    }
    // The thickness-map importer's notes reach the user.
    assert!(stderr.contains("mean thickness"), "{stderr}");
}
