//! An uncalibrated EMG-informed subject made from an OpenSim model, for calibrating a model
//! that no CEINMS subject file describes (a subject's scaled model, or kneeplan's generic
//! model scaled to the subject).
//!
//! - **Muscles**: every enabled muscle whose moment arm about one of the degrees of freedom
//!   exceeds 1 mm somewhere on a sweep of that coordinate over its range (nine poses, the
//!   other coordinates at their defaults). Each takes the model's own F_max, l_opt, l_ts and
//!   pennation at optimal length, strength coefficient 1 (the model's F_max), and the
//!   activation parameters of Lloyd & Besier (2003) as [`ActivationParams`] defaults them.
//! - **Curves**: the analytic force–length and force–velocity curves of De Groote et al.
//!   (2016) ([`crate::ms::muscle::de_groote_2016`], OpenSim's defaults: width scale 1, passive
//!   strain 0.6 at one normalised force, no damping), sampled into CEINMS's curve form (the
//!   unit interpolates the points by natural cubic splines); `percentage_change` γ = 0.15, the
//!   shift of optimal fibre length with activation Lloyd & Besier (2003) take from Huijing
//!   (1996).
//! - **Degrees of freedom and channels** as the caller gives them.
//!
//! # Departures
//! CEINMS's own example subjects use digitised curves; these are De Groote's, which OpenSim's
//! `DeGrooteFregly2016Muscle` and Moco use, so a model's muscles keep one published shape.
//!
//! Lloyd DG, Besier TF. *J Biomech* 36(6):765–776, 2003. De Groote F, Kinney AL, Rao AV,
//! Fregly BJ. *Ann Biomed Eng* 44(10):2922–2936, 2016. Huijing PA. *J Biomech* 29:1539,
//! 1996.

use std::path::Path;

use super::activation::lloyd_besier_2003::ActivationParams;
use super::emg_assisted::{EmgSubject, SUBJECT_SCHEMA_VERSION};
use super::model::{CoordId, Model};
use super::muscle::de_groote_2016::{DeGroote2016, DeGroote2016Params};
use super::muscle::lloyd_besier_2003::TendonModel;
use super::muscle_analysis::PathEvaluator;
use crate::io::ceinms::{CeinmsMuscle, CeinmsMuscleDefault, CurvePoints, MuscleGroup};
use crate::{MsfeError, Result};

/// Smallest moment arm that makes a muscle span a degree of freedom [m].
pub const MIN_MOMENT_ARM_M: f64 = 1e-3;

/// Poses of each coordinate's sweep.
const SWEEP_POSES: usize = 9;

/// De Groote et al. (2016)'s curves in CEINMS's form: active force–length on l̃ ∈ [0.4,
/// 1.8], passive on [0.8, 1.8], both every 0.05, and force–velocity on ṽ ∈ [−1, 1] every 0.1
/// (lengthening positive, v_max = 10 l_opt/s as in Lloyd & Besier).
pub fn de_groote_2016_curves() -> Result<CeinmsMuscleDefault> {
    let law = DeGroote2016::new("De Groote 2016 curves", &DeGroote2016Params::default())?;
    let grid = |a: f64, b: f64, h: f64| -> Vec<f64> {
        let n = ((b - a) / h).round() as usize;
        (0..=n).map(|k| a + h * k as f64).collect()
    };
    let sample = |x: Vec<f64>, f: &dyn Fn(f64) -> f64| CurvePoints {
        y: x.iter().map(|&v| f(v)).collect(),
        x,
    };
    Ok(CeinmsMuscleDefault {
        percentage_change: 0.15,
        damping: 0.0,
        active_force_length: sample(grid(0.4, 1.8, 0.05), &|l| law.active_force_length(l).0),
        passive_force_length: sample(grid(0.8, 1.8, 0.05), &|l| {
            law.passive_force_length(l).0.max(0.0)
        }),
        force_velocity: sample(grid(-1.0, 1.0, 0.1), &|v| DeGroote2016::force_velocity(v).0),
    })
}

