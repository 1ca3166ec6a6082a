//! Trials built from the templates run through msfe's inverse dynamics on OpenSim's
//! Gait2354 subject01 model, for the example subject (subject01's anthropometrics).

use std::path::Path;

use exercises::instantiate::{instantiate, Trial, G};
use exercises::library::{find, library, names};
use exercises::subject::Subject;
use exercises::template::Dose;
use msfe::io::osim::read_osim;
use msfe::io::sto::{read_sto, Table};
use msfe::ms::inverse_dynamics::InverseDynamics;
use msfe::ms::model::Model;
use msfe::ms::tools::inverse_dynamics;
use nalgebra::Vector3;

/// The example subject, its files under the reference data folder `root`.
fn subject(root: &Path) -> Subject {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../exercises/data/example_subject.toml");
    let text = std::fs::read_to_string(&p).unwrap();
    Subject::parse_with(&text, &p, &names(), root).unwrap()
}

fn model(root: &Path) -> Model {
    read_osim(&root.join("opensim-models/Gait2354_Simbody/subject01_simbody.osim")).unwrap()
}

fn id(trial: &Trial, m: &Model) -> Table {
    inverse_dynamics(&trial.ms_trial(m.clone())).unwrap()
}

/// `column` of `t` over [a, b] resampled at n points.
fn resample(t: &Table, column: &str, a: f64, b: f64, n: usize) -> Vec<f64> {
    let i = t.column_index(column).unwrap();
    (0..n)
        .map(|k| t.interp(i, a + (b - a) * k as f64 / (n - 1) as f64))
        .collect()
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let sa = a.iter().map(|x| (x - ma).powi(2)).sum::<f64>().sqrt();
    let sb = b.iter().map(|y| (y - mb).powi(2)).sum::<f64>().sqrt();
    cov / (sa * sb)
}

#[test]
fn every_template_runs_through_inverse_dynamics() {
    let Some(root) = kneeplan_tests::refdata() else {
        return;
    };
    let (s, m) = (subject(&root), model(&root));
    for tpl in library().unwrap() {
        let t = instantiate(&tpl, &s, &Dose::new()).unwrap();
        let tab = id(&t, &m);
        assert!(tab.nrows() > 50, "{}", tpl.name);
        let k = tab.column("knee_angle_r_moment").unwrap();
        let (lo, hi) = k
            .iter()
            .fold((f64::MAX, f64::MIN), |a, v| (a.0.min(*v), a.1.max(*v)));
        println!(
            "{}: knee moment [{:.2}, {:.2}] Nm/kg",
            tpl.name,
            lo / s.mass_kg,
            hi / s.mass_kg
        );
        assert!(
            tab.columns.iter().flatten().all(|v| v.is_finite()),
            "{}",
            tpl.name
        );
        // Net knee moments of these activities stay within ±2 Nm/kg (stairs and squats, the
        // largest, reach 1-1.5; Escamilla 2001, McFadyen & Winter 1988).
        assert!(
            lo > -2.0 * s.mass_kg && hi < 2.0 * s.mass_kg,
            "{}",
            tpl.name
        );
    }
}

