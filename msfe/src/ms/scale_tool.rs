//! Scaling a generic model to a subject from a static trial, as OpenSim's `ScaleTool`
//! (Delp et al. 2007; OpenSim 4 manual, "How Scaling Works"):
//!
//! 1. **Measurements.** Each measurement's factor is the mean over its marker pairs of
//!    d_exp / d_model, with d_exp the pair's distance averaged over the static trial's frames
//!    in the time range and d_model the distance of the model's markers in the model's
//!    default pose. The factor applies to its bodies along the axes it names.
//! 2. **Manual scales** set a body's factors outright. The two run in the setup's order, a
//!    later one overriding an earlier one for the same body.
//! 3. **Scaling** of the model ([`crate::io::osim_edit::scale`]): geometry, masses (to the
//!    subject's mass, keeping the distribution if asked), then the path-dependent lengths: a
//!    muscle's optimal fibre and tendon slack lengths and a ligament's slack length scale by
//!    its path length in the default pose after / before (OpenSim's `postScale`).
//! 4. **Marker placement.** The scaled model is posed by inverse kinematics on the static
//!    trial's frames in the placer's range, averaged into one; each marker not flagged
//!    `fixed` then moves, in its body, onto its measured position.
//!
//! Departure: the static pose is written as a coordinates `.mot` (rotations in degrees,
//! like IK's output) rather than OpenSim's full states table.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::inverse_kinematics::{IkFrame, IkSettings};
use super::kinematics::Kinematics;
use super::model::{Marker, Model};
use super::muscle_analysis::PathEvaluator;
use super::path::path_length;
use super::tools::{inverse_kinematics, IkRun};
use crate::io::markers::read_markers;
use crate::io::osim::{parse_osim, read_marker_set};
use crate::io::osim_edit::{self, ScaleSpec};
use crate::io::setup::{ScaleSetup, ScalingStep};
use crate::io::sto::read_sto;
use crate::io::trc::MarkerTrajectories;
use crate::io::xml;
use crate::{MsfeError, Result};

/// One measurement's outcome.
#[derive(Clone, Debug)]
pub struct MeasuredScale {
    pub name: String,
    pub factor: f64,
    /// Each pair: names, model distance [m], experimental mean distance [m].
    pub pairs: Vec<(String, String, f64, f64)>,
}

/// A model as `.osim` text and as read.
#[derive(Clone, Debug)]
pub struct ModelText {
    pub text: String,
    pub model: Model,
}

/// What marker placement did.
#[derive(Clone, Debug)]
pub struct Placement {
    pub model: ModelText,
    /// The static pose, as one frame of inverse kinematics.
    pub pose: IkRun,
    /// Markers moved and by how much [m].
    pub moved: Vec<(String, f64)>,
}

/// Everything a scaling produced.
#[derive(Clone, Debug)]
pub struct ScaleOutcome {
    /// Factors of every body (ground first) in the model's body order, then of its offset
    /// frames (1: they move with the body they hang on), as OpenSim lists them.
    pub factors: Vec<(String, Vector3<f64>)>,
    pub measurements: Vec<MeasuredScale>,
    pub scaled: ModelText,
    pub placement: Option<Placement>,
}

/// Mean distance [m] between two markers over the frames of `data` within [t0, t1].
fn mean_distance(data: &MarkerTrajectories, a: &str, b: &str, t0: f64, t1: f64) -> Result<f64> {
    let find = |n: &str| {
        data.marker_index(n).ok_or_else(|| MsfeError::NotFound {
            path: data.path.clone(),
            what: "marker",
            name: n.to_string(),
            context: " (a scaling measurement needs it)".into(),
        })
    };
    let (ia, ib) = (find(a)?, find(b)?);
    let (mut sum, mut n) = (0.0, 0usize);
    for (r, t) in data.time.iter().enumerate() {
        if *t < t0 - 1e-9 || *t > t1 + 1e-9 {
            continue;
        }
        if let (Some(p), Some(q)) = (data.positions[r][ia], data.positions[r][ib]) {
            sum += (p - q).norm();
            n += 1;
        }
    }
    if n == 0 {
        return Err(MsfeError::Invalid(format!(
            "{}: markers '{a}' and '{b}' are never both seen within [{t0}, {t1}] s",
            data.path.display()
        )));
    }
    Ok(sum / n as f64)
}