/// The muscles of `model` that span each of `dofs` (see the module documentation), in the
/// model's order.
pub fn spanning_muscles(model: &Model, dofs: &[String]) -> Result<Vec<MuscleGroup>> {
    let origin = || std::path::PathBuf::from(&model.name);
    let ids: Vec<CoordId> = dofs
        .iter()
        .map(|d| {
            model.coord_id(d).ok_or_else(|| MsfeError::NotFound {
                path: origin(),
                what: "coordinate",
                name: d.clone(),
                context: " (a degree of freedom to calibrate)".into(),
            })
        })
        .collect::<Result<_>>()?;
    let nm = model.muscles.len();
    let mut pe = PathEvaluator::new(model);
    let mut spans = vec![vec![false; nm]; dofs.len()];
    for (k, &c) in ids.iter().enumerate() {
        let [lo, hi] = model.coordinates[c.index()].range;
        for i in 0..SWEEP_POSES {
            let mut q = model.default_q();
            q[c.index()] = lo + (hi - lo) * i as f64 / (SWEEP_POSES - 1) as f64;
            let mut arms = vec![vec![0.0; nm]];
            pe.moment_arms(&q, &[c], &mut arms);
            for (m, a) in arms[0].iter().enumerate() {
                spans[k][m] |= model.muscles[m].enabled && a.abs() > MIN_MOMENT_ARM_M;
            }
        }
    }
    Ok(dofs
        .iter()
        .zip(&spans)
        .map(|(d, s)| MuscleGroup {
            name: d.clone(),
            muscles: (0..nm)
                .filter(|&m| s[m])
                .map(|m| model.muscles[m].name.clone())
                .collect(),
        })
        .collect())
}

/// An uncalibrated subject on `model` (read from `model_file`) for `dofs`, its EMG read
/// through `channels` (each channel's muscles must be among those spanning the degrees of
/// freedom; muscles no channel names are left without EMG).
pub fn subject_from_model(
    model_file: &Path,
    model: &Model,
    dofs: &[String],
    channels: Vec<MuscleGroup>,
) -> Result<EmgSubject> {
    let groups = spanning_muscles(model, dofs)?;
    let mut names: Vec<String> = Vec::new();
    for g in &groups {
        if g.muscles.is_empty() {
            return Err(MsfeError::Invalid(format!(
                "{}: no muscle spans degree of freedom '{}'",
                model_file.display(),
                g.name
            )));
        }
        for m in &g.muscles {
            if !names.contains(m) {
                names.push(m.clone());
            }
        }
    }
    let channels: Vec<MuscleGroup> = channels
        .into_iter()
        .map(|mut ch| {
            ch.muscles.retain(|m| names.contains(m));
            ch
        })
        .filter(|ch| !ch.muscles.is_empty())
        .collect();
    let act = ActivationParams::default();
    let muscles = names
        .iter()
        .map(|n| {
            let m = &model.muscles[model.muscle_index(n).expect("named from the model")];
            CeinmsMuscle {
                name: n.clone(),
                c1: act.c1,
                c2: act.c2,
                shape_factor: act.shape_factor,
                optimal_fiber_length_m: m.params.optimal_fiber_length(),
                pennation_angle_deg: m.params.pennation_angle_at_optimal().to_degrees(),
                tendon_slack_length_m: m.params.tendon_slack_length(),
                max_isometric_force_n: m.params.max_isometric_force(),
                strength_coefficient: 1.0,
            }
        })
        .collect();
    Ok(EmgSubject {
        schema_version: SUBJECT_SCHEMA_VERSION,
        model_file: model_file.to_path_buf(),
        muscle_default: de_groote_2016_curves()?,
        muscles,
        dofs: groups,
        channels,
        delay_s: act.delay_s,
        tendon: TendonModel::Stiff,
        calibration: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_curves_have_de_grootes_shape() {
        let c = de_groote_2016_curves().unwrap();
        let at = |p: &CurvePoints, x: f64| {
            let i = p.x.iter().position(|v| (v - x).abs() < 1e-9).unwrap();
            p.y[i]
        };
        // f_L(1) = 1 and f_V(0) = 1 (to De Groote's fitted constants, within 1 %), f_PE(1)
        // near 0, f_PE(1.6) = 1 (e₀ = 0.6); concentric below isometric, eccentric above.
        assert!((at(&c.active_force_length, 1.0) - 1.0).abs() < 0.01);
        assert!((at(&c.force_velocity, 0.0) - 1.0).abs() < 0.01);
        assert!(at(&c.passive_force_length, 1.0).abs() < 0.02);
        assert!((at(&c.passive_force_length, 1.6) - 1.0).abs() < 1e-6);
        assert!(at(&c.force_velocity, -0.5) < 0.5 && at(&c.force_velocity, 0.5) > 1.2);
        assert!(c.active_force_length.x.len() == 29 && c.force_velocity.x.len() == 21);
    }
}
