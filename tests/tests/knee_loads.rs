//! Joint-level loads of the exercise templates on the default subject, as `kneeplan plan`
//! computes them (`msfe::pipeline::joint`: the muscle stage on the generic pin-knee model with
//! reserves, then the knee stage on its JAM-style variant with the default
//! parametric knee), against published in-vivo and model values. Every run prints, per
//! template: the peak tibiofemoral force in body weights and where it falls, the muscle forces
//! by group there, the knee moments of the groups, the reserve, and the contact areas and peak
//! pressures.

use atlas::dimensions::Side;
use atlas::entry::{describe, Entry};
use atlas::parametric::{generate, ParametricKnee, ENTRY_ID, ENTRY_SOURCE};
use exercises::generic_knee::knee_model;
use exercises::generic_model::{scaled, REFERENCE_HEIGHT_M, REFERENCE_MASS_KG};
use exercises::instantiate::{instantiate_with, InstantiateSettings};
use exercises::library::library;
use exercises::subject::Subject;
use exercises::template::Dose;
use msfe::knee::model::{poses, KneeModel};
use msfe::knee::smith_2018::EvalOptions;
use msfe::ms::kinematics::Kinematics;
use msfe::ms::model::Model;
use msfe::ms::path::path_length;
use msfe::pipeline::{joint, JointInput, PipelineSettings};

const G: f64 = 9.80665;

/// Knee-crossing muscle groups of the right leg (the generic model's names).
const GROUPS: [(&str, &[&str]); 4] = [
    (
        "quadriceps",
        &["rect_fem_r", "vas_med_r", "vas_lat_r", "vas_int_r"],
    ),
    (
        "hamstrings",
        &[
            "semimem_r",
            "semiten_r",
            "bifem_long_r",
            "bifem_short_r",
            "sartorius_r",
            "gracilis_r",
        ],
    ),
    ("gastrocnemius", &["gas_med_r", "gas_lat_r"]),
    ("tfl", &["tfl_r"]),
];

fn default_knee() -> (Entry, KneeModel) {
    let params = ParametricKnee::embedded().unwrap();
    let g = generate(&params, Side::Right).unwrap();
    let manifest = describe(
        ENTRY_ID,
        Side::Right,
        ENTRY_SOURCE,
        &g.meshes,
        &g.attachments,
    )
    .unwrap();
    let entry = Entry {
        manifest,
        meshes: g.meshes,
        attachments: g.attachments,
    };
    let (knee, _) = knee_model(REFERENCE_HEIGHT_M, REFERENCE_MASS_KG, &entry, Side::Right).unwrap();
    (entry, knee)
}

/// −∂L/∂q of `muscle` about coordinate `c` at q (central difference, 1e-6 rad).
fn moment_arm(m: &Model, muscle: usize, c: usize, q: &[f64]) -> f64 {
    let k = Kinematics::new(m);
    let (mut poses, mut scratch) = (Vec::new(), Vec::new());
    let mut len = |d: f64| {
        let mut q = q.to_vec();
        q[c] += d;
        k.body_poses(m, &q, &mut poses);
        path_length(m, &m.muscles[muscle].path, &poses, &q, &mut scratch)
    };
    let h = 1e-6;
    -(len(h) - len(-h)) / (2.0 * h)
}

/// What one template gave.
pub struct Loads {
    pub peak_tf_bw: f64,
    pub peak_pf_bw: f64,
    pub converged: usize,
    pub frames: usize,
    pub max_tf_pressure_mpa: f64,
    pub max_pf_pressure_mpa: f64,
    /// Smallest tibiofemoral contact area of a converged frame [mm²].
    pub min_tf_area_mm2: f64,
}

