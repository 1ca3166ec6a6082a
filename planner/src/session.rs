//! A lab session to a subject: the `[session]` section of a session file names the lab's files
//! (a ScaleTool setup with its static trial, and movement trials as markers, ground reactions
//! and EMG); [`prepare`] scales the generic model and places its markers, runs inverse
//! kinematics and inverse dynamics on each trial, and writes a subject file whose measured
//! trials are those results, so that the plan imports them as templates beside the library's
//! and carries their EMG. Each step's outputs are kept in the session's work folder under a
//! key of every input's content and the code version: an unchanged session is not redone.
//!
//! ```toml
//! schema_version = 1            # the subject file's fields (id, side, mass_kg, knee, plan, …)
//! id = "subject01"
//! side = "right"
//! mass_kg = 72.6
//! height_m = 1.80
//!
//! [session]
//! scale_setup = "subject01_Setup_Scale.xml"
//! [[session.trial]]
//! name = "walk1"
//! exercise = "level_walking"
//! markers = "subject01_walk1.trc"            # .trc or .c3d
//! ik_setup = "subject01_Setup_IK.xml"        # optional: marker and coordinate weights
//! time_range = [0.4, 1.6]                    # optional: else the IK setup's, or all frames
//! external_loads = "subject01_walk1_grf.xml" # optional
//! emg = "walk1_emg.sto"                      # optional: envelopes (.sto, .mot, .csv)
//!
//! [[session.trial]]
//! name = "walk2"
//! markers = "walk2.c3d"
//! force_plates = "walk2.c3d"                 # optional, instead of external_loads
//! emg = "walk2.c3d"                          # raw EMG: a .c3d's analog channels, or any
//! emg_raw = true                             # file with emg_raw = true, made envelopes
//! emg_channels = { EMG1 = "med_gas_r", EMG2 = "soleus_r" }  # optional: label → channel
//!
//! [session.plates]                           # optional: how force plates are read
//! output_axes = ["x", "z", "-y"]             # the lab's axes as the model's ground (a
//!                                            # Z-up lab into OpenSim's Y-up), for C3D
//!                                            # plates and C3D markers alike
//! cutoff_hz = 6.0                            # the other fields of msfe's GrfSettings
//! ```
//!
//! A trial's `force_plates` C3D is read as `kneeplan ms grf` reads it (filter, threshold,
//! stances), and each stance goes to the foot the trial's own kinematics put nearest its mean
//! centre of pressure ([`feet_from_kinematics`]); the loads are written as
//! `{trial}_grf.mot` with its ExternalLoads file and drive the trial's inverse dynamics.
//!
//! Residuals are judged as Hicks et al. (2015) judge them: peak residual force over peak net
//! external force, peak residual moment over (pelvis height in the static pose × that force).

use std::path::{Path, PathBuf};

use msfe::io::force_plates::{
    assign_stances, grf_per_foot, ground_reactions_from_c3d, write_grf, Foot, GrfSettings,
    OutputAxes, PointTrajectory,
};
use msfe::io::markers::read_markers;
use msfe::io::setup::{read_inverse_kinematics_setup, read_scale_setup, IkTaskSet};
use msfe::io::sto::{write_atomic, write_sto, Table};
use msfe::ms::inverse_kinematics::IkSettings;
use msfe::ms::kinematics::Kinematics;
use msfe::ms::model::Model;
use msfe::ms::scale_tool;
use msfe::ms::tools::{self, TrialFiles};
use serde::{Deserialize, Serialize};

use crate::error::{PlannerError, Result};
use crate::evaluate::{code_version, digest};

/// The `[session]` section.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SessionSection {
    scale_setup: PathBuf,
    #[serde(default, rename = "trial")]
    trials: Vec<SessionTrial>,
    /// How the trials' force plates are read; its `output_axes` also turn C3D markers.
    #[serde(default)]
    plates: GrfSettings,
}

