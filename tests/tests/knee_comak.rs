//! The muscle-force-driven knee against COMAK's walking example (`opensim-jam-clnsmith`):
//! with COMAK's muscle forces, reserve actuators and kinematics, and the trial's ground
//! reactions, the secondary coordinates are compared with COMAK's `walking_values.sto`.

use kneeplan_tests::{comak_walking, refdata};
use msfe::io::external_loads::ExternalLoads;
use msfe::io::sto::read_table;
use msfe::knee::equilibrium::{Equilibrium, EquilibriumSettings, FrameInputs, PreviousFrame};
use msfe::knee::model::KneeModel;
use msfe::knee::simulate::{frame_inputs, map_forces, run, start_values, ForceMap};
use msfe::ms::model::MotionType;
use msfe::ms::motion::Motion;

struct Case {
    knee: KneeModel,
    forces: msfe::io::sto::Table,
    values: msfe::io::sto::Table,
    motion: Motion,
    ext: ExternalLoads,
}

fn case(d: &std::path::Path) -> Case {
    let knee =
        KneeModel::from_jam(&comak_walking::model(d), &comak_walking::geometry(d), 'r').unwrap();
    let values = read_table(&comak_walking::results(d).join("comak/walking_values.sto")).unwrap();
    let (forces, motion, ext) = comak_walking::loads(d, &knee.model);
    Case {
        knee,
        forces,
        values,
        motion,
        ext,
    }
}

/// Frame k's inputs with every coordinate at COMAK's values of frame `at`.
fn at_comak(c: &Case, map: &ForceMap, k: usize, at: usize) -> FrameInputs {
    let m = &c.knee.model;
    let mut inp = frame_inputs(m, &c.motion, &c.forces, map, Some(&c.ext), c.forces.time[k]);
    for (ci, coord) in m.coordinates.iter().enumerate() {
        if let Some(j) = c.values.column_index(&coord.name) {
            let v = c.values.columns[j][at];
            inp.q[ci] = if coord.motion_type == MotionType::Translational {
                v
            } else {
                v.to_radians()
            };
        }
    }
    inp
}

/// COMAK's own solution is an equilibrium of this model once its secondary speeds
/// (s − s_prev)/Δt act on the coordinate dampers, as COMAK applies them: at every frame after
/// the first (the frame before being COMAK's), the residual is within COMAK's own tolerance.
/// With zero speeds, the knee_rot residual is the dampers' moment (2.5 N·m RMS).
#[test]
fn comak_solution_is_an_equilibrium_here() {
    let Some(d) = refdata() else { return };
    let c = case(&d);
    let m = &c.knee.model;
    let map = map_forces(m, &c.forces).unwrap();
    let eq = Equilibrium::new(m, c.knee.secondary.clone(), EquilibriumSettings::default());
    let contact = c.knee.contact();
    let rot = eq
        .secondary
        .iter()
        .position(|s| m.coordinates[s.index()].name == "knee_rot_r")
        .unwrap();
    let (mut worst_f, mut worst_m): (f64, f64) = (0.0, 0.0);
    let (mut static_rot, mut damped_rot) = (0.0, 0.0);
    let n = c.forces.time.len();
    for k in 1..n {
        let mut inp = at_comak(&c, &map, k, k);
        let r_static = eq.residual(&inp.q, &inp, &contact).unwrap();
        inp.previous = Some(PreviousFrame {
            q: at_comak(&c, &map, k, k - 1).q,
            dt: c.forces.time[k] - c.forces.time[k - 1],
        });
        let r = eq.residual(&inp.q, &inp, &contact).unwrap();
        if k == 40 {
            // The parts sum to the residual.
            let parts = eq.contributions(&inp.q, &inp, &contact).unwrap();
            for (i, v) in r.iter().enumerate() {
                let sum: f64 = parts.iter().map(|(_, f)| f[i]).sum();
                assert!(
                    (sum - v).abs() < 1e-9 * (1.0 + v.abs()),
                    "{i}: {sum} vs {v}"
                );
            }
        }
        static_rot += r_static[rot].powi(2) / (n - 1) as f64;
        damped_rot += r[rot].powi(2) / (n - 1) as f64;
        for (s, v) in c.knee.secondary.iter().zip(&r) {
            if m.coordinates[s.index()].motion_type == MotionType::Translational {
                worst_f = worst_f.max(v.abs());
            } else {
                worst_m = worst_m.max(v.abs());
            }
        }
    }
    let (static_rot, damped_rot) = (static_rot.sqrt(), damped_rot.sqrt());
    println!(
        "residual at COMAK's solution with its speeds: worst {worst_f:.2} N, {worst_m:.3} N·m; \
         knee_rot RMS {damped_rot:.3} N·m (zero speeds: {static_rot:.2} N·m)"
    );
    // What remains is M u̇ of the accelerations COMAK leaves, |u̇| < 1 rad/s² or m/s²
    // (`udot_tolerance`), on the shank and foot (about 3.5 kg, 0.3 kg·m² about the knee).
    assert!(worst_f < 3.0 && worst_m < 0.3, "{worst_f} N, {worst_m} N·m");
    assert!(
        static_rot > 2.0 && damped_rot < 0.05,
        "{static_rot} {damped_rot}"
    );
}

