//! A lab session's kinematics and kinetics: `kneeplan ms scale` and `kneeplan ms ik`
//! (OpenSim's ScaleTool and InverseKinematicsTool from their setup files, or the same
//! settings as flags) and `kneeplan ms grf` (C3D force plates to an OpenSim ground reaction
//! file).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use msfe::io::c3d::read_c3d_markers;
use msfe::io::force_plates::{
    assign_stances_to_markers, grf_per_foot, grf_per_plate, ground_reactions_from_c3d, write_grf,
    FootMarkers, GrfSettings,
};
use msfe::io::markers::read_markers;
use msfe::io::osim::read_osim;
use msfe::io::setup::{read_inverse_kinematics_setup, read_scale_setup, IkTaskSet};
use msfe::io::sto::{read_sto, write_atomic, write_sto};
use msfe::ms::inverse_kinematics::IkSettings;
use msfe::ms::scale_tool::{output_path, scale_set_xml};
use msfe::ms::tools;

#[derive(Subcommand)]
pub enum KinematicsVerb {
    /// Ground reactions from a C3D's force plates: forces, centres of pressure and free
    /// moments in the lab frame, low-pass filtered and thresholded, each stance given to the
    /// foot whose markers are nearest its centre of pressure; writes an OpenSim `_grf.mot` and
    /// its ExternalLoads file.
    #[command(after_help = "Example:
  kneeplan ms grf walk.c3d --right-markers R_FCC,R_FM1,R_FM5 --left-markers L_FCC,L_FM1,L_FM5 \\
      --axes x,z,-y --out grf/")]
    Grf {
        /// The C3D file.
        c3d: PathBuf,
        /// Low-pass cut-off [Hz] (zero-lag 4th-order Butterworth); 0 for none.
        #[arg(long, default_value_t = 15.0)]
        cutoff_hz: f64,
        /// Vertical force below which a plate is unloaded [N].
        #[arg(long, default_value_t = 20.0)]
        threshold_n: f64,
        /// The written axes as signed lab axes (`x,z,-y` turns a Z-up lab into OpenSim's Y-up).
        #[arg(long, default_value = "x,y,z")]
        axes: String,
        /// Heel and toe markers of the right foot (per-foot files; else one force per plate).
        #[arg(long, value_delimiter = ',')]
        right_markers: Vec<String>,
        /// Heel and toe markers of the left foot.
        #[arg(long, value_delimiter = ',')]
        left_markers: Vec<String>,
        /// Bodies the feet's forces apply to.
        #[arg(long, default_value = "calcn_r")]
        right_body: String,
        #[arg(long, default_value = "calcn_l")]
        left_body: String,
        /// Output folder (default: beside the C3D).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Scale a generic model to a subject (OpenSim ScaleTool): measurement-based and manual
    /// scale factors, masses to the subject's, then marker placement on the static trial.
    /// Writes the scaled model, the applied scale set, the marker-placed model and the
    /// static pose under the setup's file names.
    #[command(after_help = "Example:
  kneeplan ms scale --setup subject01_Setup_Scale.xml --out scaled/")]
    Scale {
        /// A ScaleTool setup file.
        #[arg(long)]
        setup: PathBuf,
        /// Output folder (default: where the setup puts its files).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Inverse kinematics: coordinates that best fit the measured markers, frame by frame
    /// (OpenSim InverseKinematicsTool; writes the .mot and the marker errors per frame).
    #[command(after_help = "Examples:
  kneeplan ms ik --setup subject01_Setup_IK.xml --out ik/
  kneeplan ms ik --model subject01_scaled.osim --markers walk1.trc --t0 0.4 --t1 1.6 --out ik/")]
    Ik {
        /// An InverseKinematicsTool setup file.
        #[arg(long)]
        setup: Option<PathBuf>,
        /// The model (overrides the setup's).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Marker trajectories, .trc or .c3d (overrides the setup's).
        #[arg(long)]
        markers: Option<PathBuf>,
        /// First time [s] (default: the setup's, or the data's start).
        #[arg(long, allow_negative_numbers = true)]
        t0: Option<f64>,
        /// Last time [s].
        #[arg(long, allow_negative_numbers = true)]
        t1: Option<f64>,
        /// Output folder (default: where the setup puts its files, or the current folder).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
}

pub fn run_cmd(verb: KinematicsVerb) -> Result<ExitCode> {
    match verb {
        KinematicsVerb::Scale { setup, out, json } => scale(&setup, out, json),
        KinematicsVerb::Grf {
            c3d,
            cutoff_hz,
            threshold_n,
            axes,
            right_markers,
            left_markers,
            right_body,
            left_body,
            out,
            json,
        } => {
            let settings = GrfSettings {
                cutoff_hz: (cutoff_hz > 0.0).then_some(cutoff_hz),
                threshold_n: Some(threshold_n),
                output_axes: axes.parse()?,
                ..GrfSettings::default()
            };
            let feet: Vec<FootMarkers> = [
                ("r", right_body, right_markers),
                ("l", left_body, left_markers),
            ]
            .into_iter()
            .filter(|(_, _, m)| !m.is_empty())
            .map(|(name, body, markers)| FootMarkers {
                name: name.into(),
                body,
                markers,
            })
            .collect();
            grf(&c3d, &settings, &feet, out, json)
        }
        KinematicsVerb::Ik {
            setup,
            model,
            markers,
            t0,
            t1,
            out,
            json,
        } => ik(setup, model, markers, (t0, t1), out, json),
    }
}

fn ik(
    setup: Option<PathBuf>,
    model: Option<PathBuf>,
    markers: Option<PathBuf>,
    window: (Option<f64>, Option<f64>),
    out: Option<PathBuf>,
    json: bool,
) -> Result<ExitCode> {
    let s = setup
        .as_deref()
        .map(read_inverse_kinematics_setup)
        .transpose()?;
    let model_file = model
        .or_else(|| s.as_ref().map(|s| s.model_file.clone()))
        .context("ms ik needs --model or a --setup that names one")?;
    let marker_file = markers
        .or_else(|| s.as_ref().map(|s| s.marker_file.clone()))
        .context("ms ik needs --markers or a --setup that names a marker file")?;
    let range = s
        .as_ref()
        .map(|s| s.time_range)
        .unwrap_or([f64::NEG_INFINITY, f64::INFINITY]);
    let (t0, t1) = (window.0.unwrap_or(range[0]), window.1.unwrap_or(range[1]));
    if t0 > t1 {
        bail!("--t0 {t0} s lies after --t1 {t1} s");
    }
    let (m, data) = rayon::join(|| read_osim(&model_file), || read_markers(&marker_file));
    let (m, data) = (m?, data?);
    if m.markers.is_empty() {
        bail!(
            "{}: the model has no markers (a MarkerSet is needed for inverse kinematics)",
            model_file.display()
        );
    }
    let coordinates = s
        .as_ref()
        .and_then(|s| s.coordinate_file.as_deref())
        .map(read_sto)
        .transpose()?;
    let tasks = s
        .as_ref()
        .map(|s| s.tasks.clone())
        .unwrap_or_else(IkTaskSet::default);
    let run = tools::inverse_kinematics(
        &m,
        &data,
        &tasks,
        coordinates.as_ref(),
        (t0, t1),
        IkSettings::default(),
    )?;
    let motion = output_path(
        out.as_deref(),
        &s.as_ref()
            .map(|s| s.output_motion_file.clone())
            .unwrap_or_else(|| PathBuf::from("ik.mot")),
    );
    let name = s.as_ref().map(|s| s.name.as_str()).unwrap_or("ik");
    let errors = match (&out, &s) {
        (Some(d), _) => d.join(format!("{name}_ik_marker_errors.sto")),
        (None, Some(s)) => s
            .results_directory
            .join(format!("{name}_ik_marker_errors.sto")),
        (None, None) => PathBuf::from(format!("{name}_ik_marker_errors.sto")),
    };
    write_sto(&run.coordinates_table(&m), &motion, 8)?;
    if s.as_ref().is_none_or(|s| s.report_errors) {
        write_sto(&run.errors_table(), &errors, 8)?;
    }
    let unconverged = run.unconverged();
    let rms: Vec<f64> = run.frames.iter().map(|f| f.rms_error()).collect();
    let worst = rms.iter().copied().fold(0.0, f64::max);
    let mean = rms.iter().sum::<f64>() / rms.len().max(1) as f64;
    if json {
        let v = serde_json::json!({
            "motion": motion.display().to_string(),
            "marker_errors": errors.display().to_string(),
            "frames": run.frames.len(),
            "markers": run.markers,
            "mean_rms_m": mean,
            "max_rms_m": worst,
            "iterations": run.frames.iter().map(|f| f.iterations).sum::<usize>(),
            "unconverged_times": unconverged,
        });
        say!("{v}");
    } else {
        say!(
            "inverse kinematics: {} frames, {} markers, marker RMS mean {:.1} mm, worst {:.1} mm",
            run.frames.len(),
            run.markers.len(),
            1e3 * mean,
            1e3 * worst
        );
        say!("wrote {}", motion.display());
    }
    for t in &unconverged {
        eprintln!("inverse kinematics did not converge at t = {t} s");
    }
    Ok(if unconverged.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
}

fn scale(setup: &Path, out: Option<PathBuf>, json: bool) -> Result<ExitCode> {
    let s = read_scale_setup(setup)?;
    let outcome = msfe::ms::scale_tool::scale(&s)?;
    let out = out.as_deref();
    // Everything is computed before anything is written.
    let mut files: Vec<(PathBuf, Vec<u8>)> = Vec::new();
    if let Some(sc) = s.scaler.as_ref().filter(|x| x.apply) {
        if let Some(p) = &sc.output_model_file {
            files.push((
                output_path(out, p),
                outcome.scaled.text.clone().into_bytes(),
            ));
        }
        if let Some(p) = &sc.output_scale_file {
            files.push((
                output_path(out, p),
                scale_set_xml(&outcome.factors).into_bytes(),
            ));
        }
    }
    if let (Some(pl), Some(placed)) = (s.placer.as_ref(), outcome.placement.as_ref()) {
        if let Some(p) = &pl.output_model_file {
            files.push((output_path(out, p), placed.model.text.clone().into_bytes()));
        }
        if let Some(p) = &pl.output_motion_file {
            let mut t = placed.pose.coordinates_table(&placed.model.model);
            t.name = "static pose".into();
            files.push((
                output_path(out, p),
                msfe::io::sto::format_sto(&t, 8).into_bytes(),
            ));
        }
    }
    for (p, bytes) in &files {
        write_atomic(p, bytes)?;
    }
    let static_rms = outcome
        .placement
        .as_ref()
        .and_then(|p| p.pose.frames.first())
        .map(|f| f.rms_error());
    if json {
        let v = serde_json::json!({
            "factors": outcome.factors.iter().map(|(b, f)| serde_json::json!({"body": b, "scales": [f.x, f.y, f.z]})).collect::<Vec<_>>(),
            "measurements": outcome.measurements.iter().map(|m| serde_json::json!({
                "name": m.name, "factor": m.factor,
                "pairs": m.pairs.iter().map(|(a, b, dm, de)| serde_json::json!({"markers": [a, b], "model_m": dm, "experimental_m": de})).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
            "static_marker_rms_m": static_rms,
            "markers_moved": outcome.placement.as_ref().map(|p| p.moved.len()),
            "written": files.iter().map(|(p, _)| p.display().to_string()).collect::<Vec<_>>(),
        });
        say!("{v}");
    } else {
        for m in &outcome.measurements {
            say!("measurement {:<12} factor {:.5}", m.name, m.factor);
        }
        if let Some(r) = static_rms {
            say!("static pose: marker RMS {:.1} mm before placement", 1e3 * r);
        }
        for (p, _) in &files {
            say!("wrote {}", p.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn grf(
    c3d: &Path,
    settings: &GrfSettings,
    feet: &[FootMarkers],
    out: Option<PathBuf>,
    json: bool,
) -> Result<ExitCode> {
    let gr = ground_reactions_from_c3d(c3d, settings)?;
    let (output, assignment) = if feet.is_empty() {
        let bodies: Vec<String> = (1..=gr.plates.len()).map(|k| format!("plate{k}")).collect();
        (grf_per_plate(&gr, &bodies)?, None)
    } else {
        let markers = read_c3d_markers(c3d)?;
        let a = assign_stances_to_markers(&gr, &markers, feet)?;
        (grf_per_foot(&gr, &a)?, Some(a))
    };
    let stem = c3d
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("trial")
        .to_string();
    let dir = out.unwrap_or_else(|| c3d.parent().unwrap_or(Path::new(".")).to_path_buf());
    let (mot, xml) = (
        dir.join(format!("{stem}_grf.mot")),
        dir.join(format!("{stem}_grf.xml")),
    );
    write_grf(&output, &mot, &xml)?;
    if json {
        let v = serde_json::json!({
            "plates": gr.plates.len(),
            "stances": gr.stances.len(),
            "assignment": assignment.as_ref().map(|a| a.to_string()),
            "notes": gr.notes,
            "written": [mot.display().to_string(), xml.display().to_string()],
        });
        say!("{v}");
    } else {
        say!("{} plates, {} stances", gr.plates.len(), gr.stances.len());
        if let Some(a) = &assignment {
            say!("{a}");
        }
        for n in &gr.notes {
            say!("note: {n}");
        }
        say!("wrote {}", mot.display());
        say!("wrote {}", xml.display());
    }
    Ok(ExitCode::SUCCESS)
}