/// A movement trial of the session.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SessionTrial {
    name: String,
    #[serde(default)]
    exercise: Option<String>,
    markers: PathBuf,
    #[serde(default)]
    ik_setup: Option<PathBuf>,
    #[serde(default)]
    time_range: Option<[f64; 2]>,
    #[serde(default)]
    external_loads: Option<PathBuf>,
    /// A C3D whose force plates give the trial's ground reactions.
    #[serde(default)]
    force_plates: Option<PathBuf>,
    #[serde(default)]
    emg: Option<PathBuf>,
    /// Whether `emg` holds raw EMG to process into envelopes (a `.c3d`'s analog channels
    /// always are).
    #[serde(default)]
    emg_raw: bool,
    /// The file's label of each EMG channel the trial gives → its channel name (`med_gas_r`,
    /// as `exercises/data/emg_channels.toml` names channels, with the side). With a map only
    /// the channels it names are kept.
    #[serde(default)]
    emg_channels: std::collections::BTreeMap<String, String>,
}

/// What a trial's processing gave, for the report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrialSummary {
    pub name: String,
    pub exercise: Option<String>,
    pub frames: usize,
    pub markers: usize,
    /// Marker RMS error over the frames: mean and worst [mm].
    pub marker_rms_mean_mm: f64,
    pub marker_rms_max_mm: f64,
    /// Frames whose IK did not converge.
    pub unconverged_frames: usize,
    /// Peak residual force / peak net external force (Hicks 2015 bound 0.05).
    pub residual_force_ratio: Option<f64>,
    /// Peak residual moment / (pelvis height × peak net external force) (Hicks bound 0.01).
    pub residual_moment_ratio: Option<f64>,
    pub has_emg: bool,
    /// The EMG channels the trial gives, and whether they were processed from raw EMG.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub emg_channels: Vec<String>,
    #[serde(default)]
    pub emg_processed: bool,
    /// Where each force-plate stance went (one line per stance), and what the plate
    /// processing noted; empty without `force_plates`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub plate_stances: Vec<String>,
}

/// What the session's processing gave, shown in the plan and its report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SessionSummary {
    /// The session file.
    pub file: PathBuf,
    /// The subject file written from it.
    pub subject_file: PathBuf,
    /// The marker-placed scaled model the trials were processed with.
    pub model: PathBuf,
    /// Scale factors per body (uniform ones as one number, else x, y, z).
    pub scale_factors: Vec<(String, [f64; 3])>,
    /// Static pose marker RMS before placement [mm].
    pub static_marker_rms_mm: f64,
    /// Pelvis height in the static pose [m] (the residual moment's lever).
    pub pelvis_height_m: f64,
    pub trials: Vec<TrialSummary>,
    /// Whether the outputs came from the session's cache.
    pub reused: bool,
}

fn field(origin: &Path, field: &str, message: String) -> PlannerError {
    PlannerError::Field {
        origin: origin.display().to_string(),
        field: field.to_string(),
        message,
    }
}

