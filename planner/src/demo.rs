//! The main job on the embedded default: static optimisation of a seated knee extension on
//! kneeplan's generic knee model, with an HTML report.

use std::fmt::Write as _;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, Result};
use msfe::io::osim::parse_osim;
use msfe::io::sto::{write_atomic, write_sto, Table};
use msfe::ms::static_optimization::SoSettings;
use msfe::ms::tools::{self, Trial};

/// kneeplan's own generic knee model (authored for the project, not reference data).
pub const GENERIC_KNEE: &str = include_str!("../data/generic_knee.osim");

/// Knee angle of a slow seated extension over `period` seconds: 0 (shank hanging, 90° of
/// flexion) → 90° (knee straight) → 0.
fn extension_motion(period: f64, n: usize) -> Table {
    let mut t = Table::new("seated_knee_extension", vec!["knee_angle".into()]);
    t.in_degrees = true;
    for i in 0..n {
        let time = period * i as f64 / (n - 1) as f64;
        let s = (std::f64::consts::TAU * time / period).cos();
        t.push_row(time, &[45.0 - 45.0 * s]);
    }
    t
}

fn svg_lines(title: &str, time: &[f64], series: &[(String, Vec<f64>)], unit: &str) -> String {
    let (w, h, m) = (640.0, 260.0, 48.0);
    let ymax = series
        .iter()
        .flat_map(|(_, v)| v.iter())
        .fold(0.0f64, |a, b| a.max(b.abs()))
        .max(1e-9);
    let t0 = time[0];
    let t1 = time[time.len() - 1];
    let x = |t: f64| m + (w - 2.0 * m) * (t - t0) / (t1 - t0);
    let y = |v: f64| h - m - (h - 2.0 * m) * v / ymax;
    let colours = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e"];
    let mut s = format!("<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}'><text x='{m}' y='20' font-size='14'>{title}</text>");
    let _ = write!(
        s,
        "<line x1='{m}' y1='{}' x2='{}' y2='{}' stroke='black'/>",
        h - m,
        w - m,
        h - m
    );
    let _ = write!(
        s,
        "<line x1='{m}' y1='{m}' x2='{m}' y2='{}' stroke='black'/>",
        h - m
    );
    let _ = write!(
        s,
        "<text x='4' y='{}' font-size='11'>{ymax:.3} {unit}</text>",
        m + 4.0
    );
    let _ = write!(
        s,
        "<text x='{}' y='{}' font-size='11'>time {t1:.1} s</text>",
        w - m - 60.0,
        h - m + 16.0
    );
    for (k, (name, v)) in series.iter().enumerate() {
        let c = colours[k % colours.len()];
        let pts: Vec<String> = time
            .iter()
            .zip(v)
            .map(|(t, v)| format!("{:.1},{:.1}", x(*t), y(*v)))
            .collect();
        let _ = write!(
            s,
            "<polyline fill='none' stroke='{c}' stroke-width='1.5' points='{}'/>",
            pts.join(" ")
        );
        let _ = write!(
            s,
            "<text x='{}' y='{}' font-size='11' fill='{c}'>{name}</text>",
            w - m + 4.0 - 120.0,
            m + 14.0 * k as f64
        );
    }
    s.push_str("</svg>");
    s
}

pub fn run(out: &Path, json: bool) -> Result<ExitCode> {
    let model = parse_osim(Path::new("generic_knee.osim (embedded)"), GENERIC_KNEE)
        .context("embedded generic model")?;
    let coordinates = extension_motion(4.0, 201);
    let trial = Trial {
        name: "generic_knee_extension".into(),
        model,
        coordinates,
        external_loads: None,
        t0: 0.0,
        t1: 4.0,
        lowpass_hz: -1.0,
        results_directory: out.to_path_buf(),
        precision: 8,
    };
    let run = tools::static_optimization(&trial, &SoSettings::default(), 1)?;
    write_sto(
        &run.force,
        &out.join("generic_knee_extension_StaticOptimization_force.sto"),
        8,
    )?;
    write_sto(
        &run.activation,
        &out.join("generic_knee_extension_StaticOptimization_activation.sto"),
        8,
    )?;
    let n = trial.model.muscles.len();
    let series = |t: &Table| -> Vec<(String, Vec<f64>)> {
        (0..n)
            .map(|i| (t.labels[i].clone(), t.columns[i].clone()))
            .collect()
    };
    let peak: Vec<(String, f64)> = (0..n)
        .map(|i| {
            (
                run.force.labels[i].clone(),
                run.force.columns[i].iter().fold(0.0f64, |a, b| a.max(*b)),
            )
        })
        .collect();
    let failures = run.failures();
    let mut html = String::from("<!DOCTYPE html><html><head><meta charset='utf-8'><title>kneeplan demo</title></head><body style='font-family:sans-serif;max-width:760px'>");
    let _ = write!(
        html,
        "<h1>kneeplan: seated knee extension</h1><p>Static optimisation (Σ a², Millard 2012 muscles, rigid-tendon force–length–velocity) on kneeplan's embedded generic knee model, {} frames, {} did not converge.</p>",
        run.frames.len(),
        failures.len()
    );
    html.push_str(&svg_lines(
        "Muscle activation",
        &run.activation.time,
        &series(&run.activation),
        "",
    ));
    html.push_str(&svg_lines(
        "Muscle force",
        &run.force.time,
        &series(&run.force),
        "N",
    ));
    html.push_str("<h2>Peak forces</h2><table border='1' cellpadding='4'><tr><th>muscle</th><th>peak force [N]</th></tr>");
    for (m, f) in &peak {
        let _ = write!(html, "<tr><td>{m}</td><td>{f:.1}</td></tr>");
    }
    let _ = write!(html, "</table><p>kneeplan {} · inputs: embedded generic_knee.osim, knee flexion 90° → 0° → 90° over 4 s (knee_angle 0 = shank hanging).</p></body></html>", env!("CARGO_PKG_VERSION"));
    write_atomic(&out.join("report.html"), html.as_bytes())?;
    if json {
        crate::say!(
            "{}",
            serde_json::json!({"report": out.join("report.html").display().to_string(), "frames": run.frames.len(), "failed_frames": failures.len(), "peak_force_n": peak.iter().map(|(m, f)| (m.clone(), *f)).collect::<std::collections::BTreeMap<_, _>>()})
        );
    } else {
        crate::say!("wrote {}", out.join("report.html").display());
    }
    Ok(if failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
}
