//! C3D markers and force plates against ezc3d's reading of its own sample files
//! (`ezc3d-samples/`, see PROVENANCE.md): marker counts, rates and values, and the force,
//! moment, centre of pressure and free moment of the two type-2 plates of `Qualisys.c3d`
//! against what ezc3d 1.7.2 computes from it (`Qualisys_forceplates_ezc3d.csv`), then the
//! whole path to OpenSim files: filtered, thresholded loads assigned to the feet by their
//! markers, a `_grf.mot` and its ExternalLoads read back by our readers.

use std::path::Path;

use kneeplan_tests::refdata;
use msfe::io::c3d::{read_c3d, read_c3d_markers};
use msfe::io::external_loads::ExternalLoads;
use msfe::io::force_plates::{
    assign_stances_to_markers, grf_per_foot, ground_reactions_from_c3d, write_grf, FootMarkers,
    GrfSettings, OutputAxes,
};
use msfe::io::sto::read_sto;
use nalgebra::Vector3;

/// ezc3d's CSV: a header of labels, then numbers (`nan` where ezc3d has none).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let labels: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(|s| s.trim().to_string())
        .collect();
    let rows = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split(',')
                .map(|v| v.trim().parse::<f64>().unwrap())
                .collect()
        })
        .collect();
    (labels, rows)
}

#[test]
fn qualisys_plates_match_ezc3d() {
    let Some(d) = refdata() else { return };
    let dir = d.join("ezc3d-samples");
    let gr =
        ground_reactions_from_c3d(&dir.join("Qualisys.c3d"), &GrfSettings::unprocessed()).unwrap();
    let (labels, rows) = read_csv(&dir.join("Qualisys_forceplates_ezc3d.csv"));
    let col = |name: &str| labels.iter().position(|l| l == name).unwrap();
    assert_eq!(gr.plates.len(), 2);
    assert_eq!(rows.len(), gr.time.len());
    for (k, r) in rows.iter().enumerate() {
        // Times from the first frame (705 at 200 Hz) and the analog rate; ezc3d's CSV has
        // 6 significant digits.
        assert!(
            (r[0] - gr.time[k]).abs() < 1e-5,
            "{} vs {}",
            r[0],
            gr.time[k]
        );
    }
    println!("| plate | quantity | worst difference | frames compared |");
    println!("|---|---|---|---|");
    for (i, pl) in gr.plates.iter().enumerate() {
        let p = format!("fp{}_", i + 1);
        let v = |r: &[f64], q: &str, s: f64| {
            Vector3::new(
                r[col(&format!("{p}{q}_x"))],
                r[col(&format!("{p}{q}_y"))],
                r[col(&format!("{p}{q}_z"))],
            ) * s
        };
        let (mut wf, mut wm, mut wc, mut wt) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut loaded = 0;
        // Beyond the rounding of the CSV's 6 significant digits (5e-6 of a value, 1e-5 here
        // with the margin of its last digit; 1e-9 absolute for the zeros ezc3d prints as
        // 1e-15): what a second algorithm, not the same one, would show.
        let mut beyond_rounding = Vec::new();
        let mut check = |what: &str, k: usize, ours: Vector3<f64>, theirs: Vector3<f64>| {
            for c in 0..3 {
                if (ours[c] - theirs[c]).abs() > 1e-5 * theirs[c].abs() + 1e-9 {
                    beyond_rounding.push(format!(
                        "{what}[{c}] at row {k}: {} vs {}",
                        ours[c], theirs[c]
                    ));
                }
            }
            (ours - theirs).amax()
        };
        for (k, r) in rows.iter().enumerate() {
            let f = v(r, "force", 1.0);
            wf = wf.max(check("force", k, pl.force_n[k], f));
            // ezc3d: moments in N·mm, positions in mm; compared in its units.
            wm = wm.max(check("moment", k, pl.moment_n_m[k] * 1e3, v(r, "moment", 1.0)) * 1e-3);
            if f.z.abs() > 20.0 {
                loaded += 1;
                let cop = v(r, "center_of_pressure", 1.0);
                wc = wc.max(check("CoP", k, pl.cop_m[k] * 1e3, cop) * 1e-3);
                let tz = v(r, "Tz", 1.0);
                wt = wt.max(check("Tz", k, pl.free_moment_n_m[k] * 1e3, tz) * 1e-3);
            }
        }
        assert!(
            beyond_rounding.is_empty(),
            "plate {}: {} values differ beyond the CSV's rounding, e.g. {:?}",
            i + 1,
            beyond_rounding.len(),
            &beyond_rounding[..beyond_rounding.len().min(5)]
        );
        let n = rows.len();
        println!("| {} | force | {wf:.2e} N | {n} |", i + 1);
        println!("| {} | moment | {:.2e} N·mm | {n} |", i + 1, wm * 1e3);
        println!(
            "| {} | CoP (|Fz| > 20 N) | {:.2e} mm | {loaded} |",
            i + 1,
            wc * 1e3
        );
        println!(
            "| {} | Tz (|Fz| > 20 N) | {:.2e} N·mm | {loaded} |",
            i + 1,
            wt * 1e3
        );
        assert!(loaded > 500, "plate {}: {loaded} loaded frames", i + 1);
        // 0.1 N, 1 mm: the bounds of the brief. ezc3d's figures carry 6 significant digits, so
        // agreement far inside them is expected from one algorithm on the same f32 data.
        assert!(wf < 0.1, "plate {}: force {wf} N", i + 1);
        assert!(wc < 1e-3, "plate {}: CoP {wc} m", i + 1);
        // Moments up to 1e5 N·mm written with 6 digits: 1 N·mm.
        assert!(wm < 1e-3, "plate {}: moment {wm} N·m", i + 1);
        assert!(wt < 1e-3, "plate {}: Tz {wt} N·m", i + 1);
    }
}

