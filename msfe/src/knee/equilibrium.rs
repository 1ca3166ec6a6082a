//! Quasi-static equilibrium of the knee's secondary coordinates, as COMAK computes it
//! (Smith, Brandon & Thelen 2018): knee flexion and every other coordinate follow the motion;
//! the five secondary tibiofemoral and six patellofemoral coordinates s are those where the
//! generalized forces of muscles, ligaments, articular contact, reserve actuators, coordinate
//! springs and dampers, gravity, inertia and external loads balance with zero secondary
//! accelerations:
//!
//! r(s) = τ_app(q, u) − τ_ID(q, u, u̇) = 0 on the secondary coordinates, with
//! τ_ID = M u̇ + C − G − Jᵀ w_app (inverse dynamics with every body load applied) and τ_app
//! the generalized forces applied directly to coordinates (reserve actuators, and the
//! `SpringGeneralizedForce`s: −k (q − q₀) − c u).
//!
//! The secondary speeds are zero, or, given the frame before (s_prev, Δt), u_s =
//! (s − s_prev)/Δt, as COMAK sets them once a frame's iterate is found
//! (`COMAKTool::setStateFromComakParameters`): the coordinate dampers (c u_s) and the
//! velocity terms of inertia then act, and r depends on s through u_s too.
//!
//! The solver is Newton's method with a backtracking line search on ½|W r|² (W scales
//! moments by 1/(0.05 m) so that 1 N·m weighs as 20 N, about a knee's lever arm), falling
//! back to Levenberg–Marquardt steps of growing damping when the Newton direction does not
//! descend. The Jacobian is taken afresh at every iterate: the articular contact's part from
//! the contact law's analytic derivative with respect to the target's motion relative to the
//! casting mesh, chained through the coordinates' unit twists
//! (∂r/∂s_k ∋ Jᵀ (∂w/∂x) ẋ_k, ẋ_k = (R_Cᵀ(ω_T − ω_C), R_Cᵀ(ṗ_T − ṗ_C − ω_C × (p_T − p_C)))),
//! the rest (muscles, ligaments, springs, dampers, inertia, and the contact wrenches carried
//! along by their bodies) by forward differences with the contact wrenches held.
//! Converged when every force residual is below `force_tol` [N] and every moment residual
//! below `moment_tol` [N·m].
//!
//! Smith CR, Brandon SCE, Thelen DG. Can altered neuromuscular coordination restore soft
//! tissue loading patterns in anterior cruciate ligament and menisci deficient knees during
//! walking? *J Biomech* 82:124–133, 2019 (COMAK as used there); Lenhart RL et al. 2015.
//!
//! Departures: COMAK solves muscle activations and secondary coordinates together; here the
//! muscle forces are inputs (from `kneeplan ms` or COMAK itself), so only equilibrium is
//! solved. COMAK's own damping penalty (`comak_damping`, on the change from the iteration's
//! start) vanishes as its iterations converge and does not enter. Ligament damping is left
//! out: JAM's 0.003 N·s per unit strain gives below 0.01 N at walking's strain rates.
//! `CoordinateLimitForce`s are not applied.

use nalgebra::{DMatrix, DVector, Vector3};
use serde::{Deserialize, Serialize};

use super::smith_2018::{ContactJacobian, Wrench};
use crate::ligament::blankevoort_1991::Blankevoort1991;
use crate::ms::inverse_dynamics::{BodyLoad, FrameKinematics, InverseDynamics};
use crate::ms::kinematics::Frame;
use crate::ms::model::{BodyId, CoordId, Model, MotionType, PassiveForce};
use crate::ms::path::{path_length, point_position, NodeSite, UnitTension};

/// One contact pair's loads at given body poses: a wrench on each mesh's body, in the casting
/// mesh's axes, and optionally their derivative with respect to the target's motion relative
/// to the casting mesh ([`ContactJacobian`]: a rotation δθ about the target frame's origin and
/// a translation δt, both in casting axes).
#[derive(Clone, Debug)]
pub struct ContactLoad {
    pub casting_body: BodyId,
    /// The casting mesh frame in its body's frame.
    pub casting_offset: Frame,
    /// On the casting body, moment about the casting frame's origin.
    pub casting: Wrench,
    pub target_body: BodyId,
    pub target_offset: Frame,
    /// On the target body, moment about the target frame's origin.
    pub target: Wrench,
    pub jacobian: Option<ContactJacobian>,
}

impl ContactLoad {
    /// The casting and target mesh frames in ground at body poses `poses`.
    pub fn frames(&self, poses: &[Frame]) -> (Frame, Frame) {
        (
            poses[self.casting_body.index()].compose(&self.casting_offset),
            poses[self.target_body.index()].compose(&self.target_offset),
        )
    }

    /// The wrenches as body loads in ground at body poses `poses` (the wrenches held in the
    /// casting axes).
    pub fn add_loads(&self, poses: &[Frame], loads: &mut Vec<BodyLoad>) {
        let (cf, tf) = self.frames(poses);
        for (body, frame, w) in [
            (self.casting_body, cf, &self.casting),
            (self.target_body, tf, &self.target),
        ] {
            loads.push(BodyLoad {
                body,
                force: cf.r * w.force,
                point: frame.p,
                torque: cf.r * w.moment,
            });
        }
    }
}

/// Articular contact as the equilibrium sees it: pair wrenches at given poses.
pub trait JointContact: Sync {
    /// The contact loads at body poses `poses`, with their derivatives when `jacobian`.
    fn loads(&self, poses: &[Frame], jacobian: bool) -> crate::Result<Vec<ContactLoad>>;
}

