//! OpenSim setup files: `AnalyzeTool` (with `StaticOptimization` and `MuscleAnalysis`
//! analyses) and `InverseDynamicsTool`. Paths inside a setup resolve relative to the setup
//! file's folder, as OpenSim does.

use std::path::{Path, PathBuf};

use super::xml::{self, child, elements, set_members, XmlFile};
use crate::{MsfeError, Result};

/// Settings of OpenSim's `StaticOptimization` analysis.
#[derive(Clone, Debug)]
pub struct StaticOptimizationSettings {
    pub start_time: Option<f64>,
    pub end_time: Option<f64>,
    pub step_interval: usize,
    pub use_model_force_set: bool,
    pub activation_exponent: f64,
    pub use_muscle_physiology: bool,
    pub convergence_criterion: f64,
    pub max_iterations: usize,
}

impl Default for StaticOptimizationSettings {
    fn default() -> Self {
        StaticOptimizationSettings {
            start_time: None,
            end_time: None,
            step_interval: 1,
            use_model_force_set: true,
            activation_exponent: 2.0,
            use_muscle_physiology: true,
            convergence_criterion: 1e-4,
            max_iterations: 100,
        }
    }
}

/// Settings of OpenSim's `MuscleAnalysis`.
#[derive(Clone, Debug, Default)]
pub struct MuscleAnalysisSettings {
    pub start_time: Option<f64>,
    pub end_time: Option<f64>,
    pub step_interval: usize,
    /// Muscle names; empty = all.
    pub muscles: Vec<String>,
    /// Coordinates for moment arms; empty = all.
    pub moment_arm_coordinates: Vec<String>,
    pub compute_moments: bool,
}

/// An analysis in an `AnalyzeTool` setup.
#[derive(Clone, Debug)]
pub enum AnalysisSpec {
    StaticOptimization(StaticOptimizationSettings),
    MuscleAnalysis(MuscleAnalysisSettings),
    /// Analyses that only report states (`StatesReporter`) or that kneeplan does not run.
    Other {
        kind: String,
        name: String,
    },
}

/// An `AnalyzeTool` setup with its paths resolved.
#[derive(Clone, Debug)]
pub struct AnalyzeSetup {
    pub path: PathBuf,
    pub name: String,
    pub model_file: PathBuf,
    pub replace_force_set: bool,
    pub force_set_files: Vec<PathBuf>,
    pub results_directory: PathBuf,
    pub output_precision: usize,
    pub initial_time: f64,
    pub final_time: f64,
    pub coordinates_file: Option<PathBuf>,
    pub speeds_file: Option<PathBuf>,
    pub external_loads_file: Option<PathBuf>,
    pub lowpass_cutoff_frequency_for_coordinates: f64,
    pub analyses: Vec<AnalysisSpec>,
}

/// An `InverseDynamicsTool` setup with its paths resolved.
#[derive(Clone, Debug)]
pub struct InverseDynamicsSetup {
    pub path: PathBuf,
    pub name: String,
    pub model_file: PathBuf,
    pub results_directory: PathBuf,
    pub time_range: [f64; 2],
    pub forces_to_exclude: Vec<String>,
    pub external_loads_file: Option<PathBuf>,
    pub coordinates_file: PathBuf,
    pub lowpass_cutoff_frequency_for_coordinates: f64,
    pub output_gen_force_file: String,
}

fn tool<'a>(f: &XmlFile<'a>, kind: &str) -> Result<roxmltree::Node<'a, 'a>> {
    let root = f.doc.root_element();
    if root.tag_name().name() == kind {
        return Ok(root);
    }
    child(root, kind).ok_or_else(|| {
        f.err(
            root,
            format!(
                "expected an <{kind}> setup, found <{}>",
                elements(root)
                    .next()
                    .map(|e| e.tag_name().name())
                    .unwrap_or("nothing")
            ),
        )
    })
}

/// Resolves `rel` against the setup's folder and checks that it exists.
fn existing(f: &XmlFile, node: roxmltree::Node, tag: &str, rel: &str) -> Result<PathBuf> {
    let p = f.path.parent().unwrap_or(Path::new(".")).join(rel);
    if !p.exists() {
        return Err(MsfeError::NotFound {
            path: f.path.clone(),
            what: "file",
            name: p.display().to_string(),
            context: format!(
                " (named in <{tag}>, line {})",
                f.line(child(node, tag).unwrap_or(node))
            ),
        });
    }
    Ok(p)
}

fn opt_file(f: &XmlFile, n: roxmltree::Node, tag: &str) -> Result<Option<PathBuf>> {
    match f.text(n, tag) {
        None => Ok(None),
        Some(s) if s.eq_ignore_ascii_case("unassigned") => Ok(None),
        Some(s) => existing(f, n, tag, s).map(Some),
    }
}

fn dir_of(f: &XmlFile, rel: &str) -> PathBuf {
    f.path.parent().unwrap_or(Path::new(".")).join(rel)
}

