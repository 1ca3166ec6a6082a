//! `kneeplan fe run`: an atlas entry's cartilage through the knee stage's cycle.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use atlas::io::vtu::{write_vtu, Cell};
use msfe::fe::knee::{build, solve, JointPressures, SubmodelSettings};
use msfe::fe::metrics::METRICS;
use msfe::io::sto::write_atomic;

/// Arguments of `fe run`.
#[derive(clap::Args)]
#[command(after_help = "Example:
  kneeplan knee simulate --atlas atlas/ --entry jam_lenhart2015 --forces walking_force.sto \\
      --kinematics overground_17_ik.mot --out knee/
  kneeplan fe run --atlas atlas/ --entry jam_lenhart2015 --joint knee/ --out tissue/")]
pub struct RunArgs {
    /// The atlas holding the entry.
    #[arg(long)]
    pub atlas: PathBuf,
    /// The entry the knee stage ran on.
    #[arg(long)]
    pub entry: String,
    /// Output folder of `kneeplan knee simulate` (its knee_pressure.json).
    #[arg(long)]
    pub joint: PathBuf,
    /// Structures to solve: cartilage (`tibial_cartilage`, `femoral_cartilage`,
    /// `patellar_cartilage`) and menisci (`medial_meniscus`, `lateral_meniscus`, on springs
    /// to the tibia; see msfe::fe::knee::meniscus).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "tibial_cartilage,femoral_cartilage"
    )]
    pub structures: Vec<String>,
    /// Elements per cartilage.
    #[arg(long, default_value_t = 2400)]
    pub elements: usize,
    /// Wedge layers through the thickness.
    #[arg(long, default_value_t = 4)]
    pub layers: usize,
    /// Write the fields every N steps (0: none).
    #[arg(long, default_value_t = 5)]
    pub vtu_every: usize,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: RunArgs) -> Result<ExitCode> {
    let entry = atlas::entry::load_entry(&args.atlas, &args.entry)?;
    let pressures = JointPressures::read(&args.joint)?;
    if let Some(id) = pressures.entry.as_deref().filter(|id| *id != args.entry) {
        anyhow::bail!(
            "{}: the joint was simulated on atlas entry '{id}', not '{}'",
            args.joint.display(),
            args.entry
        );
    }
    let settings = SubmodelSettings {
        layers: args.layers,
        elements: args.elements,
        ..SubmodelSettings::default()
    };
    let cartilage = msfe::fe::material::kuopio_parameters::kuopio_cartilage()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut summaries = Vec::new();
    let mut csv = String::from(
        "structure,layer,region,metric,peak_p95,peak_p95_time_s,peak_max,mean_at_peak\n",
    );
    for structure in &args.structures {
        let meniscus = msfe::fe::knee::meniscus::is_meniscus(structure);
        let material = if meniscus {
            msfe::fe::material::kuopio_parameters::kuopio_meniscus()?
        } else {
            cartilage.clone()
        };
        let sub = build(&entry, structure, &pressures, material, &settings)?;
        let dir = args.out.join(structure);
        std::fs::create_dir_all(&dir)?;
        let bar = indicatif::ProgressBar::new(sub.times.len() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(&format!(
                "{structure} {{bar:40}} {{pos}}/{{len}} frames {{elapsed}}"
            ))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        if args.json {
            bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
        let mut written: Vec<(f64, String)> = Vec::new();
        let mut step_no = 0usize;
        let frame_times = sub.times.clone();
        let cells: Vec<Cell> = sub
            .volume
            .elements
            .iter()
            .map(|&e| Cell::Wedge6(e))
            .collect();
        let res = solve(&sub, &settings, |step, metrics| {
            bar.set_position(
                frame_times
                    .iter()
                    .filter(|t| **t <= step.time + 1e-9)
                    .count() as u64,
            );
            step_no += 1;
            if args.vtu_every == 0 || !step_no.is_multiple_of(args.vtu_every) {
                return Ok(());
            }
            let points = &sub.model.mesh.nodes;
            let ux: Vec<f64> = step.u.iter().map(|u| u.x).collect();
            let uy: Vec<f64> = step.u.iter().map(|u| u.y).collect();
            let uz: Vec<f64> = step.u.iter().map(|u| u.z).collect();
            let cols: Vec<Vec<f64>> = (0..METRICS.len())
                .map(|q| metrics.iter().map(|m| m.values()[q]).collect())
                .collect();
            let mut cell_data: Vec<(&str, &[f64])> = Vec::new();
            for (name, col) in METRICS.iter().zip(&cols) {
                cell_data.push((name, col));
            }
            let name = format!("step_{step_no:05}.vtu");
            write_vtu(
                &dir.join(&name),
                points,
                &cells,
                &[
                    ("u_x_mm", &ux),
                    ("u_y_mm", &uy),
                    ("u_z_mm", &uz),
                    ("pressure_MPa", step.p),
                ],
                &cell_data,
            )
            .map_err(|e| msfe::MsfeError::Invalid(e.to_string()))?;
            written.push((sub.t0 + step.time, format!("{structure}/{name}")));
            Ok(())
        })?;
        bar.finish_and_clear();
        write_pvd(&args.out.join(format!("{structure}.pvd")), &written)?;
        for (layer, rr) in &res.regions {
            for (region, qs) in &rr.regions {
                for (metric, s) in qs {
                    let (p95, k) = s.peak_p95();
                    let _ = writeln!(
                        csv,
                        "{structure},{layer},{region},{metric},{p95:.6e},{:.4},{:.6e},{:.6e}",
                        rr.time.get(k).copied().unwrap_or(f64::NAN),
                        s.peak_max().0,
                        s.mean.get(k).copied().unwrap_or(f64::NAN)
                    );
                }
            }
        }
        write_atomic(
            &args.out.join(format!("{structure}_regions.json")),
            serde_json::to_string(&res)?.as_bytes(),
        )?;
        summaries.push(serde_json::json!({
            "structure": structure,
            "material": if meniscus {
                "Kuopio FRPE meniscus (msfe/data/fe/kuopio_meniscus.toml)"
            } else {
                "Kuopio FRPVE cartilage (msfe/data/fe/kuopio_cartilage.toml)"
            },
            "elements": sub.volume.elements.len(),
            "nodes": sub.model.mesh.nodes.len(),
            "equations": res.run.equations,
            "steps": res.run.steps,
            "newton_iterations": res.run.iterations,
            "krylov_iterations": res.run.krylov_iterations,
            "lu_fallbacks": res.run.lu_fallbacks,
            "factorisations": res.run.factorisations,
            "wall_s": res.run.wall_s,
            "peak_bone_reaction_N": res.peak_reaction_n,
            "peak_femoral_load_N": meniscus.then_some(res.peak_contact_load_n),
            "knee_stage_peak_load_N": sub.frame_loads()?.into_iter().fold(0.0f64, f64::max),
            "peak_applied_pressure_MPa": sub.face_pressure.iter().flatten().fold(0.0f64, |a, b| a.max(*b)),
        }));
    }
    write_atomic(&args.out.join("regions_peaks.csv"), csv.as_bytes())?;
    let summary = serde_json::json!({
        "entry": args.entry,
        "joint": args.joint.display().to_string(),
        "structures": summaries,
        "outputs": ["<structure>.pvd", "<structure>/step_*.vtu", "<structure>_regions.json", "regions_peaks.csv"],
    });
    write_atomic(
        &args.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    if args.json {
        crate::say!("{summary}");
    } else {
        for s in &summaries {
            crate::say!(
                "{}: {} wedges, {} equations, {} steps, {} Newton iterations in {:.1} s; peak bone reaction {:.0} N",
                s["structure"].as_str().unwrap_or(""),
                s["elements"],
                s["equations"],
                s["steps"],
                s["newton_iterations"],
                s["wall_s"].as_f64().unwrap_or(0.0),
                s["peak_bone_reaction_N"].as_f64().unwrap_or(0.0)
            );
        }
        crate::say!("-> {}", args.out.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// A ParaView collection of the written steps.
fn write_pvd(path: &Path, steps: &[(f64, String)]) -> Result<()> {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n",
    );
    for (t, file) in steps {
        let _ = writeln!(s, "<DataSet timestep=\"{t}\" part=\"0\" file=\"{file}\"/>");
    }
    s.push_str("</Collection>\n</VTKFile>\n");
    write_atomic(path, s.as_bytes())?;
    Ok(())
}