/// Solver settings.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct EquilibriumSettings {
    /// Largest force residual accepted [N].
    pub force_tol: f64,
    /// Largest moment residual accepted [N·m].
    pub moment_tol: f64,
    /// Newton iterations per frame.
    pub max_iterations: usize,
    /// Finite-difference steps [rad] and [m].
    pub step_rotation: f64,
    pub step_translation: f64,
    /// Largest change of a coordinate per Newton step [rad] and [m].
    pub max_step_rotation: f64,
    pub max_step_translation: f64,
    /// The secondary speeds of a trial's frames after the first (default: COMAK's).
    #[serde(default)]
    pub secondary_speeds: SecondarySpeeds,
}

/// The secondary coordinates' speeds in a trial's frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SecondarySpeeds {
    /// Zero: static equilibrium at each frame.
    Zero,
    /// (s − s_prev)/Δt from the frame before's solution, as COMAK sets them
    /// (`COMAKTool::setStateFromComakParameters`): the coordinate springs' viscosity and the
    /// velocity terms of inertia act on them.
    #[default]
    BackwardDifference,
}

impl Default for EquilibriumSettings {
    fn default() -> Self {
        EquilibriumSettings {
            force_tol: 1.0,
            moment_tol: 0.05,
            max_iterations: 60,
            step_rotation: 1e-5,
            step_translation: 1e-6,
            max_step_rotation: 0.05,
            max_step_translation: 0.002,
            secondary_speeds: SecondarySpeeds::default(),
        }
    }
}

/// Moment-to-force weight [1/m] of the merit function.
const MOMENT_WEIGHT: f64 = 1.0 / 0.05;

/// An external load in ground: (body, force [N], point [m], torque [N·m]).
pub type ExternalLoad = (BodyId, Vector3<f64>, Vector3<f64>, Vector3<f64>);

/// The loads of one frame that do not depend on the secondary coordinates' values.
#[derive(Clone, Debug, Default)]
pub struct FrameInputs {
    /// Every coordinate [rad or m]; the secondary entries are the starting guess.
    pub q: Vec<f64>,
    pub u: Vec<f64>,
    pub udot: Vec<f64>,
    /// Tension of each muscle of the model [N] (0 for muscles the input does not name).
    pub muscle_force: Vec<f64>,
    /// Generalized forces applied directly to each coordinate [N or N·m] (reserve actuators).
    pub coordinate_force: Vec<f64>,
    /// External loads in ground at this frame (ground reactions).
    pub external: Vec<ExternalLoad>,
    /// The frame before, when the secondary speeds are taken from it (see
    /// [`SecondarySpeeds`]); none: they are zero.
    pub previous: Option<PreviousFrame>,
}

/// The solution of the frame before and the time since.
#[derive(Clone, Debug, Default)]
pub struct PreviousFrame {
    /// Every coordinate [rad or m] (the secondary ones are used).
    pub q: Vec<f64>,
    /// Δt [s], > 0.
    pub dt: f64,
}

/// Ligament and muscle tensions and the residual at a solution.
#[derive(Clone, Debug, Default)]
pub struct FrameResult {
    pub q: Vec<f64>,
    pub residual: Vec<f64>,
    pub iterations: usize,
    pub converged: bool,
    pub ligament_force: Vec<f64>,
    /// Why the frame could not be evaluated, when it could not.
    pub error: Option<String>,
}

/// The knee's secondary-coordinate equilibrium on a model.
#[derive(Clone)]
pub struct Equilibrium<'m> {
    pub model: &'m Model,
    pub secondary: Vec<CoordId>,
    pub settings: EquilibriumSettings,
    id: InverseDynamics<'m>,
    /// Muscles whose paths reach a body moved by a secondary coordinate.
    acting: Vec<usize>,
    /// Ligaments likewise.
    ligaments: Vec<usize>,
    /// For each secondary coordinate, the bodies it moves (its joint's child and below).
    moves: Vec<Vec<bool>>,
}

/// The bodies joint `j0` moves: its child and every body below (joints listed parents first).
fn moved_by(model: &Model, j0: usize) -> Vec<bool> {
    let mut moved = vec![false; model.bodies.len()];
    for (j, joint) in model.joints.iter().enumerate() {
        if j == j0 || moved[joint.parent.index()] {
            moved[joint.child.index()] = true;
        }
    }
    moved
}

impl<'m> Equilibrium<'m> {
    /// The equilibrium of the `secondary` coordinates of `model`.
    pub fn new(model: &'m Model, secondary: Vec<CoordId>, settings: EquilibriumSettings) -> Self {
        // For each joint of a secondary coordinate, the bodies it moves; a path matters when
        // its points and wrap surfaces lie both inside and outside one of these sets (a path
        // within one set pulls its bodies together and does no work on its joint, and one
        // wholly outside loads no body the joint moves).
        let mut joints: Vec<usize> = secondary
            .iter()
            .map(|c| model.coordinates[c.index()].joint)
            .collect();
        joints.sort_unstable();
        joints.dedup();
        let moved_sets: Vec<Vec<bool>> = joints.iter().map(|&j| moved_by(model, j)).collect();
        let reaches = |path: &crate::ms::model::GeometryPath| {
            let bodies: Vec<BodyId> = path
                .points
                .iter()
                .map(crate::ms::path::point_body)
                .chain(path.wraps.iter().map(|w| w.body))
                .collect();
            moved_sets.iter().any(|moved| {
                bodies.iter().any(|b| moved[b.index()]) && bodies.iter().any(|b| !moved[b.index()])
            })
        };
        let acting = (0..model.muscles.len())
            .filter(|&i| model.muscles[i].enabled && reaches(&model.muscles[i].path))
            .collect();
        let ligaments = (0..model.ligaments.len())
            .filter(|&i| model.ligaments[i].enabled && reaches(&model.ligaments[i].path))
            .collect();
        let moves = secondary
            .iter()
            .map(|c| moved_by(model, model.coordinates[c.index()].joint))
            .collect();
        Equilibrium {
            model,
            secondary,
            settings,
            id: InverseDynamics::new(model),
            acting,
            ligaments,
            moves,
        }
    }