/// Reads an `AnalyzeTool` setup file.
pub fn read_analyze_setup(path: &Path) -> Result<AnalyzeSetup> {
    let text = xml::read_to_string(path)?;
    let doc = xml::parse(path, &text)?;
    let f = XmlFile::new(path, &doc);
    let t = tool(&f, "AnalyzeTool")?;
    let model_file = existing(&f, t, "model_file", f.req_text(t, "model_file")?)?;
    let force_set_files = f
        .text(t, "force_set_files")
        .unwrap_or("")
        .split_whitespace()
        .map(|s| existing(&f, t, "force_set_files", s))
        .collect::<Result<Vec<_>>>()?;
    if f.text(t, "states_file").is_some() {
        return Err(f.err(
            child(t, "states_file").unwrap_or(t),
            "a <states_file> is not supported; give a <coordinates_file>",
        ));
    }
    let coordinates_file = opt_file(&f, t, "coordinates_file")?;
    if coordinates_file.is_none() {
        return Err(f.err(t, "the setup names no <coordinates_file>"));
    }
    let mut analyses = Vec::new();
    for a in set_members(t, "AnalysisSet") {
        if !f.bool_or(a, "on", true)? {
            continue;
        }
        let interval = f.f64_or(a, "step_interval", 1.0)?.max(1.0) as usize;
        let start_time = f.f64_opt(a, "start_time")?;
        let end_time = f.f64_opt(a, "end_time")?;
        analyses.push(match a.tag_name().name() {
            "StaticOptimization" => {
                let d = StaticOptimizationSettings::default();
                AnalysisSpec::StaticOptimization(StaticOptimizationSettings {
                    start_time,
                    end_time,
                    step_interval: interval,
                    use_model_force_set: f.bool_or(
                        a,
                        "use_model_force_set",
                        d.use_model_force_set,
                    )?,
                    activation_exponent: f.f64_or(
                        a,
                        "activation_exponent",
                        d.activation_exponent,
                    )?,
                    use_muscle_physiology: f.bool_or(
                        a,
                        "use_muscle_physiology",
                        d.use_muscle_physiology,
                    )?,
                    convergence_criterion: f.f64_or(
                        a,
                        "optimizer_convergence_criterion",
                        d.convergence_criterion,
                    )?,
                    max_iterations: f.f64_or(
                        a,
                        "optimizer_max_iterations",
                        d.max_iterations as f64,
                    )? as usize,
                })
            }
            "MuscleAnalysis" => {
                let list = |tag: &str| -> Vec<String> {
                    let v: Vec<String> = f
                        .text(a, tag)
                        .unwrap_or("all")
                        .split_whitespace()
                        .map(str::to_string)
                        .collect();
                    if v.iter().any(|s| s.eq_ignore_ascii_case("all")) {
                        Vec::new()
                    } else {
                        v
                    }
                };
                AnalysisSpec::MuscleAnalysis(MuscleAnalysisSettings {
                    start_time,
                    end_time,
                    step_interval: interval,
                    muscles: list("muscle_list"),
                    moment_arm_coordinates: list("moment_arm_coordinate_list"),
                    compute_moments: f.bool_or(a, "compute_moments", true)?,
                })
            }
            k => AnalysisSpec::Other {
                kind: k.to_string(),
                name: a.attribute("name").unwrap_or("").to_string(),
            },
        });
    }
    Ok(AnalyzeSetup {
        path: path.to_path_buf(),
        name: t.attribute("name").unwrap_or("analyze").to_string(),
        model_file,
        replace_force_set: f.bool_or(t, "replace_force_set", false)?,
        force_set_files,
        results_directory: dir_of(&f, f.text(t, "results_directory").unwrap_or("Results")),
        output_precision: f.f64_or(t, "output_precision", 8.0)?.clamp(1.0, 20.0) as usize,
        initial_time: f.f64_or(t, "initial_time", f64::NEG_INFINITY)?,
        final_time: f.f64_or(t, "final_time", f64::INFINITY)?,
        coordinates_file,
        speeds_file: opt_file(&f, t, "speeds_file")?,
        external_loads_file: opt_file(&f, t, "external_loads_file")?,
        lowpass_cutoff_frequency_for_coordinates: f.f64_or(
            t,
            "lowpass_cutoff_frequency_for_coordinates",
            -1.0,
        )?,
        analyses,
    })
}

/// Reads an `InverseDynamicsTool` setup file.
pub fn read_inverse_dynamics_setup(path: &Path) -> Result<InverseDynamicsSetup> {
    let text = xml::read_to_string(path)?;
    let doc = xml::parse(path, &text)?;
    let f = XmlFile::new(path, &doc);
    let t = tool(&f, "InverseDynamicsTool")?;
    let model_file = existing(&f, t, "model_file", f.req_text(t, "model_file")?)?;
    let coordinates_file = existing(
        &f,
        t,
        "coordinates_file",
        f.req_text(t, "coordinates_file")?,
    )?;
    Ok(InverseDynamicsSetup {
        path: path.to_path_buf(),
        name: t
            .attribute("name")
            .unwrap_or("inverse_dynamics")
            .to_string(),
        model_file,
        results_directory: dir_of(&f, f.text(t, "results_directory").unwrap_or("Results")),
        time_range: f.arr_or(t, "time_range", [f64::NEG_INFINITY, f64::INFINITY])?,
        forces_to_exclude: f
            .text(t, "forces_to_exclude")
            .unwrap_or("")
            .split_whitespace()
            .map(str::to_string)
            .collect(),
        external_loads_file: opt_file(&f, t, "external_loads_file")?,
        coordinates_file,
        lowpass_cutoff_frequency_for_coordinates: f.f64_or(
            t,
            "lowpass_cutoff_frequency_for_coordinates",
            -1.0,
        )?,
        output_gen_force_file: f
            .text(t, "output_gen_force_file")
            .unwrap_or("inverse_dynamics.sto")
            .to_string(),
    })
}