fn io(path: &Path, e: impl std::fmt::Display) -> PlannerError {
    PlannerError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Processes the session of `file` into `work` and returns the subject file to plan with.
pub fn prepare(file: &Path, work: &Path) -> Result<SessionSummary> {
    let text = std::fs::read_to_string(file).map_err(|e| io(file, e))?;
    let mut doc: toml::Table = toml::from_str(&text).map_err(|e| PlannerError::Parse {
        path: file.to_path_buf(),
        message: e.to_string(),
    })?;
    let section = doc.remove("session").ok_or_else(|| {
        field(
            file,
            "session",
            "expected a [session] section naming scale_setup and the trials".into(),
        )
    })?;
    let session: SessionSection = section
        .try_into()
        .map_err(|e: toml::de::Error| field(file, "session", e.to_string()))?;
    if session.trials.is_empty() {
        return Err(field(
            file,
            "session.trial",
            "a session needs at least one [[session.trial]]".into(),
        ));
    }
    let dir = file.parent().unwrap_or(Path::new("")).to_path_buf();
    let at = |p: &Path| -> PathBuf {
        if p.is_relative() {
            dir.join(p)
        } else {
            p.to_path_buf()
        }
    };
    // Every input must exist; the key hashes them all.
    let mut inputs: Vec<(String, PathBuf)> = vec![("scale_setup".into(), at(&session.scale_setup))];
    for t in &session.trials {
        let f = |what: &str| format!("session.trial '{}': {what}", t.name);
        inputs.push((f("markers"), at(&t.markers)));
        if t.external_loads.is_some() && t.force_plates.is_some() {
            return Err(field(
                file,
                &f("force_plates"),
                "give external_loads or force_plates, not both".into(),
            ));
        }
        for (what, p) in [
            ("ik_setup", &t.ik_setup),
            ("external_loads", &t.external_loads),
            ("force_plates", &t.force_plates),
            ("emg", &t.emg),
        ] {
            if let Some(p) = p {
                inputs.push((f(what), at(p)));
            }
        }
        if let Some([a, b]) = t.time_range {
            if !(a.is_finite() && b.is_finite() && a < b) {
                return Err(field(
                    file,
                    &f("time_range"),
                    format!("expected [start, end] with start < end [s], found [{a}, {b}]"),
                ));
            }
        }
    }
    session
        .plates
        .check()
        .map_err(|e| field(file, "session.plates", e.to_string()))?;
    let mut parts: Vec<Vec<u8>> = vec![text.clone().into_bytes(), code_version().into_bytes()];
    for (what, p) in &inputs {
        parts.push(
            std::fs::read(p)
                .map_err(|e| field(file, what, format!("cannot read {}: {e}", p.display())))?,
        );
    }
    let refs: Vec<&[u8]> = parts.iter().map(|p| p.as_slice()).collect();
    let key = digest(&refs);
    let key_file = work.join("session.key");
    let summary_file = work.join("session.json");
    if std::fs::read_to_string(&key_file).is_ok_and(|k| k.trim() == key) {
        if let Ok(s) = std::fs::read_to_string(&summary_file) {
            if let Ok(mut s) = serde_json::from_str::<SessionSummary>(&s) {
                if s.subject_file.exists() && s.model.exists() {
                    s.reused = true;
                    return Ok(s);
                }
            }
        }
    }

    let mass = doc
        .get("mass_kg")
        .and_then(|v| v.as_float().or(v.as_integer().map(|i| i as f64)));
    let id = doc
        .get("id")
        .and_then(|v| v.as_str())
        .unwrap_or("subject")
        .to_string();
    let mut scale_setup = read_scale_setup(&at(&session.scale_setup))?;
    if let Some(m) = mass {
        scale_setup.mass = m;
    }
    let outcome = scale_tool::scale(&scale_setup)?;
    let placed = outcome.placement.as_ref().ok_or_else(|| {
        field(
            file,
            "session.scale_setup",
            "the ScaleTool setup must place the markers (<MarkerPlacer> with apply true): the trials are tracked with the placed markers".into(),
        )
    })?;
    // Outputs are written as they are made; the key, written last, marks them whole.
    std::fs::create_dir_all(work).map_err(|e| io(work, e))?;
    let _ = std::fs::remove_file(&key_file);
    let model_file = work.join(format!("{id}_scaled_placed.osim"));
    write_atomic(&model_file, placed.model.text.as_bytes())?;
    let model = &placed.model.model;
    let static_q = &placed.pose.frames[0].q;
    let pelvis_height_m = model
        .coord_id("pelvis_ty")
        .map(|c| static_q[c.index()])
        .unwrap_or(f64::NAN);
    let emg_files = process_emg(file, &session.trials, &at, work)?;
    let mut trials_toml = Vec::new();
    let mut trials = Vec::new();
    for t in &session.trials {
        let origin = format!("session.trial '{}'", t.name);
        let setup = t
            .ik_setup
            .as_ref()
            .map(|p| read_inverse_kinematics_setup(&at(p)))
            .transpose()?;
        let tasks = setup
            .as_ref()
            .map(|s| s.tasks.clone())
            .unwrap_or_else(IkTaskSet::default);
        let window = t
            .time_range
            .or(setup.as_ref().map(|s| s.time_range))
            .unwrap_or([f64::NEG_INFINITY, f64::INFINITY]);
        let mut data = read_markers(&at(&t.markers))?;
        if is_c3d(&t.markers) {
            let axes = session.plates.output_axes;
            for row in &mut data.positions {
                for x in row.iter_mut().flatten() {
                    *x = axes.apply(x);
                }
            }
        }
        let run = tools::inverse_kinematics(
            model,
            &data,
            &tasks,
            None,
            (window[0], window[1]),
            IkSettings::default(),
        )
        .map_err(|e| field(file, &origin, e.to_string()))?;
        let rms: Vec<f64> = run.frames.iter().map(|f| f.rms_error()).collect();
        let ik_file = work.join(format!("{}_ik.mot", t.name));
        write_sto(&run.coordinates_table(model), &ik_file, 8)?;
        let mut summary = TrialSummary {
            name: t.name.clone(),
            exercise: t.exercise.clone(),
            frames: run.frames.len(),
            markers: run.markers.len(),
            marker_rms_mean_mm: 1e3 * rms.iter().sum::<f64>() / rms.len().max(1) as f64,
            marker_rms_max_mm: 1e3 * rms.iter().copied().fold(0.0, f64::max),
            unconverged_frames: run.unconverged().len(),
            has_emg: t.emg.is_some(),
            ..TrialSummary::default()
        };
        let mut entry = toml::Table::new();
        entry.insert("name".into(), t.name.clone().into());
        if let Some(e) = &t.exercise {
            entry.insert("exercise".into(), e.clone().into());
        }
        entry.insert("ik".into(), ik_file.display().to_string().into());
        let loads = match (&t.external_loads, &t.force_plates) {
            (Some(x), _) => Some(at(x)),
            (None, Some(c3d)) => {
                let c3d = at(c3d);
                let gr = ground_reactions_from_c3d(&c3d, &session.plates)
                    .map_err(|e| field(file, &origin, e.to_string()))?;
                let (a, b) = (gr.time[0], gr.time[gr.time.len() - 1]);
                let (c, d) = (run.time[0], run.time[run.time.len() - 1]);
                if c < a - 1e-6 || d > b + 1e-6 {
                    return Err(field(
                        file,
                        &format!("{origin}: force_plates"),
                        format!(
                            "{} covers [{a}, {b}] s, but the trial's kinematics span [{c}, {d}] s: expected plates recorded with the markers",
                            c3d.display()
                        ),
                    ));
                }
                let q: Vec<Vec<f64>> = run.frames.iter().map(|f| f.q.clone()).collect();
                let feet = feet_from_kinematics(model, &run.time, &q, &session.plates.output_axes)
                    .map_err(|e| field(file, &origin, e.to_string()))?;
                let assignment =
                    assign_stances(&gr, &feet).map_err(|e| field(file, &origin, e.to_string()))?;
                let output = grf_per_foot(&gr, &assignment)
                    .map_err(|e| field(file, &origin, e.to_string()))?;
                let (mot, xml) = (
                    work.join(format!("{}_grf.mot", t.name)),
                    work.join(format!("{}_grf.xml", t.name)),
                );
                write_grf(&output, &mot, &xml)?;
                summary.plate_stances = assignment
                    .to_string()
                    .lines()
                    .map(str::to_string)
                    .chain(gr.notes.iter().cloned())
                    .collect();
                Some(xml)
            }
            (None, None) => None,
        };
        if let Some(x) = loads {
            // Inverse dynamics on the scaled model: the residuals say whether the motion and
            // the measured reactions agree.
            let files = TrialFiles {
                name: t.name.clone(),
                model: model_file.clone(),
                coordinates: ik_file.clone(),
                external_loads: Some(x.clone()),
                lowpass_hz: 6.0,
                results_directory: work.to_path_buf(),
                precision: 8,
                ..TrialFiles::default()
            };
            let trial = files
                .load()
                .map_err(|e| field(file, &origin, e.to_string()))?;
            let id_table =
                tools::inverse_dynamics(&trial).map_err(|e| field(file, &origin, e.to_string()))?;
            let (fr, mr) = residual_ratios(&trial, &id_table, pelvis_height_m);
            summary.residual_force_ratio = fr;
            summary.residual_moment_ratio = mr;
            let id_file = work.join(format!("{}_id.sto", t.name));
            entry.insert("id".into(), id_file.display().to_string().into());
            entry.insert("external_loads".into(), x.display().to_string().into());
            write_sto(&id_table, &id_file, 8)?;
        }
        if let Some((e, channels, processed)) = emg_files.get(&t.name) {
            entry.insert("emg".into(), e.display().to_string().into());
            summary.emg_channels = channels.clone();
            summary.emg_processed = *processed;
        }
        trials_toml.push(toml::Value::Table(entry));
        trials.push(summary);
    }
    doc.insert("model".into(), model_file.display().to_string().into());
    doc.insert("trial".into(), toml::Value::Array(trials_toml));
    let subject_file = work.join("subject.toml");
    let subject_text = format!(
        "# Written by kneeplan from the session {}: do not edit, edit the session.\n{}",
        file.display(),
        toml::to_string(&doc).map_err(|e| io(&subject_file, e))?
    );
    write_atomic(&subject_file, subject_text.as_bytes())?;
    let summary = SessionSummary {
        file: std::fs::canonicalize(file).unwrap_or_else(|_| file.to_path_buf()),
        subject_file: subject_file.clone(),
        model: model_file.clone(),
        scale_factors: outcome
            .factors
            .iter()
            .filter(|(b, _)| model.body_id(b).is_some_and(|i| i.index() > 0))
            .map(|(b, f)| (b.clone(), [f.x, f.y, f.z]))
            .collect(),
        static_marker_rms_mm: 1e3 * placed.pose.frames[0].rms_error(),
        pelvis_height_m,
        trials,
        reused: false,
    };
    write_atomic(
        &summary_file,
        serde_json::to_string_pretty(&summary)
            .map_err(|e| io(&summary_file, e))?
            .as_bytes(),
    )?;
    write_atomic(&key_file, key.as_bytes())?;
    Ok(summary)
}

/// Each trial's EMG as the plan reads it: envelopes named by channel. A trial whose EMG is raw
/// (`emg_raw`, or a `.c3d`'s analog channels) is processed as `kneeplan ms emg` does
/// (band-pass 30–450 Hz, full-wave rectification, 6 Hz low-pass: [`msfe::ms::emg`]'s
/// defaults), the raw trials together normalised to each channel's peak over them (CEINMS's
/// normalisation without MVC trials); labels are renamed by `emg_channels`. Processed files
/// are written to `work` as `{trial}_emg.sto`; others are used where they are. Per trial name:
/// the file, its channels, and whether it was processed.
#[allow(clippy::type_complexity)]
fn process_emg(
    file: &Path,
    trials: &[SessionTrial],
    at: &dyn Fn(&Path) -> PathBuf,
    work: &Path,
) -> Result<std::collections::BTreeMap<String, (PathBuf, Vec<String>, bool)>> {
    use msfe::ms::emg::{envelopes, normalise, EmgProcessing};
    let mut out = std::collections::BTreeMap::new();
    let mut raw: Vec<(String, msfe::io::sto::Table)> = Vec::new();
    for t in trials {
        let Some(e) = &t.emg else { continue };
        let origin = format!("session.trial '{}': emg", t.name);
        let path = at(e);
        let is_raw = t.emg_raw || is_c3d(e);
        if !is_raw && t.emg_channels.is_empty() {
            let table = msfe::io::sto::read_table(&path)?;
            out.insert(t.name.clone(), (path, table.labels.clone(), false));
            continue;
        }
        let mut table = if is_c3d(e) {
            msfe::io::c3d::read_c3d_analog(&path)?
        } else {
            msfe::io::sto::read_table(&path)?
        };
        if !t.emg_channels.is_empty() {
            let mut kept = msfe::io::sto::Table::new("EMG", Vec::new());
            kept.time = table.time.clone();
            kept.path = table.path.clone();
            for (label, channel) in &t.emg_channels {
                let c = table.column_index(label).ok_or_else(|| {
                    field(
                        file,
                        &format!("session.trial '{}': emg_channels", t.name),
                        format!(
                            "{} has no column '{label}' (it has {})",
                            path.display(),
                            table.labels.join(", ")
                        ),
                    )
                })?;
                kept.labels.push(channel.clone());
                kept.columns.push(std::mem::take(&mut table.columns[c]));
            }
            table = kept;
        }
        if is_raw {
            let env = envelopes(&table, &EmgProcessing::default())
                .map_err(|e| field(file, &origin, e.to_string()))?;
            raw.push((t.name.clone(), env));
        } else {
            let p = work.join(format!("{}_emg.sto", t.name));
            write_sto(&table, &p, 8)?;
            out.insert(t.name.clone(), (p, table.labels.clone(), false));
        }
    }
    if !raw.is_empty() {
        let mut tables: Vec<msfe::io::sto::Table> = raw.iter().map(|(_, t)| t.clone()).collect();
        normalise(&mut tables, None)
            .map_err(|e| field(file, "session.trial emg", e.to_string()))?;
        for ((name, _), mut t) in raw.into_iter().zip(tables) {
            t.name = format!("{name} EMG envelopes");
            let p = work.join(format!("{name}_emg.sto"));
            write_sto(&t, &p, 8)?;
            out.insert(name, (p, t.labels.clone(), true));
        }
    }
    Ok(out)
}

fn is_c3d(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("c3d"))
}

