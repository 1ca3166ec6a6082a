//! OpenSim setup files: `AnalyzeTool` (with `StaticOptimization` and `MuscleAnalysis`
//! analyses), `InverseDynamicsTool`, `InverseKinematicsTool` and `ScaleTool`. Paths inside a setup resolve relative to the setup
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

/// How an IK coordinate task sets its target (OpenSim `IKCoordinateTask::value_type`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CoordinateTarget {
    /// The coordinate's default value in the model.
    DefaultValue,
    /// A fixed value [rad or m].
    ManualValue(f64),
    /// The coordinate's value in the setup's coordinate file at each frame.
    FromFile,
}

/// A marker's weight in IK (OpenSim `IKMarkerTask`).
#[derive(Clone, Debug, PartialEq)]
pub struct IkMarkerTask {
    pub name: String,
    pub apply: bool,
    pub weight: f64,
}

/// A coordinate's weight and target in IK (OpenSim `IKCoordinateTask`).
#[derive(Clone, Debug, PartialEq)]
pub struct IkCoordinateTask {
    pub name: String,
    pub apply: bool,
    pub weight: f64,
    pub target: CoordinateTarget,
}

/// An `IKTaskSet`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct IkTaskSet {
    pub markers: Vec<IkMarkerTask>,
    pub coordinates: Vec<IkCoordinateTask>,
}

/// An `InverseKinematicsTool` setup with its paths resolved.
#[derive(Clone, Debug)]
pub struct InverseKinematicsSetup {
    pub path: PathBuf,
    pub name: String,
    pub model_file: PathBuf,
    pub marker_file: PathBuf,
    pub coordinate_file: Option<PathBuf>,
    pub time_range: [f64; 2],
    pub tasks: IkTaskSet,
    /// Where the motion goes (relative to the setup's folder as written).
    pub output_motion_file: PathBuf,
    pub results_directory: PathBuf,
    pub report_errors: bool,
}

/// A measurement of `ModelScaler`: marker pairs whose distance ratio scales bodies.
#[derive(Clone, Debug, PartialEq)]
pub struct Measurement {
    pub name: String,
    pub apply: bool,
    pub marker_pairs: Vec<[String; 2]>,
    /// Bodies it scales and along which of their axes.
    pub bodies: Vec<(String, [bool; 3])>,
}

/// A manual scale of one body (a `Scale` of the `ScaleSet`).
#[derive(Clone, Debug, PartialEq)]
pub struct ManualScale {
    pub segment: String,
    pub scales: [f64; 3],
    pub apply: bool,
}

/// Which scalings run, in order (`scaling_order`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScalingStep {
    Measurements,
    ManualScale,
}

/// `ModelScaler` settings.
#[derive(Clone, Debug)]
pub struct ModelScalerSetup {
    pub apply: bool,
    pub scaling_order: Vec<ScalingStep>,
    pub measurements: Vec<Measurement>,
    pub manual_scales: Vec<ManualScale>,
    pub marker_file: Option<PathBuf>,
    pub time_range: [f64; 2],
    pub preserve_mass_distribution: bool,
    pub output_model_file: Option<PathBuf>,
    pub output_scale_file: Option<PathBuf>,
}

/// `MarkerPlacer` settings.
#[derive(Clone, Debug)]
pub struct MarkerPlacerSetup {
    pub apply: bool,
    pub tasks: IkTaskSet,
    pub marker_file: PathBuf,
    pub coordinate_file: Option<PathBuf>,
    pub time_range: [f64; 2],
    pub output_motion_file: Option<PathBuf>,
    pub output_model_file: Option<PathBuf>,
    pub output_marker_file: Option<PathBuf>,
    /// Largest marker movement over the static trial's frames [m]; negative for no limit.
    pub max_marker_movement: f64,
}

