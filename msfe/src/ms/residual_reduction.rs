//! Residual reduction by small, smooth changes of the kinematics, in the spirit of OpenSim's
//! RRA (Residual Reduction Algorithm; Delp et al. 2007): the motion is adjusted so that the
//! external loads it is given account for the whole body's dynamics, leaving the pelvis (the
//! model's root) no residual force or moment.
//!
//! With R_t(q, q̇, q̈) the root's generalized forces from inverse dynamics under the loads at
//! frame t (in body weights: forces / W, moments / (W·1 m)), and the change of each adjustable
//! coordinate c a smooth function δ_c(t) = Σ_k p_ck φ_k(t):
//!
//! ```text
//! minimise  Σ_t |R_t(q + δ, q̇ + δ̇, q̈ + δ̈)|²  +  κ² Σ_a Σ_{t∈a} |x_a(q + δ) − x_a(q) − c_a|²
//!           +  Σ_c λ_c Σ_t δ_c(t)²  +  μ Σ_c Σ_t (δ̈_c(t) T²)²
//! ```
//!
//! where the anchors a are body points that must move as the motion moved them while they
//! bear on a support (a planted foot's sole: x_a its position in ground), weighted by κ [per
//! m], each up to one constant offset c_a per interval of support (solved with p: a foot may
//! be placed elsewhere, but it may not slide while it bears). Gauss–Newton on p, the Jacobians
//! of R in (q, q̇, q̈) and of x_a in q of each frame by central differences; the λ and μ terms
//! are applied to each step's change (a Levenberg–Marquardt damping toward the motion of the
//! step before), so that many steps may move a coordinate further than one would.
//!
//! The basis φ: over a periodic repetition a constant and harmonics; over a repetition that
//! starts and ends at rest a constant and the uniform quintic B-splines whose supports lie
//! inside it, which vanish with their first four derivatives at their edges (so that the ends
//! stay still and no acceleration steps in) and reproduce any quintic inside (de Boor 1978). A
//! coordinate whose change would pass its limit has its whole change scaled down to the limit.
//!
//! # Departures from OpenSim's RRA
//! * RRA tracks the kinematics with computed muscle control and weak residual actuators and
//!   may move the torso's centre of mass; here the kinematics alone change, by least squares
//!   on smooth functions, and the model's mass properties are kept.
//!
//! Delp SL, Anderson FC, Arnold AS, Loan P, Habib A, John CT, Guendelman E, Thelen DG. OpenSim:
//! open-source software to create and analyze dynamic simulations of movement. *IEEE Trans
//! Biomed Eng* 54(11):1940–1950, 2007. de Boor C. *A Practical Guide to Splines*. Springer,
//! 1978.

use nalgebra::{DMatrix, DVector, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::fluit_2014::root_coordinates;
use super::inverse_dynamics::{BodyLoad, InverseDynamics};
use super::kinematics::Frame;
use super::model::{BodyId, CoordId, Model, MotionType};
use super::motion::{AccelerationMethod, Motion, MotionSettings};
use crate::io::sto::Table;
use crate::{MsfeError, Result};

/// A coordinate the reduction may change, with the weight λ of its change [per rad² or per
/// m², against residuals in body weights].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adjustable {
    pub coordinate: String,
    pub weight: f64,
}

/// A body point held where the motion put it over intervals of the repetition (a planted
/// foot's sole point while its support bears).
#[derive(Clone, Debug, PartialEq)]
pub struct Anchor {
    pub body: BodyId,
    /// In the body's frame [m].
    pub point: Vector3<f64>,
    /// [s].
    pub intervals: Vec<[f64; 2]>,
}

impl Anchor {
    /// The interval holding t.
    fn interval(&self, t: f64) -> Option<usize> {
        self.intervals.iter().position(|[a, b]| t >= *a && t <= *b)
    }
}

