//! Inverse dynamics by the recursive Newton–Euler algorithm over the model tree: the
//! generalized forces τ that produce accelerations q̈ at (q, q̇) under gravity and external
//! loads,
//!
//! ```text
//! τ = M(q) q̈ + C(q, q̇) − G(q) − Σ Jᵀ(q) w_ext .
//! ```
//!
//! Forward pass, for a joint from parent P to child B with relative pose (R_PB, r_PB)(q):
//! ω_B = ω_P + R_GP ω_rel, α_B = α_P + R_GP α_rel + ω_P × R_GP ω_rel,
//! a_B = a_P + α_P × d + ω_P × (ω_P × d) + 2 ω_P × R_GP ṙ + R_GP r̈ with d = p_B − p_P.
//! The relative rates (ω_rel, α_rel, ṙ, r̈) are the first and second derivatives of the
//! joint transform along q(s) = q + s q̇ + ½ s² q̈, by central differences, so any joint
//! that OpenSim's `CustomJoint` allows (splines of coordinates included) is handled exactly
//! up to a relative error of about 1e-7.
//!
//! Backward pass: each body needs the wrench F = m(a_c − g), N_c = I ω̇ + ω × I ω; the wrench a
//! joint transmits is its child's plus that of all descendants, less the external loads, all
//! taken about the ground origin. A coordinate's generalized force is that wrench's power on
//! the joint's unit twist for the coordinate, S_k = (∂ω/∂q̇_k, ∂v_O/∂q̇_k).

use nalgebra::{Matrix3, Vector3};

use super::kinematics::{vee, Frame, Kinematics};
use super::model::{BodyId, Model};

/// A load on a body, expressed in ground.
#[derive(Clone, Copy, Debug)]
pub struct BodyLoad {
    pub body: BodyId,
    /// Force [N].
    pub force: Vector3<f64>,
    /// Point of application [m], in ground.
    pub point: Vector3<f64>,
    /// Pure torque [N·m].
    pub torque: Vector3<f64>,
}

/// The kinematic state of one frame: poses, and every coordinate's unit twist in ground.
pub struct FrameKinematics {
    pub poses: Vec<Frame>,
    /// Angular velocity of the joint's child per unit speed of each coordinate.
    pub twist_w: Vec<Vector3<f64>>,
    /// Velocity of the child point at the ground origin per unit speed of each coordinate.
    pub twist_v: Vec<Vector3<f64>>,
}

/// Inverse dynamics of a model, keeping buffers between frames.
#[derive(Clone)]
pub struct InverseDynamics<'m> {
    pub model: &'m Model,
    kin: Kinematics,
    /// For each body, the joints from the root down to the body's own joint.
    chain: Vec<Vec<usize>>,
}

const TWIST_STEP: f64 = 1e-6;