/// A `ScaleTool` setup with its paths resolved.
#[derive(Clone, Debug)]
pub struct ScaleSetup {
    pub path: PathBuf,
    pub name: String,
    /// Subject mass [kg]; the scaled model's total mass.
    pub mass: f64,
    /// Subject height [mm] (informational, as in OpenSim).
    pub height: f64,
    pub model_file: PathBuf,
    pub marker_set_file: Option<PathBuf>,
    pub scaler: Option<ModelScalerSetup>,
    pub placer: Option<MarkerPlacerSetup>,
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

/// An output file named in `tag` (`None` when empty or `Unassigned`), relative to the setup.
fn out_file(f: &XmlFile, n: roxmltree::Node, tag: &str) -> Option<PathBuf> {
    f.text(n, tag)
        .filter(|s| !s.eq_ignore_ascii_case("unassigned"))
        .map(|s| dir_of(f, s))
}

/// The `IKTaskSet` under `n`, inline or from the file its `file` attribute names.
fn ik_tasks(f: &XmlFile, n: roxmltree::Node) -> Result<IkTaskSet> {
    let Some(set) = child(n, "IKTaskSet") else {
        return Ok(IkTaskSet::default());
    };
    if let Some(file) = set.attribute("file").filter(|s| !s.trim().is_empty()) {
        let p = dir_of(f, file.trim());
        let text = xml::read_to_string(&p)?;
        let doc = xml::parse(&p, &text)?;
        let g = XmlFile::new(&p, &doc);
        let root = doc.root_element();
        let inner = if root.tag_name().name() == "IKTaskSet" {
            root
        } else {
            child(root, "IKTaskSet").ok_or_else(|| g.err(root, "expected an <IKTaskSet>"))?
        };
        return ik_task_members(&g, inner);
    }
    ik_task_members(f, set)
}

fn ik_task_members(f: &XmlFile, set: roxmltree::Node) -> Result<IkTaskSet> {
    let mut tasks = IkTaskSet::default();
    let members: Vec<roxmltree::Node> = match child(set, "objects") {
        Some(o) => elements(o).collect(),
        None => Vec::new(),
    };
    for t in members {
        let name = t.attribute("name").unwrap_or("").trim().to_string();
        if name.is_empty() {
            return Err(f.err(t, format!("<{}> needs a name", t.tag_name().name())));
        }
        let apply = f.bool_or(t, "apply", true)?;
        let weight = f.f64_or(t, "weight", 0.0)?;
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(f.err(
                t,
                format!("task '{name}': expected a finite weight ≥ 0, found {weight}"),
            ));
        }
        match t.tag_name().name() {
            "IKMarkerTask" => tasks.markers.push(IkMarkerTask {
                name,
                apply,
                weight,
            }),
            "IKCoordinateTask" => {
                let target = match f.text(t, "value_type").unwrap_or("default_value") {
                    "default_value" => CoordinateTarget::DefaultValue,
                    "manual_value" => CoordinateTarget::ManualValue(f.f64_or(t, "value", 0.0)?),
                    "from_file" => CoordinateTarget::FromFile,
                    other => {
                        return Err(f.err(
                            t,
                            format!(
                                "task '{name}': value_type '{other}' (expected default_value, manual_value or from_file)"
                            ),
                        ))
                    }
                };
                tasks.coordinates.push(IkCoordinateTask {
                    name,
                    apply,
                    weight,
                    target,
                });
            }
            _ => return Err(f.unsupported(t)),
        }
    }
    Ok(tasks)
}

/// Reads an `InverseKinematicsTool` setup file.
pub fn read_inverse_kinematics_setup(path: &Path) -> Result<InverseKinematicsSetup> {
    let text = xml::read_to_string(path)?;
    let doc = xml::parse(path, &text)?;
    let f = XmlFile::new(path, &doc);
    let t = tool(&f, "InverseKinematicsTool")?;
    let model_file = existing(&f, t, "model_file", f.req_text(t, "model_file")?)?;
    let marker_file = existing(&f, t, "marker_file", f.req_text(t, "marker_file")?)?;
    Ok(InverseKinematicsSetup {
        path: path.to_path_buf(),
        name: t
            .attribute("name")
            .unwrap_or("inverse_kinematics")
            .to_string(),
        model_file,
        marker_file,
        coordinate_file: opt_file(&f, t, "coordinate_file")?,
        time_range: f.arr_or(t, "time_range", [f64::NEG_INFINITY, f64::INFINITY])?,
        tasks: ik_tasks(&f, t)?,
        output_motion_file: out_file(&f, t, "output_motion_file")
            .unwrap_or_else(|| dir_of(&f, "ik.mot")),
        results_directory: dir_of(&f, f.text(t, "results_directory").unwrap_or(".")),
        report_errors: f.bool_or(t, "report_errors", true)?,
    })
}

