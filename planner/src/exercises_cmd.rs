//! `kneeplan exercises …`: the template library, importing measured trials as templates, and
//! building a subject's trial from a template.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use exercises::import::{from_trial, ImportSettings, TrialData};
use exercises::instantiate::instantiate;
use exercises::library::{self, find};
use exercises::subject::Subject;
use exercises::template::{Dose, DurationSpec, Leg, LoadSpec, Template};
use msfe::io::external_loads::{read_specs, ExternalLoads};
use msfe::io::osim::read_osim_geometry;
use msfe::io::sto::{read_sto, read_table, write_atomic};

#[derive(Subcommand)]
pub enum ExercisesVerb {
    /// List the exercise templates: the shipped ones and those in --dir folders.
    #[command(after_help = "Example:\n  kneeplan exercises list --json")]
    List {
        /// Folders of extra templates (<name>.toml), e.g. imported ones.
        #[arg(long)]
        dir: Vec<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Show one template: cycle, doses, duration, curves, loads, EMG and sources.
    #[command(
        after_help = "Examples:\n  kneeplan exercises show level_walking\n  kneeplan exercises show my_walk.toml --json"
    )]
    Show {
        /// A template name, or the path of a template file.
        name: String,
        #[arg(long)]
        dir: Vec<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Turn a measured trial into a template: cycles found from the ground reactions (or
    /// given), averaged and fitted by Fourier series.
    #[command(after_help = "Examples:
  kneeplan exercises import --kinematics subject01_walk1_ik.mot \\
      --external subject01_walk1_grf.xml --model subject01_simbody.osim \\
      --height 1.8 --name subject01_walk --out subject01_walk.toml
  kneeplan exercises import --kinematics ik.sto --start 19.0 --end 20.1 --name walk36 --out walk36.toml --json")]
    Import {
        /// Joint kinematics (.mot/.sto).
        #[arg(long)]
        kinematics: PathBuf,
        /// ExternalLoads (.xml) saying which body each ground reaction acts on.
        #[arg(long)]
        external: Option<PathBuf>,
        /// Ground reaction data (.mot), replacing the ExternalLoads file's data file.
        #[arg(long, requires = "external")]
        grf: Option<PathBuf>,
        /// The OpenSim model of the kinematics: puts the centre of pressure into the foot
        /// frame and measures a treadmill's belt speed.
        #[arg(long)]
        model: Option<PathBuf>,
        /// EMG envelopes (.sto/.mot/.csv), averaged over the cycles.
        #[arg(long)]
        emg: Option<PathBuf>,
        /// Start of one cycle [s] (with --end), instead of heel-strike detection.
        #[arg(long, requires = "end")]
        start: Option<f64>,
        /// End of that cycle [s].
        #[arg(long, requires = "start")]
        end: Option<f64>,
        /// The foot whose heel strike starts the cycle: r or l.
        #[arg(long)]
        foot: Option<char>,
        /// Fourier harmonics of the fit.
        #[arg(long, default_value_t = 8)]
        harmonics: usize,
        /// Vertical force marking contact [N].
        #[arg(long, default_value_t = 20.0)]
        threshold: f64,
        /// Subject height [m] (default: from the mean pelvis height).
        #[arg(long)]
        height: Option<f64>,
        /// Subject mass [kg] (default: from the ground reactions).
        #[arg(long)]
        mass: Option<f64>,
        /// Template name ([a-z0-9_]).
        #[arg(long)]
        name: String,
        #[arg(long)]
        description: Option<String>,
        /// Template file to write.
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Build a subject's trial from a template at a dose, as the plan evaluates it (made
    /// dynamically consistent on the generic model scaled to the subject): <name>_ik.mot,
    /// <name>_grf.mot, <name>_ext_loads.xml and <name>_emg.sto, ready for `kneeplan ms id`.
    #[command(after_help = "Example:
  kneeplan exercises instantiate double_leg_squat --subject subject.toml \\
      --dose depth_deg=60,duration_s=3 --out trials/")]
    Instantiate {
        /// A template name, or the path of a template file.
        name: String,
        /// The subject file (TOML).
        #[arg(long)]
        subject: PathBuf,
        /// Dose parameters, name=value (the rest take their defaults).
        #[arg(long, value_delimiter = ',')]
        dose: Vec<String>,
        /// A named preset of the template (given --dose values override it).
        #[arg(long)]
        preset: Option<String>,
        #[arg(long)]
        dir: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Write the template's motion and reactions as authored, without the consistency
        /// step (predicted reactions, residual reduction) the plan runs.
        #[arg(long)]
        as_authored: bool,
        #[arg(long)]
        json: bool,
    },
}

pub fn run_cmd(verb: ExercisesVerb) -> Result<ExitCode> {
    match verb {
        ExercisesVerb::List { dir, json } => list(&dir, json),
        ExercisesVerb::Show { name, dir, json } => {
            let t = find(&name, &dirs(&dir))?;
            show(&t, json)
        }
        ExercisesVerb::Import {
            kinematics,
            external,
            grf,
            model,
            emg,
            start,
            end,
            foot,
            harmonics,
            threshold,
            height,
            mass,
            name,
            description,
            out,
            json,
        } => {
            let kin = read_sto(&kinematics)?;
            let loads = match &external {
                Some(x) => Some(match &grf {
                    Some(g) => {
                        let (forces, _) = read_specs(x)?;
                        ExternalLoads::from_data(x, forces, read_sto(g)?, None)?
                    }
                    None => ExternalLoads::read(x, None)?,
                }),
                None => None,
            };
            let model = model.as_deref().map(read_osim_geometry).transpose()?;
            let emg = emg.as_deref().map(read_table).transpose()?;
            let foot = match foot {
                None => None,
                Some('r') => Some(Leg::Right),
                Some('l') => Some(Leg::Left),
                Some(c) => bail!("--foot: expected r or l, found '{c}'"),
            };
            let settings = ImportSettings {
                name: name.clone(),
                description: description
                    .unwrap_or_else(|| format!("imported from {}", kinematics.display())),
                harmonics,
                threshold_n: threshold,
                foot,
                events: start.zip(end),
                height_m: height,
                mass_kg: mass,
                ..Default::default()
            };
            let imported = from_trial(
                TrialData {
                    kinematics: &kin,
                    loads: loads.as_ref(),
                    model: model.as_ref(),
                    emg: emg.as_ref(),
                },
                &settings,
            )?;
            let text = imported.template.to_toml()?;
            write_atomic(&out, text.as_bytes())?;
            let r = &imported.report;
            if json {
                let v = serde_json::json!({
                    "written": out.display().to_string(),
                    "name": name,
                    "method": r.method,
                    "index_leg": r.index_leg.suffix().trim_start_matches('_'),
                    "cycles": r.cycles,
                    "duration_s": r.duration_s,
                    "speed_m_s": r.speed_m_s,
                    "height_m": r.height_m,
                    "mass_kg": r.mass_kg,
                    "harmonics": r.harmonics,
                    "fit_rms": r.fit_rms,
                    "cycle_sd": r.cycle_sd,
                    "supports": r.supports,
                    "ignored_columns": r.ignored_columns,
                    "notes": r.notes,
                });
                say!("{v}");
            } else {
                say!(
                    "{}: {} cycle(s) by {}, {:.3} s each, index leg {}",
                    name,
                    r.cycles.len(),
                    r.method,
                    r.duration_s,
                    r.index_leg.suffix().trim_start_matches('_')
                );
                if let Some(v) = r.speed_m_s {
                    say!("speed {v:.3} m/s");
                }
                let (w, e) = r.worst_rotation();
                say!(
                    "fit with {} harmonics: worst rotation {w} {e:.2} deg RMS",
                    r.harmonics
                );
                for (k, [on, off]) in &r.supports {
                    say!("support {k}: {on:.2} to {off:.2} of the cycle");
                }
                for n in &r.notes {
                    say!("note: {n}");
                }
                say!("wrote {}", out.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        ExercisesVerb::Instantiate {
            name,
            subject,
            dose,
            preset,
            dir,
            out,
            as_authored,
            json,
        } => {
            let t = find(&name, &dirs(&dir))?;
            let mut names = library::names();
            names.extend(extra_names(&dir));
            let s = Subject::load(&subject, &names)?;
            let mut d: Dose = match &preset {
                Some(p) => t.preset(p)?,
                None => Dose::new(),
            };
            for kv in &dose {
                let (k, v) = kv
                    .split_once('=')
                    .with_context(|| format!("--dose: expected name=value, found '{kv}'"))?;
                let v: f64 = v
                    .trim()
                    .parse()
                    .with_context(|| format!("--dose {k}: expected a number, found '{v}'"))?;
                d.insert(k.trim().to_string(), v);
            }
            let mut trial = instantiate(&t, &s, &d)?;
            if !as_authored {
                let model = exercises::generic_model::scaled(s.height_m, s.mass_kg)?;
                trial = exercises::consistency::consistent(
                    &trial,
                    &model,
                    &msfe::ms::fluit_2014::GrfSettings::default(),
                )?;
            }
            let files = trial.write(&out, &t.name)?;
            if json {
                let v = serde_json::json!({
                    "template": t.name,
                    "subject": s.id,
                    "dose": trial.dose,
                    "repetition_s": trial.repetition_s,
                    "repetitions": trial.repetitions,
                    "balance_factor": trial.balance_factor,
                    "supports": trial.supports.iter().map(|x| serde_json::json!({"name": x.name, "body": x.body, "intervals_s": x.intervals})).collect::<Vec<_>>(),
                    "kinematics": files.kinematics.display().to_string(),
                    "grf": files.grf.display().to_string(),
                    "external_loads": files.external_loads.display().to_string(),
                    "emg": files.emg.as_ref().map(|p| p.display().to_string()),
                    "consistency": trial.consistency,
                });
                say!("{v}");
            } else {
                say!(
                    "{} for {}: one repetition {:.3} s ({} in the dose)",
                    t.name,
                    s.id,
                    trial.repetition_s,
                    trial.repetitions
                );
                if let Some(c) = &trial.consistency {
                    say!(
                        "made consistent on the generic model: pelvis residual force {:.1} % -> {:.1} % of the peak external force, moment {:.1} % -> {:.1} % (Hicks 2015 bounds: 5 % and 1 %)",
                        100.0 * c.before.force_ratio,
                        100.0 * c.after.force_ratio,
                        100.0 * c.before.moment_ratio,
                        100.0 * c.after.moment_ratio
                    );
                }
                for p in [&files.kinematics, &files.grf, &files.external_loads]
                    .into_iter()
                    .chain(files.emg.as_ref())
                {
                    say!("wrote {}", p.display());
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn dirs(d: &[PathBuf]) -> Vec<&Path> {
    d.iter().map(PathBuf::as_path).collect()
}

/// Templates in the extra folders, by file name.
fn extra_templates(d: &[PathBuf]) -> Result<Vec<Template>> {
    let mut out = Vec::new();
    for dir in d {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("reading {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        for f in files {
            out.push(Template::load(&f)?);
        }
    }
    Ok(out)
}

fn extra_names(d: &[PathBuf]) -> Vec<String> {
    extra_templates(d)
        .map(|v| v.into_iter().map(|t| t.name).collect())
        .unwrap_or_default()
}

fn duration_text(t: &Template) -> String {
    match &t.duration {
        DurationSpec::Fixed { seconds } => format!("{seconds} s"),
        DurationSpec::Dose { parameter } => format!("= {parameter}"),
        DurationSpec::Cadence { parameter, steps } => format!("60·{steps}/{parameter}"),
        DurationSpec::Stride { speed, a, b } => format!("height·({a} + {b}·{speed})/{speed}"),
    }
}

fn list(dir: &[PathBuf], json: bool) -> Result<ExitCode> {
    let mut all = library::library()?;
    all.extend(extra_templates(dir)?);
    if json {
        let v: Vec<_> = all
            .iter()
            .map(|t| {
                serde_json::json!({
                    "name": t.name,
                    "description": t.description,
                    "cycle": t.cycle,
                    "duration": duration_text(t),
                    "dose": t.dose,
                    "presets": t.presets,
                    "has_emg": t.emg.is_some(),
                })
            })
            .collect();
        say!("{}", serde_json::Value::Array(v));
    } else {
        for t in &all {
            let doses: Vec<String> = t
                .dose
                .iter()
                .map(|(k, p)| format!("{k} {} [{}, {}]", p.default, p.min, p.max))
                .collect();
            say!("{:<24} {}", t.name, t.description);
            say!("{:<24} dose: {}", "", doses.join(", "));
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn show(t: &Template, json: bool) -> Result<ExitCode> {
    if json {
        say!("{}", serde_json::to_string(t)?);
        return Ok(ExitCode::SUCCESS);
    }
    say!("{}: {}", t.name, t.description);
    say!("cycle: {}", t.cycle);
    say!(
        "index leg {}, ends {:?}, duration {}",
        t.index_leg.suffix().trim_start_matches('_'),
        t.ends,
        duration_text(t)
    );
    for (k, p) in &t.dose {
        say!(
            "dose {k}: {} {} in [{}, {}] ({})",
            p.default,
            p.unit,
            p.min,
            p.max,
            p.description
        );
    }
    for (k, d) in &t.presets {
        let v: Vec<String> = d.iter().map(|(a, b)| format!("{a}={b}")).collect();
        say!("preset {k}: {}", v.join(", "));
    }
    let coords: Vec<&str> = t.kinematics.keys().map(String::as_str).collect();
    say!("coordinates: {}", coords.join(", "));
    for l in &t.loads {
        let kind = match l {
            LoadSpec::Contact(c) if c.remainder => "contact (remainder)",
            LoadSpec::Contact(_) => "contact",
            LoadSpec::Sled(_) => "sled",
            LoadSpec::AnkleWeight(_) => "ankle weight",
            LoadSpec::Pedal(_) => "pedal",
            LoadSpec::Fixture(_) => "fixture (a machine's seat)",
            LoadSpec::Copy(_) => "copy",
        };
        say!("load {} on {}: {kind}", l.name(), l.body());
    }
    if let Some(e) = &t.emg {
        let m: Vec<&str> = e.muscles.keys().map(String::as_str).collect();
        say!("EMG ({}): {}", e.source, m.join(", "));
    }
    for s in &t.sources {
        say!("source {}: {}", s.key, s.reference);
        say!("    for: {}", s.used_for);
    }
    if let Some(p) = &t.provenance {
        say!(
            "imported from {} ({}, {} cycle(s), {} harmonics)",
            p.kinematics,
            p.method,
            p.cycles.len(),
            p.harmonics
        );
    }
    Ok(ExitCode::SUCCESS)
}
