//! `kneeplan fe verify` and `kneeplan fe convergence`: the biphasic finite element solver
//! against analytic solutions and FEBio, and the mesh convergence of the planner's knee
//! cartilage sub-model.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{anyhow, bail, Result};
use clap::Subcommand;
use msfe::fe::metrics::TISSUE_METRICS;
use msfe::fe::verification::{
    convergence_study, problem_names, run_problem, Verification, CONVERGENCE_CASES,
    FEBIO_UC_BLOCK_WALL_S,
};

#[derive(Subcommand)]
pub enum FeVerb {
    /// Run the verification problems (patch tests, confined and unconfined compression,
    /// consolidation, FEBio comparisons): name, relative error, bound, passed. Exit code 1
    /// if any fails.
    #[command(after_help = "Example:
  kneeplan fe verify --quick
  kneeplan fe verify --json > verification.json
  kneeplan fe verify --only confined")]
    Verify {
        /// Leave out the large FEBio block (18k equations, about a minute).
        #[arg(long)]
        quick: bool,
        /// Only the problems whose name contains this.
        #[arg(long)]
        only: Option<String>,
        /// Print `{"problems": [{"name", "error", "bound", "passed"}]}`.
        #[arg(long)]
        json: bool,
    },
    /// Mesh and time-step convergence of confined compression against Mow et al. 1980; with
    /// `--knee`, the planner's knee cartilage sub-model at several meshes: the regional peaks
    /// of one evaluation at each mesh against the finest.
    #[command(after_help = "Examples:
  kneeplan fe convergence
  kneeplan fe convergence --json
  kneeplan fe convergence --knee
  kneeplan fe convergence --knee --subject patient.toml --exercise double_leg_squat \\
      --meshes 300x2,1200x3,4800x4 --json")]
    Convergence(ConvergenceArgs),
    /// The tibial and femoral cartilage (and, with `--structures`, the menisci) of an atlas
    /// entry through the cycle of a knee stage run (`kneeplan knee simulate`): Kuopio FRPVE
    /// cartilage and FRPE menisci, the contact pressure as traction, sealed where loaded and
    /// draining elsewhere; fields as `.vtu`, regional peaks as CSV and JSON.
    Run(crate::fe_run_cmd::RunArgs),
}