/// The level-walking trial at subject01's speed against OpenSim's inverse dynamics of
/// subject01's measured walk, over the right stance.
#[test]
fn walking_moments_match_opensim_inverse_dynamics_of_a_measured_walk() {
    let Some(root) = kneeplan_tests::refdata() else {
        return;
    };
    let (s, m) = (subject(&root), model(&root));
    let g = root.join("opensim-models/Gait2354_Simbody/OutputReference/ResultsInverseDynamics/inverse_dynamics.sto");
    let reference = read_sto(&g).unwrap();
    // Right stance of subject01_walk1: heel strike 0.617 s, toe off 1.408 s (right vertical
    // force through 20 N); the treadmill belt ran at 1.05 m/s (exercises_import).
    let (hs, to) = (0.617, 1.408);
    let tpl = find("level_walking", &[]).unwrap();
    let mut dose = Dose::new();
    dose.insert("speed_m_s".into(), 1.05);
    let t = instantiate(&tpl, &s, &dose).unwrap();
    let tab = id(&t, &m);
    let stance = t.supports[0].intervals[0];
    let n = 50;
    let per_kg = |v: Vec<f64>| v.into_iter().map(|x| x / s.mass_kg).collect::<Vec<_>>();
    // Knee and ankle: the same pattern (r above 0.8 and 0.95) and each extreme within 0.5
    // Nm/kg, about two inter-subject SDs of gait moments (0.2-0.3 Nm/kg, Kadaba 1989). The
    // hip only shares the pattern (r above 0.5, extremes within 0.6 Nm/kg): its push-off
    // flexor moment is about twice subject01's, the hip being the joint most sensitive to
    // where the limb stands over the foot, which the template's foot does not hold planted.
    for (c, min_r, tol) in [
        ("knee_angle_r_moment", 0.8, 0.5),
        ("hip_flexion_r_moment", 0.5, 0.6),
        ("ankle_angle_r_moment", 0.95, 0.5),
    ] {
        let ours = per_kg(resample(&tab, c, stance[0], stance[1], n));
        let theirs = per_kg(resample(&reference, c, hs, to, n));
        let r = pearson(&ours, &theirs);
        let (a, b) = (
            ours.iter().cloned().fold(f64::MAX, f64::min),
            theirs.iter().cloned().fold(f64::MAX, f64::min),
        );
        let (c1, c2) = (
            ours.iter().cloned().fold(f64::MIN, f64::max),
            theirs.iter().cloned().fold(f64::MIN, f64::max),
        );
        println!("{c}: r = {r:.2}; range ours [{a:.2}, {c1:.2}], OpenSim [{b:.2}, {c2:.2}] Nm/kg");
        assert!(r > min_r, "{c}: r = {r}");
        assert!((a - b).abs() < tol && (c1 - c2).abs() < tol, "{c}");
    }
}

/// Seated knee extension held straight: the knee moment is the static moment of the
/// shank, foot and ankle weight about the knee, from the model's own masses and poses.
#[test]
fn knee_extension_moment_is_the_static_moment_of_shank_foot_and_weight() {
    let Some(root) = kneeplan_tests::refdata() else {
        return;
    };
    let (s, m) = (subject(&root), model(&root));
    let tpl = find("seated_knee_extension", &[]).unwrap();
    let t = instantiate(&tpl, &s, &Dose::new()).unwrap();
    let tab = id(&t, &m);
    // The hold: the middle of the repetition, knee straight.
    let time = 0.5 * t.repetition_s;
    let r = tab.time.iter().position(|&x| x >= time - 1e-9).unwrap();
    let q: Vec<f64> = m
        .coordinates
        .iter()
        .map(|c| {
            let v = t
                .kinematics
                .interp(t.kinematics.column_index(&c.name).unwrap(), tab.time[r]);
            if c.motion_type == msfe::ms::model::MotionType::Translational {
                v
            } else {
                v.to_radians()
            }
        })
        .collect();
    let idyn = InverseDynamics::new(&m);
    let fk = idyn.frame_kinematics(&q);
    let knee = fk.poses[m.body_id("tibia_r").unwrap().index()].p;
    let mut moment = 0.0;
    for b in ["tibia_r", "talus_r", "calcn_r", "toes_r"] {
        let i = m.body_id(b).unwrap();
        let body = &m.bodies[i.index()];
        let com = fk.poses[i.index()].point(&body.mass_center);
        moment += body.mass * G * (com.x - knee.x);
    }
    let w = t.external_loads.sample(0, tab.time[r]);
    let p = fk.poses[m.body_id("tibia_r").unwrap().index()].point(&Vector3::from(w.point.unwrap()));
    moment += -w.force.unwrap()[1] * (p.x - knee.x);
    let got = tab.column("knee_angle_r_moment").unwrap()[r];
    println!("held knee moment: inverse dynamics {got:.2} Nm, static {moment:.2} Nm");
    // The hold is a keyframe of zero velocity but not zero acceleration: the spline's
    // curvature there, about 2 rad/s², on about 1 kg m² of shank, foot and weight, is 2 Nm.
    assert!((got - moment).abs() < 2.5, "{got} vs {moment}");
    assert!(moment > 20.0);
}