    fn is_rotation(&self, k: usize) -> bool {
        self.model.coordinates[self.secondary[k].index()].motion_type != MotionType::Translational
    }

    /// Adds the loads of a path under tension `t` to `loads`.
    fn path_loads(
        &self,
        path: &crate::ms::model::GeometryPath,
        t: f64,
        poses: &[Frame],
        q: &[f64],
        scratch: &mut Vec<Vector3<f64>>,
        loads: &mut Vec<BodyLoad>,
    ) {
        if t == 0.0 {
            return;
        }
        let ut = UnitTension::new(self.model, path, poses, q, scratch);
        for (site, f) in &ut.nodes {
            let (body, point) = match site {
                NodeSite::PathPoint(i) => (
                    crate::ms::path::point_body(&path.points[*i]),
                    point_position(&path.points[*i], poses, q),
                ),
                NodeSite::OnBody { body, location } => (*body, poses[body.index()].point(location)),
            };
            loads.push(BodyLoad {
                body,
                force: t * f,
                point,
                torque: Vector3::zeros(),
            });
        }
    }

    /// Ligament tensions [N] at q (zero speeds).
    pub fn ligament_forces(&self, q: &[f64]) -> Vec<f64> {
        let mut poses = Vec::new();
        self.id.kinematics().body_poses(self.model, q, &mut poses);
        let mut scratch = Vec::new();
        self.model
            .ligaments
            .iter()
            .map(|l| {
                let len = path_length(self.model, &l.path, &poses, q, &mut scratch);
                Blankevoort1991::force(&l.params, len, 0.0)
            })
            .collect()
    }

    /// The residual on the secondary coordinates at q.
    pub fn residual(
        &self,
        q: &[f64],
        inputs: &FrameInputs,
        contact: &dyn JointContact,
    ) -> crate::Result<Vec<f64>> {
        let (r, _) = self.evaluate(q, inputs, Contact::Live(contact, false))?;
        Ok(r)
    }

    /// The residual at q with the contact loads evaluated there (with their derivatives
    /// when asked) or held at given wrenches.
    fn evaluate(
        &self,
        q: &[f64],
        inputs: &FrameInputs,
        contact: Contact<'_>,
    ) -> crate::Result<(Vec<f64>, Point)> {
        let fk: FrameKinematics = self.id.frame_kinematics(q);
        let contact_loads = match contact {
            Contact::Live(c, jacobian) => c.loads(&fk.poses, jacobian)?,
            Contact::Held(c) => c.to_vec(),
        };
        let loads = self.body_loads(q, &fk, inputs, &contact_loads, None);
        let (u, udot) = self.speeds(q, inputs);
        let tau = self.id.solve(&fk, q, &u, &udot, &loads);
        let (elastic, viscous) = self.springs(q, &u);
        let r: Vec<f64> = self
            .secondary
            .iter()
            .map(|c| {
                let k = c.index();
                inputs.coordinate_force[k] + elastic[k] + viscous[k] - tau[k]
            })
            .collect();
        if r.iter().any(|v| !v.is_finite()) {
            return Err(crate::MsfeError::Invalid(format!(
                "non-finite equilibrium residual {r:?}"
            )));
        }
        Ok((
            r,
            Point {
                q: q.to_vec(),
                fk,
                contact: contact_loads,
            },
        ))
    }

    /// Every body load at q: acting muscles, acting ligaments, the contact loads and the
    /// external loads, in that order; with `groups`, each source's label and first load's
    /// index.
    fn body_loads(
        &self,
        q: &[f64],
        fk: &FrameKinematics,
        inputs: &FrameInputs,
        contact: &[ContactLoad],
        mut groups: Option<&mut Vec<(String, usize)>>,
    ) -> Vec<BodyLoad> {
        let m = self.model;
        let mut loads = Vec::new();
        let mut scratch = Vec::new();
        let mut mark = |label: &dyn Fn() -> String, at: usize| {
            if let Some(g) = groups.as_deref_mut() {
                g.push((label(), at));
            }
        };
        for &i in &self.acting {
            mark(&|| format!("muscle {}", m.muscles[i].name), loads.len());
            self.path_loads(
                &m.muscles[i].path,
                inputs.muscle_force[i],
                &fk.poses,
                q,
                &mut scratch,
                &mut loads,
            );
        }
        for &i in &self.ligaments {
            let l = &m.ligaments[i];
            mark(&|| format!("ligament {}", l.name), loads.len());
            let len = path_length(m, &l.path, &fk.poses, q, &mut scratch);
            let t = Blankevoort1991::force(&l.params, len, 0.0);
            self.path_loads(&l.path, t, &fk.poses, q, &mut scratch, &mut loads);
        }
        for (k, c) in contact.iter().enumerate() {
            mark(&|| format!("contact {k}"), loads.len());
            c.add_loads(&fk.poses, &mut loads);
        }
        mark(&|| "external loads".to_string(), loads.len());
        for (body, force, point, torque) in &inputs.external {
            loads.push(BodyLoad {
                body: *body,
                force: *force,
                point: *point,
                torque: *torque,
            });
        }
        loads
    }