fn bar(len: u64, json: bool) -> indicatif::ProgressBar {
    if json {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} {msg} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

pub fn run_cmd(verb: FeVerb) -> Result<ExitCode> {
    match verb {
        FeVerb::Verify { quick, only, json } => verify(quick, only.as_deref(), json),
        FeVerb::Convergence(args) if args.knee => knee_convergence(&args),
        FeVerb::Convergence(args) => convergence(args.json),
        FeVerb::Run(args) => crate::fe_run_cmd::run(args),
    }
}

fn verify(quick: bool, only: Option<&str>, json: bool) -> Result<ExitCode> {
    let names: Vec<&str> = problem_names(quick)
        .into_iter()
        .filter(|n| only.is_none_or(|o| n.contains(o)))
        .collect();
    if names.is_empty() {
        anyhow::bail!(
            "no verification problem matches {:?} (known: {})",
            only.unwrap_or(""),
            problem_names(false).join(", ")
        );
    }
    // Per problem, 1000 ticks over its simulated time.
    let pb = bar(1000 * names.len() as u64, json);
    let mut results: Vec<Verification> = Vec::new();
    let mut rows = Vec::new();
    for (i, name) in names.iter().enumerate() {
        pb.set_message(name.to_string());
        let base = 1000 * i as u64;
        let o = run_problem(name, &mut |f| pb.set_position(base + (1000.0 * f) as u64))?;
        pb.set_position(base + 1000);
        rows.push((
            o.result.clone(),
            o.wall_s,
            o.summary.clone(),
            o.detail.clone(),
        ));
        results.push(o.result);
    }
    pb.finish_and_clear();
    let failed = results.iter().filter(|r| !r.passed).count();
    if json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            problems: &'a [Verification],
        }
        say!("{}", serde_json::to_string(&Out { problems: &results })?);
    } else {
        say!(
            "{:<48} {:>10} {:>9} {:>6} {:>8} {:>7} {:>6}",
            "problem",
            "error",
            "bound",
            "passed",
            "wall [s]",
            "eqs",
            "steps"
        );
        for (r, wall, s, _) in &rows {
            say!(
                "{:<48} {:>10.3e} {:>9.1e} {:>6} {:>8.2} {:>7} {:>6}",
                r.name,
                r.error,
                r.bound,
                if r.passed { "yes" } else { "NO" },
                wall,
                s.equations,
                s.steps
            );
        }
        say!("");
        for (r, wall, s, detail) in &rows {
            say!("{}: {}", r.name, detail);
            if r.name == "unconfined-block-febio" {
                say!(
                    "  wall {wall:.1} s (FEBio 4.11: {FEBIO_UC_BLOCK_WALL_S} s, {:.1} times as long); \
                     {} factorisations in {:.1} s, solves {:.1} s, assembly {:.1} s, {} Newton \
                     iterations, {} Krylov, {} steps retried with LU",
                    FEBIO_UC_BLOCK_WALL_S / wall,
                    s.factorisations,
                    s.factorisation_s,
                    s.solve_s,
                    s.assembly_s,
                    s.iterations,
                    s.krylov_iterations,
                    s.lu_fallbacks
                );
            }
        }
        say!(
            "{} of {} problems passed",
            results.len() - failed,
            results.len()
        );
    }
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn convergence(json: bool) -> Result<ExitCode> {
    let pb = bar(CONVERGENCE_CASES.len() as u64, json);
    let mut rows = Vec::new();
    for case in CONVERGENCE_CASES {
        rows.extend(convergence_study(&[case])?);
        pb.inc(1);
    }
    pb.finish_and_clear();
    if json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            rows: &'a [msfe::fe::verification::ConvergenceRow],
        }
        say!("{}", serde_json::to_string(&Out { rows: &rows })?);
    } else {
        say!("confined ramp relaxation, 0.1 % strain, against Mow et al. 1980");
        say!(
            "{:>8} {:>7} {:>14} {:>12} {:>9}",
            "elements",
            "dt [s]",
            "history error",
            "peak error",
            "wall [s]"
        );
        for r in &rows {
            say!(
                "{:>8} {:>7} {:>14.3e} {:>12.3e} {:>9.2}",
                r.elements,
                r.dt,
                r.error,
                r.peak_error,
                r.wall_s
            );
        }
        say!(
            "history error: max |F - F_a| over the history / peak F_a (set by the first steps \
             after the ramp's kinks, where F ~ sqrt(t): it falls as sqrt(dt)); peak error: at t = 100 s"
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `fe convergence`.
#[derive(clap::Args)]
pub struct ConvergenceArgs {
    /// The knee study: one evaluation of the planner (its settings, the template at its
    /// default dose) with the tissue stage repeated at each of `--meshes`.
    #[arg(long)]
    pub knee: bool,
    /// The subject file (TOML). Default: the embedded default subject.
    #[arg(long, requires = "knee")]
    pub subject: Option<PathBuf>,
    /// The exercise template (a library template or one of the subject's measured trials).
    #[arg(long, requires = "knee", default_value = "level_walking")]
    pub exercise: String,
    /// The meshes, `ELEMENTSxLAYERS` per cartilage, comma-separated; the one with the most
    /// equations is the reference.
    #[arg(
        long,
        requires = "knee",
        value_delimiter = ',',
        value_parser = parse_mesh,
        default_value = "300x2,600x2,1200x3,2400x4"
    )]
    pub meshes: Vec<KneeMesh>,
    /// The structures the tissue stage solves (default: the planner's, tibial and femoral
    /// cartilage; the menisci are `medial_meniscus`, `lateral_meniscus`).
    #[arg(long, requires = "knee", value_delimiter = ',')]
    pub structures: Vec<String>,
    #[arg(long)]
    pub json: bool,
}