impl<'m> InverseDynamics<'m> {
    pub fn new(model: &'m Model) -> Self {
        let mut chain = vec![Vec::new(); model.bodies.len()];
        for (j, joint) in model.joints.iter().enumerate() {
            let mut c = chain[joint.parent.index()].clone();
            c.push(j);
            chain[joint.child.index()] = c;
        }
        InverseDynamics {
            model,
            kin: Kinematics::new(model),
            chain,
        }
    }

    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }

    /// Poses and unit twists at q.
    pub fn frame_kinematics(&self, q: &[f64]) -> FrameKinematics {
        let m = self.model;
        let mut poses = Vec::new();
        self.kin.body_poses(m, q, &mut poses);
        let nq = m.nq();
        let mut twist_w = vec![Vector3::zeros(); nq];
        let mut twist_v = vec![Vector3::zeros(); nq];
        let mut qp = q.to_vec();
        for (j, joint) in m.joints.iter().enumerate() {
            let pp = poses[joint.parent.index()];
            let x0 = self.kin.child_in_parent(m, j, q);
            let pb = poses[joint.child.index()].p;
            for &c in &joint.coordinates {
                let k = c.index();
                qp[k] = q[k] + TWIST_STEP;
                let xp = self.kin.child_in_parent(m, j, &qp);
                qp[k] = q[k] - TWIST_STEP;
                let xm = self.kin.child_in_parent(m, j, &qp);
                qp[k] = q[k];
                let dr = (xp.r - xm.r) / (2.0 * TWIST_STEP);
                let dp = (xp.p - xm.p) / (2.0 * TWIST_STEP);
                let w = pp.r * vee(&(dr * x0.r.transpose()));
                let v_b = pp.r * dp;
                twist_w[k] = w;
                twist_v[k] = v_b - w.cross(&pb);
            }
        }
        FrameKinematics {
            poses,
            twist_w,
            twist_v,
        }
    }

    /// Generalized forces of a wrench (force `f` through ground point `p`, plus torque `t`)
    /// on `body`, added into `tau`.
    pub fn add_body_wrench(
        &self,
        fk: &FrameKinematics,
        body: BodyId,
        f: &Vector3<f64>,
        p: &Vector3<f64>,
        t: &Vector3<f64>,
        tau: &mut [f64],
    ) {
        let m_o = p.cross(f) + t;
        for &j in &self.chain[body.index()] {
            for &c in &self.model.joints[j].coordinates {
                let k = c.index();
                tau[k] += f.dot(&fk.twist_v[k]) + m_o.dot(&fk.twist_w[k]);
            }
        }
    }

    /// τ = M q̈ + C − G − Jᵀ w_ext for every coordinate (constraints ignored, as OpenSim's
    /// inverse dynamics tool reports them).
    pub fn solve(
        &self,
        fk: &FrameKinematics,
        q: &[f64],
        u: &[f64],
        udot: &[f64],
        loads: &[BodyLoad],
    ) -> Vec<f64> {
        let m = self.model;
        let nb = m.bodies.len();
        let mut w = vec![Vector3::zeros(); nb];
        let mut alpha = vec![Vector3::zeros(); nb];
        let mut a = vec![Vector3::zeros(); nb];
        let poses = &fk.poses;
        // Relative rates by central differences along q(s).
        let umax = u.iter().fold(0.0f64, |s, x| s.max(x.abs()));
        let amax = udot.iter().fold(0.0f64, |s, x| s.max(x.abs()));
        let h = 1e-3 / (1.0 + umax + amax.sqrt());
        let qs = |s: f64| -> Vec<f64> {
            q.iter()
                .zip(u)
                .zip(udot)
                .map(|((q, u), a)| q + s * u + 0.5 * s * s * a)
                .collect()
        };
        let (qp, qm) = (qs(h), qs(-h));
        for (j, joint) in m.joints.iter().enumerate() {
            let (p, b) = (joint.parent.index(), joint.child.index());
            let x0 = self.kin.child_in_parent(m, j, q);
            let xp = self.kin.child_in_parent(m, j, &qp);
            let xm = self.kin.child_in_parent(m, j, &qm);
            let r0t = x0.r.transpose();
            let w_rel = vee(&((xp.r - xm.r) / (2.0 * h) * r0t));
            let a_rel = vee(&((xp.r - 2.0 * x0.r + xm.r) / (h * h) * r0t));
            let rd = (xp.p - xm.p) / (2.0 * h);
            let rdd = (xp.p - 2.0 * x0.p + xm.p) / (h * h);
            let rgp = poses[p].r;
            let w_rel_g = rgp * w_rel;
            let rd_g = rgp * rd;
            let d = poses[b].p - poses[p].p;
            w[b] = w[p] + w_rel_g;
            alpha[b] = alpha[p] + rgp * a_rel + w[p].cross(&w_rel_g);
            a[b] = a[p]
                + alpha[p].cross(&d)
                + w[p].cross(&w[p].cross(&d))
                + 2.0 * w[p].cross(&rd_g)
                + rgp * rdd;
        }
        // Wrenches about the ground origin.
        let mut force = vec![Vector3::zeros(); nb];
        let mut moment = vec![Vector3::zeros(); nb];
        for b in 1..nb {
            let body = &m.bodies[b];
            let pose = poses[b];
            let c = pose.r * body.mass_center;
            let pc = pose.p + c;
            let ac = a[b] + alpha[b].cross(&c) + w[b].cross(&w[b].cross(&c));
            let ig: Matrix3<f64> = pose.r * body.inertia * pose.r.transpose();
            let f = body.mass * (ac - m.gravity);
            let n = ig * alpha[b] + w[b].cross(&(ig * w[b]));
            force[b] = f;
            moment[b] = n + pc.cross(&f);
        }
        for l in loads {
            let b = l.body.index();
            force[b] -= l.force;
            moment[b] -= l.point.cross(&l.force) + l.torque;
        }
        let mut tau = vec![0.0; m.nq()];
        for joint in m.joints.iter().rev() {
            let (p, b) = (joint.parent.index(), joint.child.index());
            for &c in &joint.coordinates {
                let k = c.index();
                tau[k] = force[b].dot(&fk.twist_v[k]) + moment[b].dot(&fk.twist_w[k]);
            }
            let (fb, mb) = (force[b], moment[b]);
            force[p] += fb;
            moment[p] += mb;
        }
        tau
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ms::function::Function;
    use crate::ms::model::{
        Body, CoordId, Coordinate, Joint, JointKind, MotionType, TransformAxis,
    };
    use nalgebra::Isometry3;

    fn pendulum() -> Model {
        let axis = |ax: Vector3<f64>, c: Option<u32>| TransformAxis {
            axis: ax,
            coordinate: c.map(CoordId),
            function: if c.is_some() {
                Function::Linear {
                    slope: 1.0,
                    intercept: 0.0,
                }
            } else {
                Function::Constant { value: 0.0 }
            },
        };
        Model {
            name: "pendulum".into(),
            gravity: Vector3::new(0.0, -9.81, 0.0),
            bodies: vec![
                Body {
                    name: "ground".into(),
                    mass: 0.0,
                    mass_center: Vector3::zeros(),
                    inertia: Matrix3::zeros(),
                    wrap_objects: vec![],
                },
                Body {
                    name: "rod".into(),
                    mass: 2.0,
                    mass_center: Vector3::new(0.0, -0.5, 0.0),
                    inertia: Matrix3::from_diagonal(&Vector3::new(0.01, 0.0, 0.01)),
                    wrap_objects: vec![],
                },
            ],
            joints: vec![Joint {
                name: "pin".into(),
                parent: BodyId(0),
                child: BodyId(1),
                parent_offset: Isometry3::identity(),
                child_offset: Isometry3::identity(),
                kind: JointKind::Custom {
                    rotations: [
                        axis(Vector3::z(), Some(0)),
                        axis(Vector3::x(), None),
                        axis(Vector3::y(), None),
                    ],
                    translations: [
                        axis(Vector3::x(), None),
                        axis(Vector3::y(), None),
                        axis(Vector3::z(), None),
                    ],
                },
                coordinates: vec![CoordId(0)],
            }],
            coordinates: vec![Coordinate {
                name: "theta".into(),
                motion_type: MotionType::Rotational,
                default_value: 0.0,
                range: [-3.0, 3.0],
                locked: false,
                clamped: false,
                joint: 0,
            }],
            couplers: vec![],
            muscles: vec![],
            actuators: vec![],
            passive_forces: vec![],
            ligaments: vec![],
            body_joint: vec![None, Some(0)],
            markers: vec![],
        }
    }

    #[test]
    fn pendulum_matches_its_equation_of_motion() {
        // τ = (I_zz + m l²) θ̈ + m g l sin θ for a rod hanging from a pin.
        let m = pendulum();
        let id = InverseDynamics::new(&m);
        let (th, thd, thdd) = (0.7, 2.0, -3.0);
        let fk = id.frame_kinematics(&[th]);
        let tau = id.solve(&fk, &[th], &[thd], &[thdd], &[]);
        let expect = (0.01 + 2.0 * 0.25) * thdd + 2.0 * 9.81 * 0.5 * f64::sin(th);
        // Central-difference rates: relative error ~1e-7 of terms of order 10 N·m.
        assert!((tau[0] - expect).abs() < 1e-5, "{} vs {expect}", tau[0]);
    }

    #[test]
    fn external_force_enters_through_the_jacobian() {
        // A horizontal force F at the rod's tip, at rest: τ = −(r × F)_z.
        let m = pendulum();
        let id = InverseDynamics::new(&m);
        let mut model_no_g = m.clone();
        model_no_g.gravity = Vector3::zeros();
        let id2 = InverseDynamics::new(&model_no_g);
        let fk = id2.frame_kinematics(&[0.0]);
        let load = BodyLoad {
            body: BodyId(1),
            force: Vector3::new(5.0, 0.0, 0.0),
            point: Vector3::new(0.0, -1.0, 0.0),
            torque: Vector3::zeros(),
        };
        let tau = id2.solve(&fk, &[0.0], &[0.0], &[0.0], &[load]);
        // r × F = (0,-1,0) × (5,0,0) = (0,0,5); the joint must supply −5.
        assert!((tau[0] + 5.0).abs() < 1e-9, "{}", tau[0]);
        let mut g = vec![0.0];
        id.add_body_wrench(
            &fk,
            BodyId(1),
            &load.force,
            &load.point,
            &load.torque,
            &mut g,
        );
        assert!((g[0] - 5.0).abs() < 1e-9);
    }
}