/// The feet of `model` over the frames of a motion (`q` per time, the model's coordinates),
/// as heel-to-toe points in the lab frame, for assigning force-plate stances from the
/// kinematics. A foot is `calcn_r` (`r`) or `calcn_l` (`l`), the body OpenSim's gait models
/// apply ground reactions to; its heel is that body's origin and its toe the origin of
/// `toes_r`/`toes_l`, or, where the foot is one body, the point twice as far from the heel
/// as the foot's centre of mass (which lies near the middle of the heel–toe line: 44 % in de
/// Leva 1996). Positions in the model's ground are taken back to the lab through `axes`.
pub fn feet_from_kinematics(
    model: &Model,
    time: &[f64],
    q: &[Vec<f64>],
    axes: &OutputAxes,
) -> Result<Vec<Foot>> {
    let to_lab = axes.matrix().transpose();
    let kin = Kinematics::new(model);
    let mut feet = Vec::new();
    for side in ["r", "l"] {
        let Some(heel) = model.body_id(&format!("calcn_{side}")) else {
            continue;
        };
        let (toe_body, toe_point) = match model.body_id(&format!("toes_{side}")) {
            Some(t) => (t, nalgebra::Vector3::zeros()),
            None => (heel, 2.0 * model.bodies[heel.index()].mass_center),
        };
        let mut points = [heel, toe_body].map(|_| Vec::with_capacity(time.len()));
        let mut poses = Vec::new();
        for qk in q {
            kin.body_poses(model, qk, &mut poses);
            let h = poses[heel.index()].p;
            let t = poses[toe_body.index()].point(&toe_point);
            points[0].push(Some(to_lab * h));
            points[1].push(Some(to_lab * t));
        }
        let [h, t] = points;
        feet.push(Foot {
            name: side.to_string(),
            body: format!("calcn_{side}"),
            points: vec![
                PointTrajectory {
                    name: "heel".into(),
                    time: time.to_vec(),
                    position_m: h,
                },
                PointTrajectory {
                    name: "toe".into(),
                    time: time.to_vec(),
                    position_m: t,
                },
            ],
        });
    }
    if feet.is_empty() {
        return Err(PlannerError::Invalid(format!(
            "model '{}' has neither calcn_r nor calcn_l: no foot to give the force plates' loads to",
            model.name
        )));
    }
    Ok(feet)
}