#[test]
fn markers_of_qualisys_and_vicon() {
    let Some(d) = refdata() else { return };
    let dir = d.join("ezc3d-samples");
    let q = read_c3d_markers(&dir.join("Qualisys.c3d")).unwrap();
    assert_eq!((q.markers.len(), q.time.len()), (55, 340));
    assert!((q.data_rate_hz - 200.0).abs() < 1e-9 && q.file_units == "mm");
    assert_eq!(q.frame[0], 705);
    // First frame 705 at 200 Hz: 3.52 s, as ezc3d's CSV starts.
    assert!((q.time[0] - 3.52).abs() < 1e-12);
    // L_IAS in the first frame, as the file stores it (f32 mm): 1e-6 m is f32 rounding of
    // ~1000 mm (6e-5 mm) with a wide margin.
    let lias = q.positions[0][q.marker_index("L_IAS").unwrap()].unwrap();
    assert!(
        (lias - Vector3::new(-0.22012262, 0.3064248, 0.8463361)).norm() < 1e-6,
        "{lias}"
    );
    let v = read_c3d_markers(&dir.join("Vicon.c3d")).unwrap();
    assert_eq!((v.markers.len(), v.time.len()), (51, 580));
    assert!((v.data_rate_hz - 100.0).abs() < 1e-9 && v.file_units == "mm");
    let first = v.positions[0][0].unwrap();
    assert!((first - Vector3::new(0.04416279, -0.27686194, 0.67569684)).norm() < 1e-6);
    for m in [&q, &v] {
        let mut gaps = 0;
        for (i, name) in m.markers.iter().enumerate() {
            let seen: Vec<Vector3<f64>> = m.positions.iter().filter_map(|r| r[i]).collect();
            assert!(
                !seen.is_empty(),
                "{}: marker {name} is never seen",
                m.path.display()
            );
            gaps += m.positions.len() - seen.len();
            // A lab a few metres across, in millimetres turned metres: every coordinate
            // within 5 m of the origin, and markers not all at the origin.
            for p in &seen {
                assert!(p.amax() < 5.0, "{name}: {p}");
            }
            assert!(seen.iter().map(|p| p.norm()).sum::<f64>() / seen.len() as f64 > 0.05);
        }
        // The Qualisys file has no gaps; the Vicon file flags 305 points invalid (residual
        // −1, coordinates 0), counted from its bytes.
        let expect = if m.markers.len() == 55 { 0 } else { 305 };
        assert_eq!(gaps, expect, "{}", m.path.display());
    }
    // Vicon's file has no force plates.
    let e = ground_reactions_from_c3d(&dir.join("Vicon.c3d"), &GrfSettings::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("Vicon.c3d") && e.contains("FORCE_PLATFORM:USED is 0"),
        "{e}"
    );
    let vicon = read_c3d(&dir.join("Vicon.c3d")).unwrap();
    assert_eq!(vicon.analog.len(), 38);
    assert!((vicon.analog_rate_hz - 2000.0).abs() < 1e-9);
}