/// Reads a `ScaleTool` setup file.
pub fn read_scale_setup(path: &Path) -> Result<ScaleSetup> {
    let text = xml::read_to_string(path)?;
    let doc = xml::parse(path, &text)?;
    let f = XmlFile::new(path, &doc);
    let t = tool(&f, "ScaleTool")?;
    let maker = child(t, "GenericModelMaker")
        .ok_or_else(|| f.err(t, "<ScaleTool> lacks <GenericModelMaker>"))?;
    let model_file = existing(&f, maker, "model_file", f.req_text(maker, "model_file")?)?;
    let marker_set_file = opt_file(&f, maker, "marker_set_file")?;
    let scaler = match child(t, "ModelScaler") {
        None => None,
        Some(s) => {
            let mut order = Vec::new();
            for w in f
                .text(s, "scaling_order")
                .unwrap_or("measurements")
                .split_whitespace()
            {
                order.push(match w {
                    "measurements" => ScalingStep::Measurements,
                    "manualScale" => ScalingStep::ManualScale,
                    other => {
                        return Err(f.err(
                            s,
                            format!(
                                "scaling_order '{other}' (expected measurements or manualScale)"
                            ),
                        ))
                    }
                });
            }
            let mut measurements = Vec::new();
            for m in set_members(s, "MeasurementSet") {
                let name = m.attribute("name").unwrap_or("").to_string();
                let mut pairs = Vec::new();
                for p in set_members(m, "MarkerPairSet") {
                    let names: Vec<&str> = f.req_text(p, "markers")?.split_whitespace().collect();
                    if names.len() != 2 {
                        return Err(f.err(
                            p,
                            format!(
                                "measurement '{name}': a marker pair needs 2 marker names, found {}",
                                names.len()
                            ),
                        ));
                    }
                    pairs.push([names[0].to_string(), names[1].to_string()]);
                }
                let mut bodies = Vec::new();
                for b in set_members(m, "BodyScaleSet") {
                    let mut axes = [false; 3];
                    for a in f.text(b, "axes").unwrap_or("X Y Z").split_whitespace() {
                        match a {
                            "X" | "x" => axes[0] = true,
                            "Y" | "y" => axes[1] = true,
                            "Z" | "z" => axes[2] = true,
                            other => {
                                return Err(f.err(
                                    b,
                                    format!(
                                        "measurement '{name}': axis '{other}' (expected X, Y or Z)"
                                    ),
                                ))
                            }
                        }
                    }
                    bodies.push((b.attribute("name").unwrap_or("").to_string(), axes));
                }
                measurements.push(Measurement {
                    apply: f.bool_or(m, "apply", true)?,
                    name,
                    marker_pairs: pairs,
                    bodies,
                });
            }
            let mut manual_scales = Vec::new();
            for sc in set_members(s, "ScaleSet") {
                let v = f.arr_or(sc, "scales", [1.0; 3])?;
                if !v.iter().all(|x| x.is_finite() && *x > 0.0) {
                    return Err(f.err(
                        sc,
                        format!("manual scale: expected 3 positive factors, found {v:?}"),
                    ));
                }
                manual_scales.push(ManualScale {
                    segment: f.req_text(sc, "segment")?.to_string(),
                    scales: v,
                    apply: f.bool_or(sc, "apply", true)?,
                });
            }
            Some(ModelScalerSetup {
                apply: f.bool_or(s, "apply", true)?,
                scaling_order: order,
                measurements,
                manual_scales,
                marker_file: opt_file(&f, s, "marker_file")?,
                time_range: f.arr_or(s, "time_range", [f64::NEG_INFINITY, f64::INFINITY])?,
                preserve_mass_distribution: f.bool_or(s, "preserve_mass_distribution", false)?,
                output_model_file: out_file(&f, s, "output_model_file"),
                output_scale_file: out_file(&f, s, "output_scale_file"),
            })
        }
    };
    let placer = match child(t, "MarkerPlacer") {
        None => None,
        Some(p) => Some(MarkerPlacerSetup {
            apply: f.bool_or(p, "apply", true)?,
            tasks: ik_tasks(&f, p)?,
            marker_file: existing(&f, p, "marker_file", f.req_text(p, "marker_file")?)?,
            coordinate_file: opt_file(&f, p, "coordinate_file")?,
            time_range: f.arr_or(p, "time_range", [f64::NEG_INFINITY, f64::INFINITY])?,
            output_motion_file: out_file(&f, p, "output_motion_file"),
            output_model_file: out_file(&f, p, "output_model_file"),
            output_marker_file: out_file(&f, p, "output_marker_file"),
            max_marker_movement: f.f64_or(p, "max_marker_movement", -1.0)?,
        }),
    };
    let mass = f.f64_or(t, "mass", -1.0)?;
    Ok(ScaleSetup {
        path: path.to_path_buf(),
        name: t.attribute("name").unwrap_or("scale").to_string(),
        mass,
        height: f.f64_or(t, "height", -1.0)?,
        model_file,
        marker_set_file,
        scaler,
        placer,
    })
}