/// The frames of `data` within [t0, t1] averaged into one frame at t0 (a marker unseen in
/// every frame stays unseen). With `max_movement` > 0 [m], a marker that moves farther than
/// that from where it is first seen is refused (OpenSim's `max_marker_movement`).
fn averaged(
    data: &MarkerTrajectories,
    t0: f64,
    t1: f64,
    max_movement: f64,
) -> Result<MarkerTrajectories> {
    let rows: Vec<usize> = (0..data.time.len())
        .filter(|&r| data.time[r] >= t0 - 1e-9 && data.time[r] <= t1 + 1e-9)
        .collect();
    let Some(&first) = rows.first() else {
        let (a, b) = (
            data.time.first().copied().unwrap_or(f64::NAN),
            data.time.last().copied().unwrap_or(f64::NAN),
        );
        return Err(MsfeError::TimeRange {
            path: data.path.clone(),
            t0,
            t1,
            data_t0: a,
            data_t1: b,
        });
    };
    let mut frame = Vec::with_capacity(data.markers.len());
    for m in 0..data.markers.len() {
        let seen: Vec<Vector3<f64>> = rows.iter().filter_map(|&r| data.positions[r][m]).collect();
        if max_movement > 0.0 {
            if let Some(first) = seen.first() {
                let moved = seen.iter().map(|p| (p - first).norm()).fold(0.0, f64::max);
                if moved > max_movement {
                    return Err(MsfeError::Invalid(format!(
                        "{}: marker '{}' moves {moved:.4} m within [{t0}, {t1}] s, more than the static trial's max_marker_movement {max_movement} m",
                        data.path.display(),
                        data.markers[m]
                    )));
                }
            }
        }
        frame.push(if seen.is_empty() {
            None
        } else {
            Some(seen.iter().sum::<Vector3<f64>>() / seen.len() as f64)
        });
    }
    Ok(MarkerTrajectories {
        path: data.path.clone(),
        data_rate_hz: data.data_rate_hz,
        file_units: data.file_units.clone(),
        markers: data.markers.clone(),
        frame: vec![data.frame[first]],
        time: vec![data.time[first]],
        positions: vec![frame],
    })
}

fn reread(path: &Path, text: String) -> Result<ModelText> {
    let model = parse_osim(path, &text)?;
    Ok(ModelText { text, model })
}

/// Path length ratios after / before of the muscles and ligaments, in the default pose.
fn length_ratios(before: &Model, after: &Model) -> HashMap<String, f64> {
    let mut out = HashMap::new();
    let lengths = |m: &Model| -> (Vec<f64>, Vec<f64>) {
        let mut q = m.default_q();
        m.enforce_couplers(&mut q);
        let mut muscles = vec![0.0; m.muscles.len()];
        PathEvaluator::new(m).lengths(&q, &mut muscles);
        let mut poses = Vec::new();
        Kinematics::new(m).body_poses(m, &q, &mut poses);
        let mut scratch = Vec::new();
        let ligaments = m
            .ligaments
            .iter()
            .map(|l| path_length(m, &l.path, &poses, &q, &mut scratch))
            .collect();
        (muscles, ligaments)
    };
    let (mb, lb) = lengths(before);
    let (ma, la) = lengths(after);
    for (k, m) in before.muscles.iter().enumerate() {
        if mb[k] > 0.0 && ma[k].is_finite() {
            out.insert(m.name.clone(), ma[k] / mb[k]);
        }
    }
    for (k, l) in before.ligaments.iter().enumerate() {
        if lb[k] > 0.0 && la[k].is_finite() {
            out.insert(l.name.clone(), la[k] / lb[k]);
        }
    }
    out
}