/// The whole walking trial (112 frames): every frame converged and the 11 secondary
/// coordinates those of COMAK within the two solvers' tolerances.
#[test]
fn the_walking_trial_reproduces_comak() {
    let Some(d) = refdata() else { return };
    let c = case(&d);
    let m = &c.knee.model;
    let map = map_forces(m, &c.forces).unwrap();
    let eq = Equilibrium::new(m, c.knee.secondary.clone(), EquilibriumSettings::default());
    let start = start_values(m, &c.motion, &c.knee.secondary, 1.21);
    let contact = c.knee.contact();
    let sim = run(
        &eq,
        &c.motion,
        &c.forces,
        &map,
        Some(&c.ext),
        &c.forces.time,
        &start,
        &contact,
        &mut |_| {},
    );
    let converged = sim.frames.iter().filter(|f| f.converged).count();
    let mut report = Vec::new();
    for s in &c.knee.secondary {
        let coord = &m.coordinates[s.index()];
        let j = c.values.column_index(&coord.name).unwrap();
        let translational = coord.motion_type == MotionType::Translational;
        let rms = (sim
            .frames
            .iter()
            .enumerate()
            .map(|(k, f)| {
                let want = c.values.columns[j][k];
                let want = if translational {
                    want
                } else {
                    want.to_radians()
                };
                (f.q[s.index()] - want).powi(2)
            })
            .sum::<f64>()
            / sim.frames.len() as f64)
            .sqrt();
        // mm or degrees.
        let shown = if translational {
            1e3 * rms
        } else {
            rms.to_degrees()
        };
        report.push((coord.name.clone(), translational, shown));
    }
    println!("RMSE vs COMAK (mm, deg): {report:?}; converged {converged}/112");
    assert_eq!(converged, sim.frames.len());
    // COMAK stops at |u̇| < 1 (rad/s², m/s²), this solver at 1 N and 0.05 N·m; on the softest
    // coordinate (pf_flex, about 8 N·m/rad) 0.05 N·m is 0.3°, but Newton's last step lands
    // well inside: seen 0.013 mm and 0.035° RMS at most.
    for (name, translational, rms) in &report {
        let bound = if *translational { 0.05 } else { 0.1 };
        assert!(*rms < bound, "{name}: {rms}");
    }
}

/// The Jacobian with the contact's analytic derivative (chained through the body poses)
/// against central differences of the full residual, at COMAK's solution in mid-stance
/// (1.61 s: both contacts loaded, ligaments taut), the secondary speeds from the frame
/// before.
#[test]
fn semi_analytic_jacobian_matches_central_differences() {
    let Some(d) = refdata() else { return };
    let c = case(&d);
    let m = &c.knee.model;
    let map = map_forces(m, &c.forces).unwrap();
    let eq = Equilibrium::new(m, c.knee.secondary.clone(), EquilibriumSettings::default());
    let contact = c.knee.contact();
    let mut inp = at_comak(&c, &map, 40, 40);
    inp.previous = Some(PreviousFrame {
        q: at_comak(&c, &map, 40, 39).q,
        dt: 0.01,
    });
    let r0 = eq.residual(&inp.q, &inp, &contact).unwrap();
    let ja = eq
        .jacobian_semi_analytic(&inp.q, &r0, &inp, &contact)
        .unwrap();
    let n = eq.secondary.len();
    for (col, s) in eq.secondary.iter().enumerate() {
        let rotation = m.coordinates[s.index()].motion_type != MotionType::Translational;
        let h = if rotation { 1e-6 } else { 1e-7 };
        let at = |x: f64| {
            let mut q = inp.q.clone();
            q[s.index()] += x;
            eq.residual(&q, &inp, &contact).unwrap()
        };
        let (p, mi) = (at(h), at(-h));
        let fd: Vec<f64> = (0..n).map(|i| (p[i] - mi[i]) / (2.0 * h)).collect();
        // Force rows and moment rows, each against its own largest entry.
        for moment_rows in [false, true] {
            let rows: Vec<usize> = (0..n)
                .filter(|&i| {
                    let ti = m.coordinates[eq.secondary[i].index()].motion_type;
                    (ti != MotionType::Translational) == moment_rows
                })
                .collect();
            let scale = rows.iter().fold(0.0f64, |a, &i| a.max(fd[i].abs()));
            let err = rows
                .iter()
                .fold(0.0f64, |a, &i| a.max((ja[(i, col)] - fd[i]).abs()));
            println!(
                "{} ({}): |J| {scale:.3e}, |J − FD| {err:.2e}",
                m.coordinates[s.index()].name,
                if moment_rows { "moments" } else { "forces" }
            );
            // The residual is piecewise smooth (triangles entering contact at zero pressure,
            // hits crossing target edges): agreement seen within 6e-4 of the block's largest
            // entry.
            assert!(err < 2e-3 * scale, "column {col}: {err} of {scale}");
        }
    }
}