/// Settings of the reduction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReductionSettings {
    /// Highest frequency of the changes f [Hz]: over a periodic repetition of T seconds the
    /// harmonics up to it (⌊f T⌋ pairs, at least one), over one at rest quintic B-splines at
    /// knots 1/(3f) apart (3 f T − 5 of them, at least 2 and at most [`MAX_BASIS`]). Default
    /// 6 Hz, the cut-off at which gait kinematics are low-passed because movement lies below
    /// it (Winter DA 2009, *Biomechanics and Motor Control of Human Movement*, 4th ed., §3.4);
    /// a kneeplan choice of resolution (the changes of a 3 s lunge at 12 B-splines, 0.18 s
    /// apart, left residuals of 3.7 % of the peak force near its still ends, at 49 of them
    /// 1.3 %). Bounds [0.5, 20].
    pub max_frequency_hz: f64,
    /// μ, the weight of the changes' curvature. Default 1e-4. Bounds [0, ∞).
    pub smoothness_weight: f64,
    /// Gauss–Newton iterations. Default 6. Bounds [1, 50].
    pub iterations: usize,
    /// Largest change of a rotation [deg]. Default 10 (a kneeplan choice about OpenSim's RRA
    /// guidance of RMS changes under 2–5°: a larger change would be another movement).
    pub max_rotation_deg: f64,
    /// Largest change of a translation [m]. Default 0.05.
    pub max_translation_m: f64,
    /// κ, the weight of an anchor's displacement [per m, against residuals in body weights].
    /// Default 10 (a kneeplan choice: a planted point moved by 1 mm costs as much as a
    /// residual of 1 % of body weight). Bounds [0, ∞).
    pub anchor_weight: f64,
}

impl Default for ReductionSettings {
    fn default() -> Self {
        ReductionSettings {
            max_frequency_hz: 6.0,
            smoothness_weight: 1e-4,
            iterations: 6,
            max_rotation_deg: 10.0,
            max_translation_m: 0.05,
            anchor_weight: 10.0,
        }
    }
}

/// What the reduction did.
#[derive(Clone, Debug)]
pub struct Reduction {
    /// The kinematics with the changes (the table's units).
    pub kinematics: Table,
    /// Per adjusted coordinate, its largest change [deg or m].
    pub max_change: Vec<(String, f64)>,
    /// RMS over the repetition of |R_t| [body weights] before and after.
    pub rms_before: f64,
    pub rms_after: f64,
    pub iterations: usize,
}

/// Most basis functions per coordinate over a repetition at rest (a long hold's changes are
/// resolved more coarsely).
pub const MAX_BASIS: usize = 120;

impl ReductionSettings {
    /// Basis functions per coordinate besides the constant over a repetition of `duration_s`
    /// (harmonics counted in pairs).
    pub fn basis_count(&self, duration_s: f64, periodic: bool) -> usize {
        let ft = self.max_frequency_hz * duration_s;
        if periodic {
            2 * (ft.floor() as usize).max(1)
        } else {
            ((3.0 * ft).round() as usize)
                .saturating_sub(5)
                .clamp(2, MAX_BASIS)
        }
    }
}

/// Basis values, first and second time derivatives at t.
fn basis(t: f64, t0: f64, t1: f64, n: usize, periodic: bool) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    use std::f64::consts::PI;
    let period = t1 - t0;
    let mut v = vec![1.0];
    let mut d1 = vec![0.0];
    let mut d2 = vec![0.0];
    if periodic {
        for k in 1..=n.div_ceil(2) {
            let w = 2.0 * PI * k as f64 / period;
            let a = w * (t - t0);
            v.extend([a.cos(), a.sin()]);
            d1.extend([-w * a.sin(), w * a.cos()]);
            d2.extend([-w * w * a.cos(), -w * w * a.sin()]);
        }
    } else {
        // Uniform quintic B-splines whose supports lie within the repetition: each vanishes
        // with its first four derivatives at its support's ends, so the ends stay still and no
        // acceleration steps in; inside, they reproduce any quintic (a partition of unity).
        let h = period / (n + 5) as f64;
        for j in 0..n {
            let x = (t - t0) / h - j as f64;
            v.push(cardinal_quintic(x, 0));
            d1.push(cardinal_quintic(x, 1) / h);
            d2.push(cardinal_quintic(x, 2) / (h * h));
        }
    }
    (v, d1, d2)
}