#[test]
fn walking_trial_to_opensim_files() {
    let Some(d) = refdata() else { return };
    let path = d.join("ezc3d-samples/Qualisys.c3d");
    let gr = ground_reactions_from_c3d(&path, &GrfSettings::default()).unwrap();
    let raw = ground_reactions_from_c3d(&path, &GrfSettings::unprocessed()).unwrap();
    let markers = read_c3d_markers(&path).unwrap();
    let feet = [
        FootMarkers {
            name: "r".into(),
            body: "calcn_r".into(),
            markers: vec!["R_FCC".into(), "R_FM1".into(), "R_FM5".into()],
        },
        FootMarkers {
            name: "l".into(),
            body: "calcn_l".into(),
            markers: vec!["L_FCC".into(), "L_FM1".into(), "L_FM5".into()],
        },
    ];
    let a = assign_stances_to_markers(&gr, &markers, &feet).unwrap();
    print!("{a}");
    // One stance per plate, the left foot on plate 1, then the right on plate 2.
    assert_eq!(gr.stances.len(), 2);
    assert!(gr.notes.is_empty(), "{:?}", gr.notes);
    let foot_of = |plate: usize| {
        let s = a.stances.iter().find(|s| s.plate_number == plate).unwrap();
        (
            s.foot.unwrap(),
            s.distances_m[0].unwrap(),
            s.distances_m[1].unwrap(),
        )
    };
    let (f1, r1, l1) = foot_of(1);
    let (f2, r2, l2) = foot_of(2);
    assert_eq!((a.feet[f1].0.as_str(), a.feet[f2].0.as_str()), ("l", "r"));
    // The CoP under the stance foot lies within 5 cm of its heel–toe markers (half a foot's
    // width); the other foot is at least 10 cm away (a step's width, or a step ahead).
    assert!(l1 < 0.05 && r2 < 0.05, "{l1} {r2}");
    assert!(r1 > 0.1 && l2 > 0.1, "{r1} {l2}");
    for s in &gr.stances {
        let p = &gr.plates[s.plate];
        // Walking: 0.5–0.6 s on each plate, peaks of about the body's weight.
        assert!((0.4..0.8).contains(&(s.end_s - s.start_s)), "{s:?}");
        // The 15 Hz filter keeps the peak within 2 % of the raw one: walking loads rise over
        // ~0.1 s, slower than the filter's ~20 ms response.
        let peak_raw = raw.plates[s.plate].force_n[s.first..=s.last]
            .iter()
            .map(|f| f.dot(&p.plate.up()))
            .fold(0.0f64, f64::max);
        assert!(
            (s.peak_normal_n - peak_raw).abs() < 0.02 * peak_raw,
            "{} vs {peak_raw}",
            s.peak_normal_n
        );
        // The mean CoP on the plate.
        let (lo, hi) = p.plate.corners_m.iter().fold(
            (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(f64::NEG_INFINITY),
            ),
            |(lo, hi), c| (lo.inf(c), hi.sup(c)),
        );
        let c = s.mean_cop_m;
        assert!(
            c.x > lo.x && c.x < hi.x && c.y > lo.y && c.y < hi.y,
            "{c} outside {lo}–{hi}"
        );
    }

    let dir = tempfile::tempdir().unwrap();
    let (mot, xml) = (
        dir.path().join("walk_grf.mot"),
        dir.path().join("walk_grf.xml"),
    );
    let out = grf_per_foot(&gr, &a).unwrap();
    write_grf(&out, &mot, &xml).unwrap();
    let back = read_sto(&mot).unwrap();
    assert_eq!(back.labels.len(), 18);
    assert_eq!(
        back.labels[..3],
        [
            "r_ground_force_vx",
            "r_ground_force_vy",
            "r_ground_force_vz"
        ]
    );
    assert_eq!(
        back.labels[15..],
        [
            "l_ground_torque_x",
            "l_ground_torque_y",
            "l_ground_torque_z"
        ]
    );
    assert_eq!(back.nrows(), gr.time.len());
    // Written with 8 decimals: 1e-8 in N, m and N·m.
    for (c, col) in out.table.columns.iter().enumerate() {
        for (k, v) in col.iter().enumerate() {
            assert!(
                (back.columns[c][k] - v).abs() < 1e-8,
                "{} row {k}",
                back.labels[c]
            );
        }
    }
    let el = ExternalLoads::read(&xml, None).unwrap();
    assert_eq!(el.forces.len(), 2);
    assert_eq!(el.forces[0].applied_to_body, "calcn_r");
    assert_eq!(
        el.forces[1].point_identifier.as_deref(),
        Some("l_ground_force_p")
    );
    let (r, l) = (0, 1);
    for (plate, foot) in [(0usize, l), (1usize, r)] {
        let s = gr.stances.iter().find(|s| s.plate == plate).unwrap();
        let k = (s.first + s.last) / 2;
        let e = el.sample(foot, gr.time[k]);
        let p = &gr.plates[plate];
        // At a sample time the interpolant is the written value: 1e-6 (8 decimals, and the
        // spline's rounding).
        assert!((Vector3::from(e.force.unwrap()) - p.force_n[k]).norm() < 1e-6);
        assert!((Vector3::from(e.point.unwrap()) - p.cop_m[k]).norm() < 1e-6);
        assert!((Vector3::from(e.torque.unwrap()) - p.free_moment_n_m[k]).norm() < 1e-6);
        // The other foot is off this plate there unless in double support.
        let other = el.sample(1 - foot, gr.time[k]);
        assert!(
            other.force.unwrap()[2] < 1e-9
                || gr
                    .stances
                    .iter()
                    .any(|t| t.plate != plate && (t.first..=t.last).contains(&k))
        );
    }
    // Before the first stance every column is zero (OpenSim's convention).
    let first = gr.stances.iter().map(|s| s.first).min().unwrap();
    assert!(back
        .columns
        .iter()
        .all(|c| c[..first].iter().all(|v| *v == 0.0)));

    // Into OpenSim's Y-up ground: lab z becomes y, lab y becomes −z.
    let y_up = GrfSettings {
        output_axes: OutputAxes::Z_UP_TO_Y_UP,
        ..GrfSettings::default()
    };
    let gy = ground_reactions_from_c3d(&path, &y_up).unwrap();
    let oy = grf_per_foot(
        &gy,
        &assign_stances_to_markers(&gy, &markers, &feet).unwrap(),
    )
    .unwrap();
    let col = |t: &msfe::io::sto::Table, n: &str| t.columns[t.column_index(n).unwrap()].clone();
    let (vz, vy) = (
        col(&out.table, "l_ground_force_vz"),
        col(&oy.table, "l_ground_force_vy"),
    );
    let (py, pz) = (
        col(&out.table, "l_ground_force_py"),
        col(&oy.table, "l_ground_force_pz"),
    );
    for k in 0..vz.len() {
        // The same numbers moved between columns.
        assert!((vz[k] - vy[k]).abs() < 1e-12 && (py[k] + pz[k]).abs() < 1e-12);
    }
}