/// One mesh of the knee study: elements wanted per cartilage and wedge layers through its
/// thickness (msfe::fe::knee::SubmodelSettings `elements`, `layers`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct KneeMesh {
    pub elements: usize,
    pub layers: usize,
}

impl std::fmt::Display for KneeMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.elements, self.layers)
    }
}

/// `ELEMENTSxLAYERS`, both positive integers, at least one surface triangle per layer.
fn parse_mesh(s: &str) -> std::result::Result<KneeMesh, String> {
    let expected = "expected ELEMENTSxLAYERS with positive integers, e.g. 300x2";
    let (e, l) = s
        .trim()
        .split_once('x')
        .ok_or_else(|| format!("'{s}': {expected}"))?;
    let int = |v: &str, what: &str| -> std::result::Result<usize, String> {
        match v.trim().parse::<usize>() {
            Ok(0) => Err(format!("'{s}': {what} must be at least 1 ({expected})")),
            Ok(n) => Ok(n),
            Err(_) => Err(format!(
                "'{s}': {what} '{v}' is not an integer ({expected})"
            )),
        }
    };
    let mesh = KneeMesh {
        elements: int(e, "ELEMENTS")?,
        layers: int(l, "LAYERS")?,
    };
    if mesh.elements < mesh.layers {
        return Err(format!(
            "'{s}': fewer elements than layers leaves no surface triangle ({expected})"
        ));
    }
    Ok(mesh)
}

/// Regional peaks below this fraction of a metric's largest regional peak on the reference
/// mesh are left out of the summary: such regions are off the contact (or at its edge), far
/// below any limit, and their relative difference divides by a value close to zero.
const NOISE_FLOOR_FRACTION: f64 = 0.05;

/// Tissue metrics of the plan, in the order of the table.
const KNEE_METRICS: [&str; 4] = [
    TISSUE_METRICS[0].name,
    TISSUE_METRICS[1].name,
    TISSUE_METRICS[2].name,
    TISSUE_METRICS[3].name,
];

/// Output of `fe convergence --knee --json` (`schema_version` 1).
///
/// * `subject`, `exercise`, `dose` (the template's default, resolved), `atlas_entry`.
/// * `settings`: the planner's evaluation settings (`EvaluationSettings::default()`); each
///   mesh replaces only `pipeline.fe.elements` and `pipeline.fe.layers`.
/// * `joint_s`: wall time of instantiation, muscle and knee stages, run once [s];
///   `knee_failed_frames`: knee frames that did not converge.
/// * `reference`: the mesh with the most equations, the one the others are compared with.
/// * `noise_floor_fraction` and `noise_floor`: metric → the value (the fraction times the
///   metric's largest regional peak on the reference) below which a pair is not summarised.
/// * `meshes[]`: `mesh` ("300x2"), `elements`, `layers`, `dofs` (equations of all
///   cartilages), `fe_wall_s`, `steps`, `step_cuts`, and over the pairs above the floor
///   `compared` (their number), `missing` (pairs whose peak this mesh lacks),
///   `max_abs_rel_diff`, `max_pair` ([region, metric]; null for the reference) and
///   `median_abs_rel_diff` (fractions; null when nothing is compared; the reference's are 0),
///   `max_abs_rel_diff_by_metric` (metric → the largest over its compared regions).
/// * `peaks[]`: per region and metric, `region`, `metric`, `above_floor`, `values` (the peak
///   95th percentile at each mesh, in the order of `meshes`, null where the mesh has no element
///   in the region) and `rel_diff` ((value − reference) / reference, signed, null where either
///   is missing or the reference is 0).
#[derive(serde::Serialize)]
struct KneeStudy {
    schema_version: u32,
    subject: String,
    exercise: String,
    dose: exercises::template::Dose,
    atlas_entry: String,
    settings: planner::evaluate::EvaluationSettings,
    joint_s: f64,
    knee_failed_frames: usize,
    reference: String,
    noise_floor_fraction: f64,
    noise_floor: BTreeMap<String, f64>,
    meshes: Vec<MeshSummary>,
    peaks: Vec<PeakRow>,
}