/// Runs a `ScaleTool` setup.
pub fn scale(setup: &ScaleSetup) -> Result<ScaleOutcome> {
    let path = setup.model_file.as_path();
    let generic = reread(path, xml::read_to_string(path)?)?;
    let generic = match &setup.marker_set_file {
        None => generic,
        Some(f) => {
            let mut markers = generic.model.markers.clone();
            for k in read_marker_set(f, &generic.model)? {
                match markers.iter_mut().find(|m| m.name == k.name) {
                    Some(m) => *m = k,
                    None => markers.push(k),
                }
            }
            let text = osim_edit::set_markers(path, &generic.text, &generic.model, &markers)?;
            reread(path, text)?
        }
    };
    let model = &generic.model;
    let mut factors: HashMap<String, Vector3<f64>> = HashMap::new();
    let mut measurements = Vec::new();
    let mut scaled = generic.clone();
    if let Some(sc) = setup.scaler.as_ref().filter(|s| s.apply) {
        let needs_data = sc.scaling_order.contains(&ScalingStep::Measurements)
            && sc.measurements.iter().any(|m| m.apply);
        let data = match (&sc.marker_file, needs_data) {
            (Some(f), true) => Some(read_markers(f)?),
            (None, true) => {
                return Err(MsfeError::Invalid(format!(
                    "{}: measurement-based scaling needs a <marker_file> in <ModelScaler>",
                    setup.path.display()
                )))
            }
            _ => None,
        };
        let mut poses = Vec::new();
        let mut q = model.default_q();
        model.enforce_couplers(&mut q);
        Kinematics::new(model).body_poses(model, &q, &mut poses);
        let at = |name: &str| -> Result<Vector3<f64>> {
            let k = model
                .marker_index(name)
                .ok_or_else(|| MsfeError::NotFound {
                    path: path.to_path_buf(),
                    what: "marker",
                    name: name.to_string(),
                    context: " (a scaling measurement needs it on the model)".into(),
                })?;
            let mk = &model.markers[k];
            Ok(poses[mk.body.index()].point(&mk.location))
        };
        for step in &sc.scaling_order {
            match step {
                ScalingStep::Measurements => {
                    let Some(data) = &data else { continue };
                    for m in sc.measurements.iter().filter(|m| m.apply) {
                        let mut pairs = Vec::new();
                        let mut sum = 0.0;
                        for [a, b] in &m.marker_pairs {
                            let dm = (at(a)? - at(b)?).norm();
                            let de = mean_distance(data, a, b, sc.time_range[0], sc.time_range[1])?;
                            if dm <= 0.0 {
                                return Err(MsfeError::Invalid(format!(
                                    "measurement '{}': model markers '{a}' and '{b}' coincide",
                                    m.name
                                )));
                            }
                            sum += de / dm;
                            pairs.push((a.clone(), b.clone(), dm, de));
                        }
                        if pairs.is_empty() {
                            return Err(MsfeError::Invalid(format!(
                                "{}: measurement '{}' has no marker pairs",
                                setup.path.display(),
                                m.name
                            )));
                        }
                        let factor = sum / pairs.len() as f64;
                        for (body, axes) in &m.bodies {
                            if model.body_id(body).is_none() {
                                // OpenSim skips a body the model does not have.
                                continue;
                            }
                            let e = factors.entry(body.clone()).or_insert(Vector3::repeat(1.0));
                            for k in 0..3 {
                                if axes[k] {
                                    e[k] = factor;
                                }
                            }
                        }
                        measurements.push(MeasuredScale {
                            name: m.name.clone(),
                            factor,
                            pairs,
                        });
                    }
                }
                ScalingStep::ManualScale => {
                    for s in sc.manual_scales.iter().filter(|s| s.apply) {
                        if model.body_id(&s.segment).is_some() {
                            factors.insert(s.segment.clone(), Vector3::from(s.scales));
                        }
                    }
                }
            }
        }
        let text = osim_edit::scale(
            path,
            &generic.text,
            model,
            &ScaleSpec {
                factors: &factors,
                preserve_mass_distribution: sc.preserve_mass_distribution,
                total_mass: (setup.mass > 0.0).then_some(setup.mass),
                name: Some(&setup.name),
            },
        )?;
        let geometric = reread(path, text)?;
        let ratios = length_ratios(model, &geometric.model);
        let text = osim_edit::set_lengths(
            path,
            &geometric.text,
            &ratios,
            &[
                "optimal_fiber_length",
                "tendon_slack_length",
                "slack_length",
            ],
        )?;
        scaled = reread(path, text)?;
    }
    let placement = match setup.placer.as_ref().filter(|p| p.apply) {
        None => None,
        Some(p) => {
            let data = read_markers(&p.marker_file)?;
            let pose = averaged(
                &data,
                p.time_range[0],
                p.time_range[1],
                p.max_marker_movement,
            )?;
            let coordinates = p.coordinate_file.as_deref().map(read_sto).transpose()?;
            let m = &scaled.model;
            let run = inverse_kinematics(
                m,
                &pose,
                &p.tasks,
                coordinates.as_ref(),
                (f64::NEG_INFINITY, f64::INFINITY),
                IkSettings::default(),
            )?;
            let frame: &IkFrame = run.frames.first().ok_or_else(|| {
                MsfeError::Invalid(format!(
                    "{}: no static frame to place markers on",
                    p.marker_file.display()
                ))
            })?;
            if !frame.converged {
                return Err(MsfeError::NotConverged {
                    what: "marker placement's inverse kinematics".into(),
                    at: format!("{} at t = {} s", p.marker_file.display(), pose.time[0]),
                    status: format!(
                        "{} iterations, marker RMS {:.4} m",
                        frame.iterations,
                        frame.rms_error()
                    ),
                });
            }
            let mut poses = Vec::new();
            Kinematics::new(m).body_poses(m, &frame.q, &mut poses);
            let mut markers: Vec<Marker> = m.markers.clone();
            let mut moved = Vec::new();
            for k in markers.iter_mut().filter(|k| !k.fixed) {
                let Some(x) = pose
                    .marker_index(&k.name)
                    .and_then(|i| pose.positions[0][i])
                else {
                    continue;
                };
                let local = poses[k.body.index()].inverse().point(&x);
                moved.push((k.name.clone(), (local - k.location).norm()));
                k.location = local;
            }
            let text = osim_edit::set_markers(path, &scaled.text, m, &markers)?;
            Some(Placement {
                model: reread(path, text)?,
                pose: run,
                moved,
            })
        }
    };
    let mut out_factors: Vec<(String, Vector3<f64>)> = model
        .bodies
        .iter()
        .map(|b| {
            (
                b.name.clone(),
                factors
                    .get(&b.name)
                    .copied()
                    .unwrap_or(Vector3::repeat(1.0)),
            )
        })
        .collect();
    for name in osim_edit::offset_frame_names(path, &generic.text)? {
        if !out_factors.iter().any(|(b, _)| *b == name) {
            out_factors.push((name, Vector3::repeat(1.0)));
        }
    }
    Ok(ScaleOutcome {
        factors: out_factors,
        measurements,
        scaled,
        placement,
    })
}

/// OpenSim's `ScaleSet` file of the applied factors.
pub fn scale_set_xml(factors: &[(String, Vector3<f64>)]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n\t<ScaleSet name=\"ScaleSet\">\n\t\t<objects>\n",
    );
    for (b, f) in factors {
        s.push_str(&format!(
            "\t\t\t<Scale>\n\t\t\t\t<scales> {} {} {}</scales>\n\t\t\t\t<segment>{b}</segment>\n\t\t\t\t<apply>true</apply>\n\t\t\t</Scale>\n",
            f.x, f.y, f.z
        ));
    }
    s.push_str("\t\t</objects>\n\t\t<groups />\n\t</ScaleSet>\n</OpenSimDocument>\n");
    s
}

/// Where an output named by the setup goes: `dir/<its file name>` when an output folder is
/// given, else where the setup puts it.
pub fn output_path(out: Option<&Path>, named: &Path) -> PathBuf {
    match out {
        Some(d) => d.join(named.file_name().unwrap_or(named.as_os_str())),
        None => named.to_path_buf(),
    }
}