/// What loads the knee_rot residual at COMAK's solution (with zero secondary speeds, and the
/// dampers at COMAK's speeds beside it): each source's RMS over the trial, largest first
/// (`--nocapture` prints them). The sources must add up to the residual at every frame.
#[test]
fn knee_rot_residual_by_source() {
    let Some(d) = refdata() else { return };
    let c = case(&d);
    let m = &c.knee.model;
    let map = map_forces(m, &c.forces).unwrap();
    let eq = Equilibrium::new(m, c.knee.secondary.clone(), EquilibriumSettings::default());
    let contact = c.knee.contact();
    let rot = eq
        .secondary
        .iter()
        .position(|s| m.coordinates[s.index()].name == "knee_rot_r")
        .unwrap();
    let n = c.forces.time.len();
    let mut sums: Vec<(String, f64)> = Vec::new();
    let mut add = |name: &str, v: f64| match sums.iter_mut().find(|(s, _)| s == name) {
        Some(e) => e.1 += v * v / (n - 1) as f64,
        None => sums.push((name.to_string(), v * v / (n - 1) as f64)),
    };
    for k in 1..n {
        let mut inp = at_comak(&c, &map, k, k);
        let r = eq.residual(&inp.q, &inp, &contact).unwrap();
        add("residual, zero speeds", r[rot]);
        let parts = eq.contributions(&inp.q, &inp, &contact).unwrap();
        // The decomposition is exact: round-off of a sum of terms up to ~10² N·m.
        let total: f64 = parts.iter().map(|(_, f)| f[rot]).sum();
        let scale: f64 = parts.iter().map(|(_, f)| f[rot].abs()).sum::<f64>() + 1.0;
        assert!(
            (total - r[rot]).abs() < 1e-9 * scale,
            "frame {k}: sources add to {total}, the residual is {}",
            r[rot]
        );
        for (name, f) in parts {
            let name = match name.strip_prefix("contact ") {
                Some(i) => format!("contact {}", c.knee.pairs[i.parse::<usize>().unwrap()].name),
                None => name,
            };
            add(&name, f[rot]);
        }
        inp.previous = Some(PreviousFrame {
            q: at_comak(&c, &map, k, k - 1).q,
            dt: c.forces.time[k] - c.forces.time[k - 1],
        });
        let parts = eq.contributions(&inp.q, &inp, &contact).unwrap();
        let dampers = parts
            .iter()
            .find(|(s, _)| s == "coordinate dampers")
            .unwrap();
        add("dampers at COMAK's speeds", dampers.1[rot]);
        add(
            "residual with COMAK's speeds",
            eq.residual(&inp.q, &inp, &contact).unwrap()[rot],
        );
    }
    sums.sort_by(|a, b| b.1.total_cmp(&a.1));
    println!("knee_rot_r generalized force at COMAK's solution, RMS over frames 2–112 (N·m):");
    let (totals, sources): (Vec<_>, Vec<_>) = sums
        .iter()
        .partition(|(s, _)| s.starts_with("residual") || s.starts_with("dampers"));
    for (name, ms) in totals.iter().chain(sources.iter().take(14)) {
        println!("  {name:32} {:.3}", ms.sqrt());
    }
}