    /// The residual at q split by source, each a generalized force on the secondary
    /// coordinates [N or N·m]: every acting muscle and ligament, each contact pair
    /// (`contact k`, in the order `contact` gives them), the external loads, the coordinate
    /// actuators (reserves), the coordinate springs' stiffness and their viscosity, gravity
    /// and inertia (M u̇ + C with the secondary accelerations zero). They sum to
    /// [`Equilibrium::residual`].
    pub fn contributions(
        &self,
        q: &[f64],
        inputs: &FrameInputs,
        contact: &dyn JointContact,
    ) -> crate::Result<Vec<(String, Vec<f64>)>> {
        let m = self.model;
        let fk = self.id.frame_kinematics(q);
        let contact_loads = contact.loads(&fk.poses, false)?;
        let mut groups = Vec::new();
        let loads = self.body_loads(q, &fk, inputs, &contact_loads, Some(&mut groups));
        let secondary =
            |tau: &[f64]| -> Vec<f64> { self.secondary.iter().map(|c| tau[c.index()]).collect() };
        let mut out = Vec::new();
        for (g, (label, start)) in groups.iter().enumerate() {
            let end = groups.get(g + 1).map_or(loads.len(), |n| n.1);
            let mut tau = vec![0.0; m.nq()];
            for l in &loads[*start..end] {
                self.id
                    .add_body_wrench(&fk, l.body, &l.force, &l.point, &l.torque, &mut tau);
            }
            out.push((label.clone(), secondary(&tau)));
        }
        out.push((
            "coordinate actuators".to_string(),
            secondary(&inputs.coordinate_force),
        ));
        let (u, udot) = self.speeds(q, inputs);
        let (elastic, viscous) = self.springs(q, &u);
        out.push(("coordinate springs".to_string(), secondary(&elastic)));
        out.push(("coordinate dampers".to_string(), secondary(&viscous)));
        let zero = vec![0.0; m.nq()];
        let weight = self.id.solve(&fk, q, &zero, &zero, &[]);
        let moving = self.id.solve(&fk, q, &u, &udot, &[]);
        out.push((
            "gravity".to_string(),
            secondary(&weight).iter().map(|v| -v).collect(),
        ));
        out.push((
            "inertia".to_string(),
            secondary(&moving)
                .iter()
                .zip(secondary(&weight))
                .map(|(a, b)| b - a)
                .collect(),
        ));
        Ok(out)
    }

    /// The motion's speeds and accelerations at q: the secondary speeds (s − s_prev)/Δt with
    /// a frame before, else zero, and the secondary accelerations zero.
    fn speeds(&self, q: &[f64], inputs: &FrameInputs) -> (Vec<f64>, Vec<f64>) {
        let mut u = inputs.u.clone();
        let mut udot = inputs.udot.clone();
        for c in &self.secondary {
            let k = c.index();
            u[k] = inputs
                .previous
                .as_ref()
                .map_or(0.0, |p| (q[k] - p.q[k]) / p.dt);
            udot[k] = 0.0;
        }
        (u, udot)
    }

    /// The coordinate springs' generalized forces at q, u: stiffness and viscosity apart.
    fn springs(&self, q: &[f64], u: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let nq = self.model.nq();
        let (mut elastic, mut viscous) = (vec![0.0; nq], vec![0.0; nq]);
        for p in &self.model.passive_forces {
            if let PassiveForce::SpringGeneralized {
                coordinate,
                stiffness,
                rest_length,
                viscosity,
                ..
            } = p
            {
                let k = coordinate.index();
                elastic[k] -= stiffness * (q[k] - rest_length);
                viscous[k] -= viscosity * u[k];
            }
        }
        (elastic, viscous)
    }

    fn converged(&self, r: &[f64]) -> bool {
        r.iter().enumerate().all(|(k, v)| {
            v.abs()
                <= if self.is_rotation(k) {
                    self.settings.moment_tol
                } else {
                    self.settings.force_tol
                }
        })
    }

    fn merit(&self, r: &[f64]) -> f64 {
        0.5 * r
            .iter()
            .enumerate()
            .map(|(k, v)| {
                let w = if self.is_rotation(k) {
                    MOMENT_WEIGHT
                } else {
                    1.0
                };
                (w * v).powi(2)
            })
            .sum::<f64>()
    }

    fn step(&self, k: usize) -> f64 {
        if self.is_rotation(k) {
            self.settings.step_rotation
        } else {
            self.settings.step_translation
        }
    }

    /// Forward-difference Jacobian of the residual with respect to the secondary coordinates
    /// (every column a full evaluation, contact included).
    pub fn jacobian(
        &self,
        q: &[f64],
        r0: &[f64],
        inputs: &FrameInputs,
        contact: &dyn JointContact,
    ) -> DMatrix<f64> {
        use rayon::prelude::*;
        let n = self.secondary.len();
        let cols: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            .map(|k| {
                let h = self.step(k);
                let mut qp = q.to_vec();
                qp[self.secondary[k].index()] += h;
                match self.residual(&qp, inputs, contact) {
                    Ok(rp) => rp.iter().zip(r0).map(|(a, b)| (a - b) / h).collect(),
                    Err(_) => vec![0.0; n],
                }
            })
            .collect();
        DMatrix::from_fn(n, n, |i, j| cols[j][i])
    }

    /// The Jacobian at q with the contact wrenches' own change taken from their analytic
    /// derivative: with the contact loads held at their wrenches in the casting axes, the
    /// residual is differenced forwards (muscles, ligaments, springs, inertia and the motion
    /// of the held wrenches with their bodies); to that adds the generalized force of
    /// J_c ẋ_k, ẋ_k the target's motion relative to the casting mesh per unit of coordinate
    /// k (δθ = R_Cᵀ(ω_T − ω_C), δt = R_Cᵀ(ṗ_T − ṗ_C − ω_C × (p_T − p_C)) from the
    /// coordinate's unit twist on each body it moves).
    pub fn jacobian_semi_analytic(
        &self,
        q: &[f64],
        r0: &[f64],
        inputs: &FrameInputs,
        contact: &dyn JointContact,
    ) -> crate::Result<DMatrix<f64>> {
        let (_, at) = self.evaluate(q, inputs, Contact::Live(contact, true))?;
        Ok(self.jacobian_at(&at, r0, inputs))
    }