#[derive(serde::Serialize)]
struct MeshSummary {
    mesh: String,
    elements: usize,
    layers: usize,
    dofs: usize,
    fe_wall_s: f64,
    steps: usize,
    step_cuts: usize,
    compared: usize,
    missing: usize,
    max_abs_rel_diff: Option<f64>,
    max_pair: Option<[String; 2]>,
    median_abs_rel_diff: Option<f64>,
    max_abs_rel_diff_by_metric: BTreeMap<String, f64>,
}

#[derive(serde::Serialize)]
struct PeakRow {
    region: String,
    metric: String,
    above_floor: bool,
    values: Vec<Option<f64>>,
    rel_diff: Vec<Option<f64>>,
}

/// Per (region, plan metric), the peak over the cycle of the volume 95th percentile, as
/// `planner::evaluate::evaluate` takes it from the tissue stage.
fn regional_peaks(results: &[msfe::pipeline::TissueResult]) -> BTreeMap<(String, String), f64> {
    let mut out = BTreeMap::new();
    for r in results {
        for rr in r.results.regions.values() {
            for (region, qs) in &rr.regions {
                for (q, s) in qs {
                    let Some(name) = planner::evaluate::plan_metric(q) else {
                        continue;
                    };
                    let (peak, _) = s.peak_p95();
                    if peak.is_finite() {
                        out.insert((region.clone(), name.to_string()), peak);
                    }
                }
            }
        }
    }
    out
}