/// The d-th derivative of the uniform quintic B-spline on knots 0, 1, …, 6 at x:
/// (1/(5−d)!) Σ_{k=0}^{6} (−1)^k C(6, k) (x − k)₊^{5−d}, zero outside (0, 6).
fn cardinal_quintic(x: f64, d: i32) -> f64 {
    if x <= 0.0 || x >= 6.0 {
        return 0.0;
    }
    const BINOMIAL: [f64; 7] = [1.0, 6.0, 15.0, 20.0, 15.0, 6.0, 1.0];
    let factorial = [120.0, 24.0, 6.0][d as usize];
    let sum: f64 = (0..7)
        .filter(|&k| x > k as f64)
        .map(|k| {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            sign * BINOMIAL[k] * (x - k as f64).powi(5 - d)
        })
        .sum();
    sum / factorial
}

/// What the motion is changed for: its loads, its repetition and the points that must stay.
pub struct Target<'a> {
    /// The external loads at (t, body poses).
    pub loads: &'a (dyn Fn(f64, &[Frame]) -> Vec<BodyLoad> + Sync),
    /// The repetition [s].
    pub t0: f64,
    pub t1: f64,
    pub periodic: bool,
    pub anchors: &'a [Anchor],
}

/// Reduces the root residuals of `kinematics` on `model` under the target's loads over its
/// repetition by changing `adjustable` coordinates, keeping its anchors in place.
pub fn reduce(
    model: &Model,
    kinematics: &Table,
    target: &Target,
    adjustable: &[Adjustable],
    settings: &ReductionSettings,
) -> Result<Reduction> {
    let Target {
        loads,
        t0,
        t1,
        periodic,
        anchors,
    } = *target;
    let bad = |parameter: &'static str, value: f64, expected: &str| MsfeError::InvalidParameter {
        component: "residual reduction".into(),
        parameter,
        value,
        expected: expected.into(),
    };
    if !(0.5..=20.0).contains(&settings.max_frequency_hz) {
        return Err(bad(
            "max_frequency_hz",
            settings.max_frequency_hz,
            "in [0.5, 20] Hz",
        ));
    }
    if !(1..=50).contains(&settings.iterations) {
        return Err(bad("iterations", settings.iterations as f64, "in [1, 50]"));
    }
    let n_basis = settings.basis_count(t1 - t0, periodic);
    let weight = model.bodies.iter().map(|b| b.mass).sum::<f64>() * model.gravity.norm();
    let root = root_coordinates(model);
    let coords: Vec<(usize, CoordId, f64, bool)> = adjustable
        .iter()
        .map(|a| {
            let c = model
                .coord_id(&a.coordinate)
                .ok_or_else(|| MsfeError::NotFound {
                    path: kinematics.path.clone(),
                    what: "coordinate",
                    name: a.coordinate.clone(),
                    context: " (to adjust; the model has no such coordinate)".into(),
                })?;
            let col =
                kinematics
                    .column_index(&a.coordinate)
                    .ok_or_else(|| MsfeError::NotFound {
                        path: kinematics.path.clone(),
                        what: "column",
                        name: a.coordinate.clone(),
                        context: " (a coordinate to adjust)".into(),
                    })?;
            let rot = model.coordinates[c.index()].motion_type != MotionType::Translational;
            Ok((col, c, a.weight, rot))
        })
        .collect::<Result<_>>()?;
    let nb = 1 + n_basis;
    let np = coords.len() * nb;
    // The anchors' offsets, three unknowns per anchor and interval, after the basis's.
    let mut first_offset = Vec::with_capacity(anchors.len());
    let mut n_offsets = 0;
    for a in anchors {
        first_offset.push(n_offsets);
        n_offsets += a.intervals.len();
    }
    let nu = np + 3 * n_offsets;
    let id = InverseDynamics::new(model);
    let motion = |kin: &Table| {
        Motion::from_table(
            model,
            kin,
            MotionSettings {
                lowpass_hz: -1.0,
                window: None,
                acceleration: AccelerationMethod::SecondDerivative,
            },
        )
    };
    let residual_at = |t: f64,
                       fk: &super::inverse_dynamics::FrameKinematics,
                       q: &[f64],
                       u: &[f64],
                       a: &[f64]|
     -> Vec<f64> {
        let ext = loads(t, &fk.poses);
        let tau = id.solve(fk, q, u, a, &ext);
        root.iter().map(|c| tau[c.index()] / weight).collect()
    };
    let kappa = settings.anchor_weight;
    // The offsets of the anchors that hold at t, in order.
    let holding = |t: f64| -> Vec<usize> {
        anchors
            .iter()
            .enumerate()
            .filter_map(|(i, a)| a.interval(t).map(|k| first_offset[i] + k))
            .collect()
    };
    // Each holding anchor's ground position at a frame, weighted.
    let anchored = |t: f64, poses: &[Frame]| -> Vec<f64> {
        anchors
            .iter()
            .filter(|a| a.interval(t).is_some())
            .flat_map(|a| {
                let x = poses[a.body.index()].point(&a.point) * kappa;
                [x.x, x.y, x.z]
            })
            .collect()
    };
    // The anchor rows of a frame: κ (x − x_home − c).
    let anchor_rows = |t: f64, x: &[f64], home: &[f64], c: &[f64]| -> Vec<f64> {
        let ids = holding(t);
        (0..x.len())
            .map(|i| x[i] - home[i] - kappa * c[3 * ids[i / 3] + i % 3])
            .collect()
    };
    let mut kin = kinematics.clone();
    let mut m = motion(&kin)?;
    let rows = m.rows_in(t0, t1);
    if rows.is_empty() {
        return Err(MsfeError::Invalid(format!(
            "{}: no frame in [{t0}, {t1}] s to reduce the residuals over",
            kinematics.path.display()
        )));
    }
    // The anchors' positions under the motion as given.
    let home: Vec<Vec<f64>> =
        m.q.iter()
            .zip(&m.time)
            .map(|(q, t)| anchored(*t, &id.frame_kinematics(q).poses))
            .collect();
    let cost = |m: &Motion, c: &[f64], rows: &[usize]| -> f64 {
        rows.par_iter()
            .map(|&r| {
                let fk = id.frame_kinematics(&m.q[r]);
                let res = residual_at(m.time[r], &fk, &m.q[r], &m.u[r], &m.udot[r]);
                let x = anchored(m.time[r], &fk.poses);
                res.iter().map(|v| v * v).sum::<f64>()
                    + anchor_rows(m.time[r], &x, &home[r], c)
                        .iter()
                        .map(|v| v * v)
                        .sum::<f64>()
            })
            .sum::<f64>()
    };
    let nrows = rows.len() as f64;
    let rms = |c: f64| (c / nrows).sqrt();
    let mut offsets = vec![0.0; 3 * n_offsets];
    let before = cost(&m, &offsets, &rows);
    let mut current = before;
    let mut total = vec![vec![0.0; kin.nrows()]; coords.len()];
    let mut iterations = 0;
    let period = t1 - t0;
    for _ in 0..settings.iterations {
        iterations += 1;
        // Per frame: residual and anchor rows, and their Jacobian in the basis coefficients.
        let blocks: Vec<(Vec<f64>, Vec<Vec<f64>>)> = rows
            .par_iter()
            .map(|&r| {
                let (t, q, u, a) = (m.time[r], &m.q[r], &m.u[r], &m.udot[r]);
                let fk = id.frame_kinematics(q);
                let mut r0 = residual_at(t, &fk, q, u, a);
                let nr = r0.len();
                r0.extend(anchor_rows(t, &anchored(t, &fk.poses), &home[r], &offsets));
                let rows_n = r0.len();
                let (b, b1, b2) = basis(t, t0, t1, n_basis, periodic);
                let mut g = vec![vec![0.0; nu]; rows_n];
                for (k, id) in holding(t).into_iter().enumerate() {
                    for i in 0..3 {
                        g[nr + 3 * k + i][np + 3 * id + i] = -kappa;
                    }
                }
                for (ci, (_, c, _, _)) in coords.iter().enumerate() {
                    let k = c.index();
                    let mut d = [vec![0.0; rows_n], vec![0.0; nr], vec![0.0; nr]];
                    for (which, h) in [(0usize, 1e-5), (1, 1e-4), (2, 1e-3)] {
                        let mut s = [q.to_vec(), u.to_vec(), a.to_vec()];
                        let eval = |s: &[Vec<f64>; 3]| -> Vec<f64> {
                            if which == 0 {
                                let fk = id.frame_kinematics(&s[0]);
                                let mut v = residual_at(t, &fk, &s[0], &s[1], &s[2]);
                                v.extend(anchored(t, &fk.poses));
                                v
                            } else {
                                // q is the frame's: its kinematics hold.
                                residual_at(t, &fk, &s[0], &s[1], &s[2])
                            }
                        };
                        s[which][k] += h;
                        let p = eval(&s);
                        s[which][k] -= 2.0 * h;
                        let n = eval(&s);
                        for i in 0..d[which].len() {
                            d[which][i] = (p[i] - n[i]) / (2.0 * h);
                        }
                    }
                    for i in 0..rows_n {
                        for j in 0..nb {
                            let mut v = d[0][i] * b[j];
                            if i < nr {
                                v += d[1][i] * b1[j] + d[2][i] * b2[j];
                            }
                            g[i][ci * nb + j] = v;
                        }
                    }
                }
                (r0, g)
            })
            .collect();
        let mut ata = DMatrix::<f64>::zeros(nu, nu);
        let mut atb = DVector::<f64>::zeros(nu);
        // Each row touches the few basis functions alive at its frame: sum over those only.
        let mut nonzero = Vec::with_capacity(nu);
        for (r0, g) in &blocks {
            for (i, row) in g.iter().enumerate() {
                nonzero.clear();
                nonzero.extend((0..nu).filter(|&a| row[a] != 0.0));
                for &a in &nonzero {
                    atb[a] -= row[a] * r0[i];
                    for &b in &nonzero {
                        ata[(a, b)] += row[a] * row[b];
                    }
                }
            }
        }
        // The change's size and curvature over the frames, from the basis.
        for &r in &rows {
            let (b, _, b2) = basis(m.time[r], t0, t1, n_basis, periodic);
            let alive: Vec<usize> = (0..nb).filter(|&a| b[a] != 0.0 || b2[a] != 0.0).collect();
            for (ci, (_, _, lambda, _)) in coords.iter().enumerate() {
                for &a in &alive {
                    for &c in &alive {
                        ata[(ci * nb + a, ci * nb + c)] += lambda * b[a] * b[c]
                            + settings.smoothness_weight * period.powi(4) * b2[a] * b2[c];
                    }
                }
            }
        }
        // An offset no frame sees (an interval outside the repetition) stays zero.
        for i in np..nu {
            ata[(i, i)] += 1e-9;
        }
        let Some(p) = ata.cholesky().map(|ch| ch.solve(&atb)) else {
            break;
        };
        // Backtracking on the step; a coordinate whose change would pass its limit has its
        // whole change scaled down to the limit (a projection onto the limits).
        let mut step = 1.0;
        let mut accepted = false;

        for _ in 0..8 {
            let mut next = kinematics.clone();
            let mut change = total.clone();
            for (ri, time) in kin.time.iter().enumerate() {
                let t = time.clamp(t0, t1);
                let (b, _, _) = basis(if periodic { *time } else { t }, t0, t1, n_basis, periodic);
                for (ci, (_, _, _, rot)) in coords.iter().enumerate() {
                    let d: f64 = (0..nb).map(|j| b[j] * p[ci * nb + j]).sum::<f64>() * step;
                    change[ci][ri] += if *rot && kin.in_degrees {
                        d.to_degrees()
                    } else {
                        d
                    };
                }
            }
            for (ci, (col, _, _, rot)) in coords.iter().enumerate() {
                let limit = match (*rot, kin.in_degrees) {
                    (true, true) => settings.max_rotation_deg,
                    (true, false) => settings.max_rotation_deg.to_radians(),
                    (false, _) => settings.max_translation_m,
                };
                let worst = change[ci].iter().fold(0.0f64, |a, v| a.max(v.abs()));
                if worst > limit {
                    let k = limit / worst;
                    change[ci].iter_mut().for_each(|v| *v *= k);
                }
                for (x, d) in next.columns[*col].iter_mut().zip(&change[ci]) {
                    *x += d;
                }
            }
            let c_next: Vec<f64> = offsets
                .iter()
                .zip(p.iter().skip(np))
                .map(|(c, dc)| c + step * dc)
                .collect();
            let mn = motion(&next)?;
            let c = cost(&mn, &c_next, &rows);

            if c < current {
                kin = next;
                m = mn;
                current = c;
                total = change;
                offsets = c_next;
                accepted = true;
                break;
            }
            step *= 0.5;
        }
        if !accepted {
            break;
        }
    }
    let max_change = coords
        .iter()
        .enumerate()
        .map(|(ci, _)| {
            (
                adjustable[ci].coordinate.clone(),
                total[ci].iter().fold(0.0f64, |a, v| a.max(v.abs())),
            )
        })
        .collect();
    Ok(Reduction {
        kinematics: kin,
        max_change,
        rms_before: rms(before),
        rms_after: rms(current),
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ms::testing::{free_box, FREE_BOX_COORDINATES};

    const G: f64 = 9.80665;

    /// A 10 kg box on a free joint and a motion that lifts it by 2 cm and sets it down over
    /// 1 s (ty = 0.1 + 0.02 sin⁴πt), starting and ending at rest (still, unaccelerated).
    fn lifted_box() -> (Model, Table) {
        let model = free_box([0.0; 3]);
        let names = FREE_BOX_COORDINATES;
        let mut table = Table::new("lift", names.iter().map(|n| n.to_string()).collect());
        // Still for 0.2 s either side, as a trial's rest before and after its repetition.
        for k in -20..=120 {
            let t = k as f64 * 0.01;
            let lift = 0.02 * (std::f64::consts::PI * t.clamp(0.0, 1.0)).sin().powi(4);
            table.push_row(t, &[0.0, 0.0, 0.0, 0.0, 0.1 + lift, 0.0]);
        }
        (model, table)
    }

    /// The box's weight carried at its centre, as if it stood still: the lift is the residual.
    fn standing(model: &Model) -> impl Fn(f64, &[Frame]) -> Vec<BodyLoad> + Sync {
        let b = model.body_id("box").unwrap();
        move |_, poses: &[Frame]| {
            vec![BodyLoad {
                body: b,
                force: Vector3::new(0.0, 10.0 * G, 0.0),
                point: poses[b.index()].p,
                torque: Vector3::zeros(),
            }]
        }
    }

    /// The box's repetition, 0 to 1 s at rest.
    fn over_one_second<'a>(
        loads: &'a (dyn Fn(f64, &[Frame]) -> Vec<BodyLoad> + Sync),
        anchors: &'a [Anchor],
    ) -> Target<'a> {
        Target {
            loads,
            t0: 0.0,
            t1: 1.0,
            periodic: false,
            anchors,
        }
    }

    fn lift_only() -> Vec<Adjustable> {
        vec![Adjustable {
            coordinate: "ty".into(),
            weight: 1e-3,
        }]
    }

    #[test]
    fn a_motion_the_loads_cannot_carry_is_flattened() {
        let (model, table) = lifted_box();
        let loads = standing(&model);
        let target = over_one_second(&loads, &[]);
        let r = reduce(
            &model,
            &table,
            &target,
            &lift_only(),
            &ReductionSettings::default(),
        )
        .unwrap();
        // The lift's acceleration peaks at 0.02·4π² ≈ 0.8 m/s² (8 % of g): the residual.
        assert!(r.rms_before > 0.02, "{r:?}");
        // Thirteen quintic B-splines follow sin⁴ to about 2 % of its acceleration (the change's
        // cost and curvature weight take a little more).
        assert!(
            r.rms_after < 0.05 * r.rms_before,
            "{} -> {}",
            r.rms_before,
            r.rms_after
        );
        // The lift is taken out of the motion: the box stays at its start's height (the
        // change may carry a constant, which costs the dynamics nothing), within 1 mm.
        let ty = &r.kinematics.columns[4];
        assert!(
            ty[20..=120].iter().all(|y| (y - ty[20]).abs() < 1e-3),
            "{ty:?}"
        );
    }

    #[test]
    fn an_anchored_point_keeps_its_path_up_to_one_offset() {
        let (model, table) = lifted_box();
        let loads = standing(&model);
        let anchors = [Anchor {
            body: model.body_id("box").unwrap(),
            point: Vector3::zeros(),
            intervals: vec![[0.0, 1.0]],
        }];
        let target = over_one_second(&loads, &anchors);
        let settings = ReductionSettings {
            anchor_weight: 1e3,
            ..Default::default()
        };
        let r = reduce(&model, &table, &target, &lift_only(), &settings).unwrap();
        // Held (κ = 1000 per m: 1 mm costs a residual of a body weight), the box keeps its lift:
        // the change stays well under a millimetre and the residual stays.
        assert!(r.max_change[0].1 < 1e-3, "{:?}", r.max_change);
        assert!(r.rms_after > 0.9 * r.rms_before);
    }

    #[test]
    fn the_basis_resolves_changes_up_to_its_frequency() {
        let s = ReductionSettings::default();
        // Walking's 1.07 s stride: six harmonics (up to 5.6 Hz); a 3 s lunge: 49 B-splines
        // 1/18 s apart; a 1 s rise: 13; a minute's hold: capped.
        assert_eq!(s.basis_count(1.074, true), 12);
        assert_eq!(s.basis_count(3.0, false), 49);
        assert_eq!(s.basis_count(1.0, false), 13);
        assert_eq!(s.basis_count(60.0, false), MAX_BASIS);
        assert_eq!(s.basis_count(0.1, true), 2);
        assert_eq!(s.basis_count(0.1, false), 2);
        let (model, table) = lifted_box();
        let loads = standing(&model);
        let target = over_one_second(&loads, &[]);
        for (settings, name) in [
            (
                ReductionSettings {
                    max_frequency_hz: 0.1,
                    ..Default::default()
                },
                "max_frequency_hz",
            ),
            (
                ReductionSettings {
                    iterations: 0,
                    ..Default::default()
                },
                "iterations",
            ),
        ] {
            let e = reduce(&model, &table, &target, &lift_only(), &settings)
                .unwrap_err()
                .to_string();
            assert!(e.contains(name), "{e}");
        }
    }

    #[test]
    fn rest_splines_vanish_with_their_slopes_at_the_ends_and_harmonics_are_periodic() {
        for t in [-0.1, 0.0, 2.0, 2.1] {
            let (v, d1, d2) = basis(t, 0.0, 2.0, 6, false);
            // The constant, then splines that are still at and beyond the repetition's ends.
            assert_eq!(v.len(), 7);
            assert!((v[0] - 1.0).abs() < 1e-15);
            for k in 1..v.len() {
                assert!(v[k].abs() < 1e-12 && d1[k].abs() < 1e-12 && d2[k].abs() < 1e-9);
            }
        }
        // Where all six overlap, they sum to one (a partition of unity); towards the ends less.
        let sum = |t: f64| basis(t, 0.0, 2.0, 6, false).0[1..].iter().sum::<f64>();
        assert!((sum(1.0) - 1.0).abs() < 1e-12 && sum(0.5) > 0.5 && sum(0.5) < 1.0);
        let (a, a1, _) = basis(0.3, 0.0, 2.0, 6, true);
        let (b, b1, _) = basis(2.3, 0.0, 2.0, 6, true);
        for k in 0..a.len() {
            assert!((a[k] - b[k]).abs() < 1e-12 && (a1[k] - b1[k]).abs() < 1e-9);
        }
        // Derivatives of the splines against central differences.
        let h = 1e-5;
        for t in [0.2, 0.9, 1.75] {
            let (p, p1, _) = basis(t + h, 0.0, 2.0, 6, false);
            let (mm, m1, _) = basis(t - h, 0.0, 2.0, 6, false);
            let (_, d1, d2) = basis(t, 0.0, 2.0, 6, false);
            for k in 1..p.len() {
                assert!(
                    ((p[k] - mm[k]) / (2.0 * h) - d1[k]).abs() < 1e-6,
                    "{k} at {t}"
                );
                assert!(
                    ((p1[k] - m1[k]) / (2.0 * h) - d2[k]).abs() < 1e-4,
                    "{k} at {t}"
                );
            }
        }
    }
}