    fn jacobian_at(&self, at: &Point, r0: &[f64], inputs: &FrameInputs) -> DMatrix<f64> {
        use rayon::prelude::*;
        let n = self.secondary.len();
        let nq = self.model.nq();
        let poses = &at.fk.poses;
        let cols: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            .map(|k| {
                let h = self.step(k);
                let mut qp = at.q.clone();
                let ck = self.secondary[k].index();
                qp[ck] += h;
                let mut col = match self.evaluate(&qp, inputs, Contact::Held(&at.contact)) {
                    Ok((rp, _)) => rp.iter().zip(r0).map(|(a, b)| (a - b) / h).collect(),
                    Err(_) => vec![0.0; n],
                };
                let moves = &self.moves[k];
                let (w, v) = (at.fk.twist_w[ck], at.fk.twist_v[ck]);
                let mut tau = vec![0.0; nq];
                for c in &at.contact {
                    let Some(jac) = &c.jacobian else { continue };
                    let (cf, tf) = c.frames(poses);
                    let twist = |body: BodyId, p: &Vector3<f64>| {
                        if moves[body.index()] {
                            (w, v + w.cross(p))
                        } else {
                            (Vector3::zeros(), Vector3::zeros())
                        }
                    };
                    let (wc, pc_dot) = twist(c.casting_body, &cf.p);
                    let (wt, pt_dot) = twist(c.target_body, &tf.p);
                    let rt = cf.r.transpose();
                    let dtheta = rt * (wt - wc);
                    let dt = rt * (pt_dot - pc_dot - wc.cross(&(tf.p - cf.p)));
                    let dx = nalgebra::Vector6::new(dtheta.x, dtheta.y, dtheta.z, dt.x, dt.y, dt.z);
                    for (body, frame, j) in [
                        (c.casting_body, &cf, &jac.casting),
                        (c.target_body, &tf, &jac.target),
                    ] {
                        let dw = j * dx;
                        let f = cf.r * dw.fixed_rows::<3>(0);
                        let m = cf.r * dw.fixed_rows::<3>(3);
                        self.id
                            .add_body_wrench(&at.fk, body, &f, &frame.p, &m, &mut tau);
                    }
                }
                for (i, c) in self.secondary.iter().enumerate() {
                    col[i] += tau[c.index()];
                }
                col
            })
            .collect();
        DMatrix::from_fn(n, n, |i, j| cols[j][i])
    }

    /// Solves one frame from `inputs.q` by Newton's method, the Jacobian taken afresh at
    /// each iterate ([`Equilibrium::jacobian_semi_analytic`]).
    pub fn solve_frame(&self, inputs: &FrameInputs, contact: &dyn JointContact) -> FrameResult {
        let n = self.secondary.len();
        let live = Contact::Live(contact, true);
        let (mut r, mut at) = match self.evaluate(&inputs.q, inputs, live) {
            Ok(x) => x,
            Err(e) => {
                return FrameResult {
                    ligament_force: self.ligament_forces(&inputs.q),
                    residual: vec![f64::NAN; n],
                    q: inputs.q.clone(),
                    error: Some(e.to_string()),
                    ..Default::default()
                }
            }
        };
        let mut f = self.merit(&r);
        let mut it = 0;
        let w = DVector::from_fn(n, |k, _| {
            if self.is_rotation(k) {
                MOMENT_WEIGHT
            } else {
                1.0
            }
        });
        while it < self.settings.max_iterations && !self.converged(&r) {
            it += 1;
            let j = self.jacobian_at(&at, &r, inputs);
            let rv = DVector::from_column_slice(&r);
            // Newton's step first, then Levenberg–Marquardt steps of growing damping on the
            // weighted residual when the line search finds no descent.
            let jw = DMatrix::from_fn(n, n, |a, b| w[a] * j[(a, b)]);
            let rw = rv.component_mul(&w);
            let jtj = jw.transpose() * &jw;
            let g = jw.transpose() * &rw;
            let scale_ref = (0..n)
                .map(|k| jtj[(k, k)])
                .fold(0.0f64, f64::max)
                .max(1e-12);
            let mut accepted = None;
            for attempt in 0..6i32 {
                let dx = if attempt == 0 {
                    j.clone().lu().solve(&(-&rv))
                } else {
                    let lambda = 10f64.powi(attempt - 4);
                    let mut a = jtj.clone();
                    for k in 0..n {
                        a[(k, k)] += lambda * jtj[(k, k)].max(1e-9 * scale_ref);
                    }
                    a.lu().solve(&(-&g))
                };
                let Some(mut dx) = dx.filter(|d| d.iter().all(|x| x.is_finite())) else {
                    continue;
                };
                // Limit the step.
                let mut cap_scale: f64 = 1.0;
                for k in 0..n {
                    let cap = if self.is_rotation(k) {
                        self.settings.max_step_rotation
                    } else {
                        self.settings.max_step_translation
                    };
                    if dx[k].abs() > cap {
                        cap_scale = cap_scale.min(cap / dx[k].abs());
                    }
                }
                dx *= cap_scale;
                // Backtracking line search on the merit.
                let mut alpha = 1.0;
                for _ in 0..(if attempt == 0 { 6 } else { 2 }) {
                    let mut qt = at.q.clone();
                    for k in 0..n {
                        qt[self.secondary[k].index()] += alpha * dx[k];
                    }
                    let Ok((rt, pt)) = self.evaluate(&qt, inputs, live) else {
                        alpha *= 0.5;
                        continue;
                    };
                    let ft = self.merit(&rt);
                    if ft < f * (1.0 - 1e-4 * alpha) {
                        accepted = Some((rt, pt, ft));
                        break;
                    }
                    alpha *= 0.5;
                }
                if accepted.is_some() {
                    break;
                }
            }
            match accepted {
                Some((rt, pt, ft)) => {
                    r = rt;
                    at = pt;
                    f = ft;
                }
                None => break,
            }
        }
        FrameResult {
            ligament_force: self.ligament_forces(&at.q),
            converged: self.converged(&r),
            residual: r,
            iterations: it,
            q: at.q,
            error: None,
        }
    }
}