fn loads(knee: &KneeModel, template: &str, dose: &Dose) -> Loads {
    let subject = Subject::new(
        "default",
        Side::Right,
        REFERENCE_MASS_KG,
        REFERENCE_HEIGHT_M,
    )
    .unwrap();
    let t = library()
        .unwrap()
        .into_iter()
        .find(|t| t.name == template)
        .unwrap();
    // 50 Hz: the planner's sampling (planner::evaluate::EvaluationSettings).
    let trial = instantiate_with(
        &t,
        &subject,
        dose,
        &InstantiateSettings {
            sample_hz: 50.0,
            ..InstantiateSettings::default()
        },
    )
    .unwrap();
    let settings = PipelineSettings::default();
    let pin = scaled(REFERENCE_HEIGHT_M, REFERENCE_MASS_KG).unwrap();
    let ms_trial = trial.ms_trial(pin.clone());
    let run = joint(
        &JointInput {
            trial: &ms_trial,
            emg: None,
            knee,
            kinematics: &trial.kinematics,
            external: Some(&trial.external_loads),
            entry: None,
        },
        &settings,
    )
    .unwrap();
    let (ms, ks) = (run.muscles, run.knee);
    let bw = REFERENCE_MASS_KG * G;
    let flex = pin.coord_id("knee_angle_r").unwrap().index();
    let col = |name: &str| ms.force.column_index(name);
    let m = &knee.model;
    let contact = knee.contact();
    let (mut max_tf_p, mut max_pf_p, mut min_tf_area) = (0.0f64, 0.0f64, f64::INFINITY);
    let (mut peak_tf, mut peak_k) = (0.0, 0);
    for (k, f) in ks.tf_force_n.iter().enumerate() {
        if ks.converged[k] && *f > peak_tf {
            peak_tf = *f;
            peak_k = k;
        }
    }
    println!(
        "{template}: {}/{} knee frames converged, SO failures {}",
        ks.converged.iter().filter(|c| **c).count(),
        ks.converged.len(),
        ms.failed_times.len()
    );
    for (k, &time) in ks.time.iter().enumerate() {
        let q = &ks.simulation.frames[k].q;
        let states = contact
            .evaluate(&poses(m, q), &EvalOptions::default())
            .unwrap();
        let (mut tf_area, mut pf_area, mut tf_p, mut pf_p) = (0.0, 0.0, 0.0f64, 0.0f64);
        for (p, s) in knee.pairs.iter().zip(&states) {
            let tot = &s.contact.total;
            if p.split.is_some() {
                tf_area += tot.area;
                tf_p = tf_p.max(tot.max_pressure);
            } else {
                pf_area += tot.area;
                pf_p = pf_p.max(tot.max_pressure);
                if std::env::var("KNEE_LOADS_WHERE").is_ok() && ks.converged[k] {
                    // Where the patellar pressure peaks: casting (patella) and target (femur)
                    // triangle centroids in their meshes' frames [mm].
                    let (i, c) = s
                        .contact
                        .triangles
                        .iter()
                        .enumerate()
                        .max_by(|a, b| a.1.pressure.total_cmp(&b.1.pressure))
                        .unwrap();
                    let pc = p.casting.centroids[i] * 1e3;
                    let fc = c
                        .target_triangle
                        .map(|t| p.target.centroids[t as usize] * 1e3);
                    let loaded: Vec<_> = s
                        .contact
                        .triangles
                        .iter()
                        .enumerate()
                        .filter(|(_, c)| c.pressure > 0.0)
                        .map(|(i, _)| p.casting.centroids[i] * 1e3)
                        .collect();
                    let lo = loaded.iter().fold([f64::MAX; 3], |a, v| {
                        [a[0].min(v.x), a[1].min(v.y), a[2].min(v.z)]
                    });
                    let hi = loaded.iter().fold([f64::MIN; 3], |a, v| {
                        [a[0].max(v.x), a[1].max(v.y), a[2].max(v.z)]
                    });
                    println!(
                        "  PF peak {:.1} MPa depth {:.2} mm at patella {:.1?} femur {:.1?}; loaded patella box {:.1?}..{:.1?}",
                        c.pressure * 1e-6,
                        c.depth * 1e3,
                        pc,
                        fc,
                        lo,
                        hi
                    );
                }
            }
        }
        if ks.converged[k] {
            min_tf_area = min_tf_area.min(tf_area * 1e6);
            max_tf_p = max_tf_p.max(tf_p);
            max_pf_p = max_pf_p.max(pf_p);
        }
        // Knee moments of the groups on the pin model at this frame (positive: extension).
        let mut qp = pin.default_q();
        let deg = -q[knee.flexion.index()].to_degrees();
        qp[flex] = q[knee.flexion.index()];
        let r = ms.force.time.partition_point(|x| *x < time - 1e-9);
        let mut line = String::new();
        let mut total = 0.0;
        for (g, names) in GROUPS {
            let (mut f, mut tau) = (0.0, 0.0);
            for n in names {
                let (Some(c), Some(i)) = (col(n), pin.muscle_index(n)) else {
                    continue;
                };
                let fi = ms.force.columns[c][r];
                f += fi;
                tau += fi * moment_arm(&pin, i, flex, &qp);
            }
            total += tau;
            line.push_str(&format!(" {g} {f:5.0} N ({tau:+5.1} N·m)"));
        }
        let reserve = col("knee_angle_r_reserve")
            .map(|c| ms.force.columns[c][r])
            .unwrap_or(0.0);
        println!(
            "{template} {time:.2} s flex {deg:5.1}°{}: TF {:.2} BW (med {:.2}) area {:4.0} mm² pmax {:4.1} MPa | PF {:.2} BW area {:4.0} mm² pmax {:4.1} MPa |{line} | muscles {total:+6.1} N·m reserve {reserve:+.1}",
            if ks.converged[k] { "" } else { " (not conv.)" },
            ks.tf_force_n[k] / bw,
            ks.medial_force_n[k] / bw,
            tf_area * 1e6,
            tf_p * 1e-6,
            ks.pf_force_n[k] / bw,
            pf_area * 1e6,
            pf_p * 1e-6,
        );
    }
    println!(
        "{template}: peak TF {:.2} BW at {:.2} s, peak PF {:.2} BW, peak TF pressure {:.1} MPa, peak PF pressure {:.1} MPa",
        peak_tf / bw,
        ks.time[peak_k],
        ks.pf_force_n.iter().copied().fold(0.0, f64::max) / bw,
        max_tf_p * 1e-6,
        max_pf_p * 1e-6
    );
    Loads {
        peak_tf_bw: peak_tf / bw,
        peak_pf_bw: ks.pf_force_n.iter().copied().fold(0.0, f64::max) / bw,
        converged: ks.converged.iter().filter(|c| **c).count(),
        frames: ks.converged.len(),
        max_tf_pressure_mpa: max_tf_p * 1e-6,
        max_pf_pressure_mpa: max_pf_p * 1e-6,
        min_tf_area_mm2: min_tf_area,
    }
}