/// Peak residual force over peak net external force, and peak residual moment over
/// (lever × that force): the pelvis's six generalized forces are the residuals.
fn residual_ratios(trial: &tools::Trial, id: &Table, lever_m: f64) -> (Option<f64>, Option<f64>) {
    let peak = |labels: &[&str]| -> Option<f64> {
        let cols: Vec<&[f64]> = labels.iter().filter_map(|l| id.column(l).ok()).collect();
        if cols.len() != labels.len() {
            return None;
        }
        Some(
            (0..id.nrows())
                .map(|r| cols.iter().map(|c| c[r] * c[r]).sum::<f64>().sqrt())
                .fold(0.0, f64::max),
        )
    };
    let f_res = peak(&["pelvis_tx_force", "pelvis_ty_force", "pelvis_tz_force"]);
    let m_res = peak(&[
        "pelvis_tilt_moment",
        "pelvis_list_moment",
        "pelvis_rotation_moment",
    ]);
    let ext = trial.external_loads.as_ref().map(|e| {
        let mut best: f64 = 0.0;
        for r in 0..e.data.nrows() {
            let t = e.data.time[r];
            if t < trial.t0 - 1e-9 || t > trial.t1 + 1e-9 {
                continue;
            }
            let mut total = nalgebra::Vector3::zeros();
            for k in 0..e.forces.len() {
                if let Some(f) = e.sample(k, t).force {
                    total += nalgebra::Vector3::from(f);
                }
            }
            best = best.max(total.norm());
        }
        best
    });
    match ext {
        Some(fx) if fx > 0.0 => (
            f_res.map(|f| f / fx),
            m_res.map(|m| m / (lever_m * fx)).filter(|x| x.is_finite()),
        ),
        _ => (None, None),
    }
}