/// Where the contact loads of an evaluation come from.
#[derive(Clone, Copy)]
enum Contact<'a> {
    /// Evaluated at the poses, with their derivatives when true.
    Live(&'a dyn JointContact, bool),
    /// Held at these wrenches (in the casting axes).
    Held(&'a [ContactLoad]),
}

/// An evaluated iterate: what its Jacobian needs.
struct Point {
    q: Vec<f64>,
    fk: FrameKinematics,
    contact: Vec<ContactLoad>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::osim::parse_osim;
    use std::path::Path;

    struct NoContact;
    impl JointContact for NoContact {
        fn loads(&self, _: &[Frame], _: bool) -> crate::Result<Vec<ContactLoad>> {
            Ok(vec![])
        }
    }

    /// A 2 kg body on a vertical slider (y up, gravity −9.81), hung from the ground by one
    /// Blankevoort ligament from (0, 0.1, 0) on ground to the body origin.
    fn hanging(extra_force: &str) -> Model {
        let text = format!(
            r#"<OpenSimDocument Version="40000"><Model name="m"><Ground name="ground"/>
            <gravity>0 -9.81 0</gravity>
            <BodySet><objects><Body name="b"><mass>2</mass><mass_center>0 0 0</mass_center>
            <inertia>0.01 0.01 0.01 0 0 0</inertia></Body></objects></BodySet>
            <JointSet><objects><CustomJoint name="j"><socket_parent_frame>/ground</socket_parent_frame>
            <socket_child_frame>/bodyset/b</socket_child_frame><coordinates>
            <Coordinate name="ty"><default_value>0</default_value></Coordinate></coordinates>
            <SpatialTransform>
            <TransformAxis name="rotation1"><axis>1 0 0</axis></TransformAxis>
            <TransformAxis name="rotation2"><axis>0 1 0</axis></TransformAxis>
            <TransformAxis name="rotation3"><axis>0 0 1</axis></TransformAxis>
            <TransformAxis name="translation1"><axis>1 0 0</axis></TransformAxis>
            <TransformAxis name="translation2"><coordinates>ty</coordinates><axis>0 1 0</axis>
              <function><LinearFunction><coefficients>1 0</coefficients></LinearFunction></function></TransformAxis>
            <TransformAxis name="translation3"><axis>0 0 1</axis></TransformAxis>
            </SpatialTransform></CustomJoint></objects></JointSet>
            <ForceSet><objects>
            <Blankevoort1991Ligament name="lig"><GeometryPath><PathPointSet><objects>
              <PathPoint name="p1"><socket_parent_frame>/ground</socket_parent_frame><location>0 0.1 0</location></PathPoint>
              <PathPoint name="p2"><socket_parent_frame>/bodyset/b</socket_parent_frame><location>0 0 0</location></PathPoint>
            </objects></PathPointSet></GeometryPath>
            <linear_stiffness>2000</linear_stiffness><slack_length>0.1</slack_length></Blankevoort1991Ligament>
            {extra_force}
            </objects></ForceSet></Model></OpenSimDocument>"#
        );
        parse_osim(Path::new("hanging.osim"), &text).unwrap()
    }

    fn inputs(m: &Model) -> FrameInputs {
        FrameInputs {
            // Started in the toe region: at exactly slack the ligament has no stiffness.
            q: vec![-0.001],
            u: vec![0.0],
            udot: vec![0.0],
            muscle_force: vec![0.0; m.muscles.len()],
            coordinate_force: vec![0.0],
            external: vec![],
            previous: None,
        }
    }

    /// Analytic: in the toe region k ε²/(2εₜ) = m g, ε = −y/l₀.
    #[test]
    fn a_hanging_body_settles_where_the_ligament_carries_its_weight() {
        let m = hanging("");
        let eq = Equilibrium::new(&m, vec![CoordId(0)], EquilibriumSettings::default());
        let r = eq.solve_frame(&inputs(&m), &NoContact);
        let w = 2.0 * 9.81;
        let strain = (2.0 * 0.06 * w / 2000.0f64).sqrt();
        assert!(strain < 0.06);
        let y = -0.1 * strain;
        assert!(r.converged, "{r:?}");
        // Converged to 1 N on a 2000 N/strain spring over 0.1 m: |Δy| < 1/20000 m.
        assert!((r.q[0] - y).abs() < 5e-5, "{} vs {y}", r.q[0]);
        assert!((r.ligament_force[0] - w).abs() < 1.0);
        // A reserve actuator pushing up by half the weight halves the ligament's load.
        let mut i = inputs(&m);
        i.coordinate_force[0] = 0.5 * w;
        let r = eq.solve_frame(&i, &NoContact);
        assert!((r.ligament_force[0] - 0.5 * w).abs() < 1.0, "{r:?}");
        // An external force on the body does the same.
        let mut i = inputs(&m);
        i.external = vec![(
            BodyId(1),
            Vector3::new(0.0, 0.5 * w, 0.0),
            Vector3::zeros(),
            Vector3::zeros(),
        )];
        let r = eq.solve_frame(&i, &NoContact);
        assert!((r.ligament_force[0] - 0.5 * w).abs() < 1.0, "{r:?}");
    }

    #[test]
    fn the_jacobian_matches_the_ligament_stiffness() {
        let m = hanging("");
        let eq = Equilibrium::new(&m, vec![CoordId(0)], EquilibriumSettings::default());
        let mut q = vec![-0.01];
        let i = inputs(&m);
        let r0 = eq.residual(&q, &i, &NoContact).unwrap();
        let j = eq.jacobian(&q, &r0, &i, &NoContact);
        // In the linear region dF/dy = −k/l₀ (pulling up harder as it drops): the residual's
        // slope is k/l₀ = 20000 N/m; forward differences of a linear law are exact to
        // round-off.
        assert!((j[(0, 0)] + 20000.0).abs() < 1.0, "{}", j[(0, 0)]);
        q[0] = 0.0;
        let r = eq.residual(&q, &i, &NoContact).unwrap();
        // Slack ligament: the residual is the weight alone.
        assert!((r[0] + 2.0 * 9.81).abs() < 1e-9, "{r:?}");
    }

    /// Analytic: with the ligament slack, the weight and a damper (c = 50 N·s/m) at the speed
    /// (y − y_prev)/Δt balance; the Jacobian adds −c/Δt to the slack ligament's zero.
    #[test]
    fn a_damper_acts_at_the_speed_from_the_frame_before() {
        let m = hanging(
            r#"<SpringGeneralizedForce name="d"><coordinate>ty</coordinate><stiffness>0</stiffness>
            <rest_length>0</rest_length><viscosity>50</viscosity></SpringGeneralizedForce>"#,
        );
        let eq = Equilibrium::new(&m, vec![CoordId(0)], EquilibriumSettings::default());
        let mut i = inputs(&m);
        i.q = vec![0.01];
        i.previous = Some(PreviousFrame {
            q: vec![0.012],
            dt: 0.01,
        });
        // Falling at 0.2 m/s: the damper pushes up by 10 N against 19.62 N of weight.
        let r = eq.residual(&i.q, &i, &NoContact).unwrap();
        assert!((r[0] - (10.0 - 2.0 * 9.81)).abs() < 1e-9, "{r:?}");
        let j = eq.jacobian_semi_analytic(&i.q, &r, &i, &NoContact).unwrap();
        // Linear in y: forward differences are exact to round-off (1e-13 N over 1e-6 m).
        assert!((j[(0, 0)] + 5000.0).abs() < 1e-3, "{}", j[(0, 0)]);
        // Solved, it falls where the damper holds the weight, y = y_prev − m g Δt/c (a linear
        // residual: Newton's first step lands on it).
        let s = eq.solve_frame(&i, &NoContact);
        assert!(s.converged);
        assert!(
            (s.q[0] - (0.012 - 2.0 * 9.81 * 0.01 / 50.0)).abs() < 1e-6,
            "{s:?}"
        );
    }

    /// A body on a pin about z (rz) that also slides along y (ty), its centre of mass off the
    /// axis, hung by one ligament, with a spring and damper on rz and a damper on ty.
    fn swinging() -> Model {
        let text = r#"<OpenSimDocument Version="40000"><Model name="m"><Ground name="ground"/>
            <gravity>0 -9.81 0</gravity>
            <BodySet><objects><Body name="b"><mass>2</mass><mass_center>0.1 0 0</mass_center>
            <inertia>0.01 0.01 0.01 0 0 0</inertia></Body></objects></BodySet>
            <JointSet><objects><CustomJoint name="j"><socket_parent_frame>/ground</socket_parent_frame>
            <socket_child_frame>/bodyset/b</socket_child_frame><coordinates>
            <Coordinate name="rz"><default_value>0</default_value></Coordinate>
            <Coordinate name="ty"><default_value>0</default_value></Coordinate></coordinates>
            <SpatialTransform>
            <TransformAxis name="rotation1"><coordinates>rz</coordinates><axis>0 0 1</axis>
              <function><LinearFunction><coefficients>1 0</coefficients></LinearFunction></function></TransformAxis>
            <TransformAxis name="rotation2"><axis>1 0 0</axis></TransformAxis>
            <TransformAxis name="rotation3"><axis>0 1 0</axis></TransformAxis>
            <TransformAxis name="translation1"><axis>1 0 0</axis></TransformAxis>
            <TransformAxis name="translation2"><coordinates>ty</coordinates><axis>0 1 0</axis>
              <function><LinearFunction><coefficients>1 0</coefficients></LinearFunction></function></TransformAxis>
            <TransformAxis name="translation3"><axis>0 0 1</axis></TransformAxis>
            </SpatialTransform></CustomJoint></objects></JointSet>
            <ForceSet><objects>
            <Blankevoort1991Ligament name="lig"><GeometryPath><PathPointSet><objects>
              <PathPoint name="p1"><socket_parent_frame>/ground</socket_parent_frame><location>0 0.1 0</location></PathPoint>
              <PathPoint name="p2"><socket_parent_frame>/bodyset/b</socket_parent_frame><location>0.05 0 0</location></PathPoint>
            </objects></PathPointSet></GeometryPath>
            <linear_stiffness>2000</linear_stiffness><slack_length>0.1</slack_length></Blankevoort1991Ligament>
            <SpringGeneralizedForce name="srz"><coordinate>rz</coordinate><stiffness>3</stiffness>
              <rest_length>0.1</rest_length><viscosity>0.5</viscosity></SpringGeneralizedForce>
            <SpringGeneralizedForce name="sty"><coordinate>ty</coordinate><stiffness>0</stiffness>
              <rest_length>0</rest_length><viscosity>40</viscosity></SpringGeneralizedForce>
            </objects></ForceSet></Model></OpenSimDocument>"#;
        parse_osim(Path::new("swinging.osim"), text).unwrap()
    }

    /// A contact law of its own between ground (casting, frame at the origin) and a frame on
    /// body 1, smooth in the target's pose (R, p) relative to the casting frame, with its exact
    /// derivative: F = −k p − f₀ R eₓ, M_C = a × F; on the target −F and M_T = −g R e_y.
    /// With δ(R v) = δθ × R v: ∂F/∂δθ = f₀ [R eₓ]×, ∂F/∂δt = −k I, ∂M_T/∂δθ = g [R e_y]×.
    struct Spring {
        offset: Frame,
    }

    impl JointContact for Spring {
        fn loads(&self, poses: &[Frame], jacobian: bool) -> crate::Result<Vec<ContactLoad>> {
            use nalgebra::{Matrix3, Matrix6};
            let (k, f0, g) = (3000.0, 40.0, 7.0);
            let a = Vector3::new(0.02, -0.01, 0.03);
            let skew = |v: &Vector3<f64>| v.cross_matrix();
            let rel = poses[0].inverse().compose(&poses[1].compose(&self.offset));
            let (ex, ey) = (rel.r * Vector3::x(), rel.r * Vector3::y());
            let f = -k * rel.p - f0 * ex;
            let jac = jacobian.then(|| {
                let (df_dth, df_dt) = (f0 * skew(&ex), -k * Matrix3::identity());
                let mut casting = Matrix6::zeros();
                casting.fixed_view_mut::<3, 3>(0, 0).copy_from(&df_dth);
                casting.fixed_view_mut::<3, 3>(0, 3).copy_from(&df_dt);
                casting
                    .fixed_view_mut::<3, 3>(3, 0)
                    .copy_from(&(skew(&a) * df_dth));
                casting
                    .fixed_view_mut::<3, 3>(3, 3)
                    .copy_from(&(skew(&a) * df_dt));
                let mut target = Matrix6::zeros();
                target.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-df_dth));
                target.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-df_dt));
                target
                    .fixed_view_mut::<3, 3>(3, 0)
                    .copy_from(&(g * skew(&ey)));
                ContactJacobian { casting, target }
            });
            Ok(vec![ContactLoad {
                casting_body: BodyId::GROUND,
                casting_offset: Frame::IDENTITY,
                casting: Wrench {
                    force: f,
                    moment: a.cross(&f),
                },
                target_body: BodyId(1),
                target_offset: self.offset,
                target: Wrench {
                    force: -f,
                    moment: -g * ey,
                },
                jacobian: jac,
            }])
        }
    }

    /// The semi-analytic Jacobian (contact derivative chained through the poses, the rest
    /// differenced forwards) against central differences of the whole residual, with the
    /// secondary speeds from a frame before (dampers and velocity terms of inertia acting).
    #[test]
    fn the_semi_analytic_jacobian_matches_central_differences() {
        let m = swinging();
        let eq = Equilibrium::new(
            &m,
            vec![CoordId(0), CoordId(1)],
            EquilibriumSettings::default(),
        );
        let contact = Spring {
            offset: Frame {
                r: *nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.5).matrix(),
                p: Vector3::new(0.03, -0.02, 0.01),
            },
        };
        let i = FrameInputs {
            q: vec![0.2, -0.004],
            u: vec![0.0; 2],
            udot: vec![0.0; 2],
            muscle_force: vec![],
            coordinate_force: vec![0.0; 2],
            external: vec![],
            previous: Some(PreviousFrame {
                q: vec![0.19, -0.0035],
                dt: 0.01,
            }),
        };
        let r0 = eq.residual(&i.q, &i, &contact).unwrap();
        // The parts sum to the residual.
        let parts = eq.contributions(&i.q, &i, &contact).unwrap();
        for k in 0..2 {
            let sum: f64 = parts.iter().map(|(_, f)| f[k]).sum();
            assert!(
                (sum - r0[k]).abs() < 1e-12 * (1.0 + r0[k].abs()),
                "{parts:?}"
            );
        }
        let part = |name: &str| &parts.iter().find(|(n, _)| n == name).unwrap().1;
        // Dampers at u = (s − s_prev)/Δt = (1 rad/s, −0.05 m/s).
        assert!((part("coordinate dampers")[0] + 0.5).abs() < 1e-12);
        assert!((part("coordinate dampers")[1] - 2.0).abs() < 1e-12);
        assert!((part("coordinate springs")[0] + 0.3).abs() < 1e-12);
        let j = eq.jacobian_semi_analytic(&i.q, &r0, &i, &contact).unwrap();
        for col in 0..2 {
            let h = 1e-6;
            let at = |x: f64| {
                let mut q = i.q.clone();
                q[col] += x;
                eq.residual(&q, &i, &contact).unwrap()
            };
            let (p, mi) = (at(h), at(-h));
            for row in 0..2 {
                let fd = (p[row] - mi[row]) / (2.0 * h);
                // The part differenced forwards (steps 1e-5 rad, 1e-6 m) errs by about the
                // step times the second derivative over the first: ~1e-5 relative here.
                assert!(
                    (j[(row, col)] - fd).abs() < 1e-4 * fd.abs().max(1.0),
                    "J[{row},{col}] {} vs {fd}",
                    j[(row, col)]
                );
            }
        }
        // The contact's own derivative matters: without it the Jacobian is far off.
        let held = eq.jacobian(&i.q, &r0, &i, &NoContact);
        assert!((held - &j).amax() > 100.0);
    }
}