/// The median of `v` (not empty).
fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// `v` with four significant digits.
fn sig4(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (3 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    format!("{v:.decimals$}")
}

fn knee_convergence(args: &ConvergenceArgs) -> Result<ExitCode> {
    use msfe::pipeline::{tissue, StageStatus};
    use planner::evaluate::EvaluationSettings;
    use planner::subject_models::{
        default_subject, subject_knee, subject_models, subject_templates, KneeSource,
    };

    let meshes = &args.meshes;
    if meshes.len() < 2 {
        bail!("--meshes: expected at least two meshes to compare (e.g. 300x2,2400x4)");
    }
    for (i, m) in meshes.iter().enumerate() {
        if meshes[..i].contains(m) {
            bail!("--meshes: {m} is given twice (expected distinct meshes)");
        }
    }
    let names = exercises::library::names();
    let subject = match &args.subject {
        Some(p) => exercises::subject::Subject::load(p, &names)?,
        None => default_subject()?,
    };
    let templates = subject_templates(&subject, &[])?;
    let template = templates
        .iter()
        .find(|t| t.name == args.exercise)
        .ok_or_else(|| {
            anyhow!(
                "--exercise: no template '{}' (known: {})",
                args.exercise,
                templates
                    .iter()
                    .map(|t| t.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?;

    let pb = bar(meshes.len() as u64, args.json);
    pb.set_message("joint stages");
    let started = Instant::now();
    let (entry, _) = subject_knee(&subject, &KneeSource::Parametric, None)?;
    let models = subject_models(&subject, entry, None)?;
    let settings = EvaluationSettings::default();
    let dose = template.resolve_dose(&exercises::template::Dose::new())?;
    let joint = planner::evaluate::joint_stages(
        &models,
        template,
        &dose,
        &settings,
        &mut Default::default(),
    )
    .map_err(|e| anyhow!("joint stages of {}: {e}", template.name))?;
    let (p, knee) = (&joint.pipeline, &joint.knee);
    let joint_s = started.elapsed().as_secs_f64();

    let mut runs = Vec::new();
    for m in meshes {
        pb.set_message(format!("tissue stage at {m}"));
        let mut s = p.clone();
        if !args.structures.is_empty() {
            s.structures.clone_from(&args.structures);
        }
        s.fe.elements = m.elements;
        s.fe.layers = m.layers;
        let t = Instant::now();
        let run = tissue(&models.entry, &knee.pressures, &models.material, &s)
            .map_err(|e| anyhow!("tissue stage at mesh {m}: {e}"))?;
        if let StageStatus::Failed { what, at, status } = &run.status {
            bail!("tissue stage at mesh {m}: {what} did not converge at {at} ({status})");
        }
        let results = run.results;
        let wall = t.elapsed().as_secs_f64();
        runs.push((
            *m,
            results.iter().map(|r| r.dofs).sum::<usize>(),
            wall,
            results.iter().map(|r| r.results.run.steps).sum::<usize>(),
            results
                .iter()
                .map(|r| r.results.run.step_cuts)
                .sum::<usize>(),
            regional_peaks(&results),
        ));
        pb.inc(1);
    }
    pb.finish_and_clear();

    // The reference: the most equations (the first of equals).
    let reference = runs
        .iter()
        .enumerate()
        .max_by(|a, b| a.1 .1.cmp(&b.1 .1).then(b.0.cmp(&a.0)))
        .map_or(0, |(i, _)| i);
    let reference_peaks = &runs[reference].5;
    let mut noise_floor = BTreeMap::new();
    for metric in KNEE_METRICS {
        let largest = reference_peaks
            .iter()
            .filter(|((_, q), _)| q == metric)
            .map(|(_, v)| v.abs())
            .fold(0.0, f64::max);
        noise_floor.insert(metric.to_string(), NOISE_FLOOR_FRACTION * largest);
    }
    let mut keys: Vec<(String, String)> = runs
        .iter()
        .flat_map(|r| r.5.keys().cloned())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let order = |q: &str| {
        KNEE_METRICS
            .iter()
            .position(|m| *m == q)
            .unwrap_or(usize::MAX)
    };
    keys.sort_by(|a, b| a.0.cmp(&b.0).then(order(&a.1).cmp(&order(&b.1))));
    let peaks: Vec<PeakRow> = keys
        .into_iter()
        .map(|(region, metric)| {
            let key = (region.clone(), metric.clone());
            let values: Vec<Option<f64>> = runs.iter().map(|r| r.5.get(&key).copied()).collect();
            let reference_value = values[reference];
            let above_floor = reference_value
                .is_some_and(|v| v.abs() > noise_floor.get(&metric).copied().unwrap_or(0.0));
            let rel_diff = values
                .iter()
                .map(|v| match (v, reference_value) {
                    (Some(v), Some(r)) if r != 0.0 => Some((v - r) / r),
                    _ => None,
                })
                .collect();
            PeakRow {
                region,
                metric,
                above_floor,
                values,
                rel_diff,
            }
        })
        .collect();
    let summaries: Vec<MeshSummary> = runs
        .iter()
        .enumerate()
        .map(|(i, (m, dofs, wall, steps, cuts, _))| {
            let compared: Vec<&PeakRow> = peaks.iter().filter(|r| r.above_floor).collect();
            let diffs: Vec<(f64, &PeakRow)> = compared
                .iter()
                .filter_map(|r| r.rel_diff[i].map(|d| (d.abs(), *r)))
                .collect();
            let worst = diffs.iter().max_by(|a, b| a.0.total_cmp(&b.0));
            let mut by_metric = BTreeMap::new();
            for (d, r) in &diffs {
                let e = by_metric.entry(r.metric.clone()).or_insert(0.0f64);
                *e = e.max(*d);
            }
            MeshSummary {
                mesh: m.to_string(),
                elements: m.elements,
                layers: m.layers,
                dofs: *dofs,
                fe_wall_s: *wall,
                steps: *steps,
                step_cuts: *cuts,
                compared: diffs.len(),
                missing: compared.len() - diffs.len(),
                max_abs_rel_diff: worst.map(|w| w.0),
                max_pair: worst
                    .filter(|_| i != reference)
                    .map(|w| [w.1.region.clone(), w.1.metric.clone()]),
                median_abs_rel_diff: median(diffs.iter().map(|d| d.0).collect()),
                max_abs_rel_diff_by_metric: by_metric,
            }
        })
        .collect();
    let study = KneeStudy {
        schema_version: 1,
        subject: subject.id.clone(),
        exercise: template.name.clone(),
        dose,
        atlas_entry: models.entry.manifest.id.clone(),
        settings,
        joint_s,
        knee_failed_frames: knee.failed_times.len(),
        reference: runs[reference].0.to_string(),
        noise_floor_fraction: NOISE_FLOOR_FRACTION,
        noise_floor,
        meshes: summaries,
        peaks,
    };
    if args.json {
        say!("{}", serde_json::to_string(&study)?);
    } else {
        print_knee_study(&study);
    }
    Ok(ExitCode::SUCCESS)
}

fn print_knee_study(study: &KneeStudy) {
    let s = &study.settings.pipeline;
    say!(
        "subject {}, {} at its default dose, atlas entry {}: regional peaks (peak over the cycle \
         of the volume 95th percentile) at each mesh (elements x layers per cartilage; dt_max \
         {} s, frame stride {}), and their relative difference against {}",
        study.subject,
        study.exercise,
        study.atlas_entry,
        s.fe.dt_max,
        s.fe_frame_stride,
        study.reference
    );
    let mut b = tabled::builder::Builder::default();
    let mut head = vec!["region".to_string(), "metric".to_string()];
    for m in &study.meshes {
        head.push(m.mesh.clone());
        if m.mesh != study.reference {
            head.push(format!("Δ {}", m.mesh));
        }
    }
    b.push_record(head);
    for r in &study.peaks {
        let mut row = vec![
            r.region.clone(),
            if r.above_floor {
                r.metric.clone()
            } else {
                format!("{} (below floor)", r.metric)
            },
        ];
        for (i, m) in study.meshes.iter().enumerate() {
            row.push(r.values[i].map_or("—".into(), sig4));
            if m.mesh != study.reference {
                row.push(r.rel_diff[i].map_or("—".into(), |d| format!("{:+.1} %", 100.0 * d)));
            }
        }
        b.push_record(row);
    }
    say!(
        "{}",
        b.build().with(tabled::settings::Style::sharp()).to_string()
    );
    say!(
        "noise floor: {} % of each metric's largest regional peak on {} ({}); pairs below it are \
         left out of the summary",
        100.0 * study.noise_floor_fraction,
        study.reference,
        study
            .noise_floor
            .iter()
            .map(|(k, v)| format!("{k} {}", sig4(*v)))
            .collect::<Vec<_>>()
            .join(", ")
    );
    say!(
        "joint stages once in {:.1} s (knee frames that did not converge: {})",
        study.joint_s,
        study.knee_failed_frames
    );
    for m in &study.meshes {
        let pct = |v: Option<f64>| v.map_or("—".into(), |v| format!("{:.1} %", 100.0 * v));
        say!(
            "{}: {} DOFs, FE {:.1} s ({} steps, {} cuts); |Δ| largest {}{}, median {} over {} pairs{}; largest per metric: {}",
            m.mesh,
            m.dofs,
            m.fe_wall_s,
            m.steps,
            m.step_cuts,
            pct(m.max_abs_rel_diff),
            m.max_pair
                .as_ref()
                .map_or(String::new(), |p| format!(" ({} {})", p[0], p[1])),
            pct(m.median_abs_rel_diff),
            m.compared,
            if m.missing > 0 {
                format!(", {} missing on this mesh", m.missing)
            } else {
                String::new()
            },
            KNEE_METRICS
                .iter()
                .filter_map(|q| m
                    .max_abs_rel_diff_by_metric
                    .get(*q)
                    .map(|v| format!("{q} {:.1} %", 100.0 * v)))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
}