/// The walking template on the generic model has the published sagittal knee moment pattern
/// in stance: an internal extensor moment in loading response (0-20 % of the stride) of
/// 0.3-0.9 N·m/kg (about 0.5-0.7 in Winter DA 1991, The Biomechanics and Motor Control of
/// Human Gait; Kadaba MP et al. 1989, J Orthop Res 7:849-860; bounds about two inter-subject
/// SDs, 0.15 N·m/kg each), then a flexor moment in late stance. With the foot frame off the
/// templates' (the ankle centre instead of Gait2392's calcaneus origin) the centre of pressure
/// lay 47 mm too far forward and the loading-response moment was a flexor one (−0.2 N·m/kg).
#[test]
fn walking_knee_moment_has_the_published_stance_pattern() {
    let subject = Subject::new(
        "default",
        Side::Right,
        REFERENCE_MASS_KG,
        REFERENCE_HEIGHT_M,
    )
    .unwrap();
    let t = library()
        .unwrap()
        .into_iter()
        .find(|t| t.name == "level_walking")
        .unwrap();
    let trial =
        instantiate_with(&t, &subject, &Dose::new(), &InstantiateSettings::default()).unwrap();
    let pin = scaled(REFERENCE_HEIGHT_M, REFERENCE_MASS_KG).unwrap();
    let id = msfe::ms::tools::inverse_dynamics(&trial.ms_trial(pin)).unwrap();
    let k = id.column_index("knee_angle_r_moment").unwrap();
    let stride = trial.repetition_s;
    let per_kg = |a: f64, b: f64, f: fn(f64, f64) -> f64, init: f64| {
        id.time
            .iter()
            .zip(&id.columns[k])
            .filter(|(t, _)| (a * stride..=b * stride).contains(*t))
            .map(|(_, m)| m / REFERENCE_MASS_KG)
            .fold(init, f)
    };
    let loading = per_kg(0.0, 0.2, f64::max, f64::MIN);
    let late = per_kg(0.3, 0.5, f64::min, f64::MAX);
    println!(
        "knee moment: loading response peak {loading:.2} N·m/kg, late stance {late:.2} N·m/kg"
    );
    assert!((0.3..0.9).contains(&loading), "{loading:.2} N·m/kg");
    assert!(late < 0.0, "{late:.2} N·m/kg");
}

/// Sit-to-stand from its 95° seat: the knee stays together through the rise. The knee stage
/// continues from the last frame in equilibrium, so a frame that stops above the tolerances
/// does not seed the rest; before, the patella left the trochlea at 90° and every later
/// frame "converged" on one condyle with 8-30 mm² of tibiofemoral contact (60/101 frames,
/// 44 MPa). Bounds: 80 % of the frames (the deep frames at 95-99° and the trochlea-condyle
/// transition still stop above the tolerances: 83/101 with the parametric knee's
/// tibia-fixed menisci) and 150 mm², about half the standing contact area of this knee
/// (300-350 mm² at 1 BW).
#[test]
fn the_knee_stays_together_through_sit_to_stand() {
    let (_, knee) = default_knee();
    let l = loads(&knee, "sit_to_stand", &Dose::new());
    assert!(
        l.converged * 100 >= 80 * l.frames,
        "{}/{} frames",
        l.converged,
        l.frames
    );
    assert!(l.min_tf_area_mm2 > 150.0, "{:.0} mm²", l.min_tf_area_mm2);
}
