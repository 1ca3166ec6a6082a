//! Muscle-tendon lengths, lengthening speeds and moment arms, as OpenSim's
//! `MuscleAnalysis` reports them.
//!
//! The moment arm of muscle m about coordinate qₖ is the generalized force per unit tension
//! (Sherman, Seth & Delp 2013), which for a path length L(q) is
//!
//! ```text
//! rₖ = −dL/dqₖ,
//! ```
//!
//! the total derivative: coordinates coupled to qₖ by a `CoordinateCouplerConstraint` move
//! with it. It is computed by central differences of the path length with a step of
//! 1e-6 (rad or m): truncation O(h²·L‴) and round-off O(ε·L/h) are both below 1e-9 m.
//! The lengthening speed is L̇ = Σₖ (dL/dqₖ) q̇ₖ over the independent coordinates.

use nalgebra::Vector3;

use super::kinematics::{Frame, Kinematics};
use super::model::{CoordId, Model};
use super::path::path_length;

/// Central-difference step for moment arms [rad or m].
pub const MOMENT_ARM_STEP: f64 = 1e-6;

/// Evaluates path lengths and moment arms, keeping its buffers between calls.
pub struct PathEvaluator<'m> {
    pub model: &'m Model,
    kin: Kinematics,
    poses: Vec<Frame>,
    scratch: Vec<Vector3<f64>>,
    q: Vec<f64>,
    /// For each coordinate, whether any muscle path can depend on it.
    relevant: Vec<bool>,
}

impl<'m> PathEvaluator<'m> {
    pub fn new(model: &'m Model) -> Self {
        PathEvaluator {
            model,
            kin: Kinematics::new(model),
            poses: Vec::new(),
            scratch: Vec::new(),
            q: vec![0.0; model.nq()],
            relevant: vec![true; model.nq()],
        }
    }

    /// Lengths [m] of all muscles at q (couplers must already hold in q).
    pub fn lengths(&mut self, q: &[f64], out: &mut [f64]) {
        self.kin.body_poses(self.model, q, &mut self.poses);
        for (o, m) in out.iter_mut().zip(&self.model.muscles) {
            *o = path_length(self.model, &m.path, &self.poses, q, &mut self.scratch);
        }
    }

    /// Moment arms [m] of all muscles about each coordinate in `coords`:
    /// `out[c][m]`. `q` must satisfy the couplers.
    pub fn moment_arms(&mut self, q: &[f64], coords: &[CoordId], out: &mut [Vec<f64>]) {
        let nm = self.model.muscles.len();
        let mut lp = vec![0.0; nm];
        let mut lm = vec![0.0; nm];
        for (k, c) in coords.iter().enumerate() {
            if !self.relevant[c.index()] {
                out[k].iter_mut().for_each(|v| *v = 0.0);
                continue;
            }
            let h = MOMENT_ARM_STEP;
            self.q.copy_from_slice(q);
            self.q[c.index()] = q[c.index()] + h;
            self.model.enforce_couplers(&mut self.q);
            let qp = std::mem::take(&mut self.q);
            self.lengths(&qp, &mut lp);
            self.q = qp;
            self.q.copy_from_slice(q);
            self.q[c.index()] = q[c.index()] - h;
            self.model.enforce_couplers(&mut self.q);
            let qm = std::mem::take(&mut self.q);
            self.lengths(&qm, &mut lm);
            self.q = qm;
            for m in 0..nm {
                out[k][m] = -(lp[m] - lm[m]) / (2.0 * h);
            }
        }
    }
}
