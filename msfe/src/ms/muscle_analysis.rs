//! Muscle-tendon lengths, lengthening speeds and moment arms, as OpenSim's
//! `MuscleAnalysis` reports them.
//!
//! The moment arm of muscle m about coordinate qₖ is the generalized force per unit tension
//! (Sherman, Seth & Delp 2013):
//!
//! ```text
//! rₖ = Σᵢ fᵢ · ∂pᵢ/∂qₖ
//! ```
//!
//! with fᵢ the force a unit tension applies at node pᵢ of the path (path points and wrap
//! tangent points, [`UnitTension`]), the nodes moving with their bodies (and moving path
//! points with their coordinates), and coordinates coupled to qₖ by a
//! `CoordinateCouplerConstraint` moving with it. For a path without wraps this is −dL/dqₖ;
//! over wraps it is what OpenSim applies, whose straight segments run between the tangent
//! points as first placed in the pose (see [`crate::ms::wrap`]). The derivative is a central
//! difference with a step of 1e-6 (rad or m): truncation O(h²) and round-off O(ε/h) are both
//! below 1e-9 m.
//! The lengthening speed is L̇ = Σₖ (dL/dqₖ) q̇ₖ over the independent coordinates.

use nalgebra::Vector3;

use super::kinematics::{Frame, Kinematics};
use super::model::{CoordId, Model};
use super::path::{path_length, UnitTension};

/// Central-difference step for moment arms [rad or m].
pub const MOMENT_ARM_STEP: f64 = 1e-6;

/// Evaluates path lengths and moment arms, keeping its buffers between calls.
pub struct PathEvaluator<'m> {
    pub model: &'m Model,
    kin: Kinematics,
    poses: Vec<Frame>,
    poses_minus: Vec<Frame>,
    scratch: Vec<Vector3<f64>>,
    q: Vec<f64>,
}

impl<'m> PathEvaluator<'m> {
    pub fn new(model: &'m Model) -> Self {
        PathEvaluator {
            model,
            kin: Kinematics::new(model),
            poses: Vec::new(),
            poses_minus: Vec::new(),
            scratch: Vec::new(),
            q: vec![0.0; model.nq()],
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
        let model = self.model;
        self.kin.body_poses(model, q, &mut self.poses);
        let tension: Vec<UnitTension> = model
            .muscles
            .iter()
            .map(|m| UnitTension::new(model, &m.path, &self.poses, q, &mut self.scratch))
            .collect();
        let h = MOMENT_ARM_STEP;
        let mut qm = vec![0.0; q.len()];
        for (k, c) in coords.iter().enumerate() {
            self.q.copy_from_slice(q);
            self.q[c.index()] += h;
            model.enforce_couplers(&mut self.q);
            qm.copy_from_slice(q);
            qm[c.index()] -= h;
            model.enforce_couplers(&mut qm);
            self.kin.body_poses(model, &self.q, &mut self.poses);
            self.kin.body_poses(model, &qm, &mut self.poses_minus);
            for (m, t) in tension.iter().enumerate() {
                let w = t.work(
                    &model.muscles[m].path,
                    (&self.poses, &self.q),
                    (&self.poses_minus, &qm),
                );
                out[k][m] = w / (2.0 * h);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::osim::parse_osim;
    use std::path::Path;

    /// A pin joint at the origin and one muscle from (a, 0, 0) on ground to (0, -b, 0) on
    /// the rotating body, plus a conditional point active only for q ≥ 1.
    fn hinge(conditional: bool) -> Model {
        let cond = if conditional {
            r#"<ConditionalPathPoint name="c"><socket_parent_frame>/bodyset/b</socket_parent_frame>
               <location>0.05 -0.05 0</location><socket_coordinate>/jointset/j/q</socket_coordinate>
               <range>1 3</range></ConditionalPathPoint>"#
        } else {
            ""
        };
        let text = format!(
            r#"<OpenSimDocument Version="40000"><Model name="m"><Ground name="ground"/>
            <BodySet><objects><Body name="b"><mass>1</mass><inertia>1 1 1 0 0 0</inertia></Body></objects></BodySet>
            <JointSet><objects><PinJoint name="j"><socket_parent_frame>/ground</socket_parent_frame>
            <socket_child_frame>/bodyset/b</socket_child_frame><coordinates><Coordinate name="q"/></coordinates>
            </PinJoint></objects></JointSet><ForceSet><objects>
            <Millard2012EquilibriumMuscle name="m"><max_isometric_force>100</max_isometric_force>
            <optimal_fiber_length>0.1</optimal_fiber_length><tendon_slack_length>0.1</tendon_slack_length>
            <GeometryPath><PathPointSet><objects>
            <PathPoint name="o"><socket_parent_frame>/ground</socket_parent_frame><location>0.3 0 0</location></PathPoint>
            {cond}
            <PathPoint name="i"><socket_parent_frame>/bodyset/b</socket_parent_frame><location>0 -0.2 0</location></PathPoint>
            </objects></PathPointSet></GeometryPath></Millard2012EquilibriumMuscle></objects></ForceSet></Model></OpenSimDocument>"#
        );
        parse_osim(Path::new("hinge.osim"), &text).unwrap()
    }

    #[test]
    fn moment_arm_of_a_two_point_path_is_the_closed_form() {
        // The insertion sits at b(sin q, −cos q): L² = a² + b² − 2ab sin q, so
        // r = −dL/dq = ab cos q / L.
        let m = hinge(false);
        let mut pe = PathEvaluator::new(&m);
        let (a, b) = (0.3, 0.2);
        for &q in &[-0.8, 0.0, 0.4, 1.2] {
            let mut l = [0.0];
            pe.lengths(&[q], &mut l);
            let len = (a * a + b * b - 2.0 * a * b * f64::sin(q)).sqrt();
            assert!((l[0] - len).abs() < 1e-14);
            let mut r = vec![vec![0.0]];
            pe.moment_arms(&[q], &[CoordId(0)], &mut r);
            // Central differences with h = 1e-6: O(h²) truncation, O(ε/h) round-off: < 1e-9 m.
            assert!(
                (r[0][0] - a * b * f64::cos(q) / len).abs() < 1e-9,
                "{q}: {}",
                r[0][0]
            );
        }
    }

    #[test]
    fn conditional_point_enters_inside_its_range() {
        let m = hinge(true);
        let mut pe = PathEvaluator::new(&m);
        let mut l = [0.0];
        pe.lengths(&[0.5], &mut l);
        let straight = (0.09f64 + 0.04 - 2.0 * 0.06 * f64::sin(0.5)).sqrt();
        assert!((l[0] - straight).abs() < 1e-14);
        // At q = 1.5 the point (0.05, −0.05) on the body is part of the path.
        let q = 1.5f64;
        pe.lengths(&[q], &mut l);
        let rotp = |x: f64, y: f64| {
            nalgebra::Vector3::new(x * q.cos() - y * q.sin(), x * q.sin() + y * q.cos(), 0.0)
        };
        let o = nalgebra::Vector3::new(0.3, 0.0, 0.0);
        let (c, i) = (rotp(0.05, -0.05), rotp(0.0, -0.2));
        assert!((l[0] - ((c - o).norm() + (i - c).norm())).abs() < 1e-14);
    }
}
