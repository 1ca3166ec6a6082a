//! Multibody kinematics of the model tree: the pose of every body in ground for given
//! coordinates, and the velocities and accelerations needed by inverse dynamics.
//!
//! A custom joint's mobilizer transform from its parent frame F to its child frame M is
//!
//! ```text
//! R_FM = R(a₁, f₁(q)) · R(a₂, f₂(q)) · R(a₃, f₃(q))      (body-fixed rotation sequence)
//! p_FM = Σₖ bₖ · gₖ(q)                                   (translation axes bₖ fixed in F)
//! ```
//!
//! as in Simbody's function-based mobilizer that OpenSim's `CustomJoint` builds. The child
//! body frame B follows from X_GB = X_GP · X_PF · X_FM · X_BM⁻¹.

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

use super::model::{Joint, JointKind, Model, TransformAxis};

/// A rigid transform: orientation `r` (columns are the frame's axes in the outer frame) and
/// origin `p`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    pub r: Matrix3<f64>,
    pub p: Vector3<f64>,
}

impl Frame {
    pub const IDENTITY: Frame = Frame {
        r: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        p: Vector3::new(0.0, 0.0, 0.0),
    };

    /// self · other.
    #[inline]
    pub fn compose(&self, other: &Frame) -> Frame {
        Frame {
            r: self.r * other.r,
            p: self.p + self.r * other.p,
        }
    }

    #[inline]
    pub fn inverse(&self) -> Frame {
        let rt = self.r.transpose();
        Frame {
            r: rt,
            p: -(rt * self.p),
        }
    }

    /// A point given in this frame, expressed in the outer frame.
    #[inline]
    pub fn point(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.p + self.r * v
    }

    pub fn from_isometry(iso: &nalgebra::Isometry3<f64>) -> Frame {
        Frame {
            r: *iso.rotation.to_rotation_matrix().matrix(),
            p: iso.translation.vector,
        }
    }
}

fn axis_value(ax: &TransformAxis, q: &[f64]) -> f64 {
    match ax.coordinate {
        Some(c) => ax.function.value(q[c.index()]),
        None => ax.function.value(0.0),
    }
}

/// X_FM of a joint for the coordinate vector `q` (all model coordinates).
pub fn joint_transform(joint: &Joint, q: &[f64]) -> Frame {
    match &joint.kind {
        JointKind::Weld => Frame::IDENTITY,
        JointKind::Custom {
            rotations,
            translations,
        } => {
            let mut r = Matrix3::identity();
            for ax in rotations {
                let angle = axis_value(ax, q);
                if angle != 0.0 {
                    if let Some(u) = Unit::try_new(ax.axis, 1e-12) {
                        r *= Rotation3::from_axis_angle(&u, angle).matrix();
                    }
                }
            }
            let mut p = Vector3::zeros();
            for ax in translations {
                let d = axis_value(ax, q);
                if d != 0.0 {
                    p += ax.axis * d;
                }
            }
            Frame { r, p }
        }
    }
}

/// Pose of the joint's child body relative to the parent body (X_PB).
pub fn joint_child_in_parent(joint: &Joint, q: &[f64], child_offset_inv: &Frame) -> Frame {
    let x_pf = Frame::from_isometry(&joint.parent_offset);
    x_pf.compose(&joint_transform(joint, q))
        .compose(child_offset_inv)
}

/// Precomputed fixed offsets for fast repeated kinematics.
#[derive(Clone, Debug)]
pub struct Kinematics {
    parent_offsets: Vec<Frame>,
    child_offsets_inv: Vec<Frame>,
}

impl Kinematics {
    pub fn new(model: &Model) -> Kinematics {
        Kinematics {
            parent_offsets: model
                .joints
                .iter()
                .map(|j| Frame::from_isometry(&j.parent_offset))
                .collect(),
            child_offsets_inv: model
                .joints
                .iter()
                .map(|j| Frame::from_isometry(&j.child_offset).inverse())
                .collect(),
        }
    }

    /// X_PB of joint `j`.
    #[inline]
    pub fn child_in_parent(&self, model: &Model, j: usize, q: &[f64]) -> Frame {
        self.parent_offsets[j]
            .compose(&joint_transform(&model.joints[j], q))
            .compose(&self.child_offsets_inv[j])
    }

    /// Poses of all bodies in ground; `out[0]` is ground.
    pub fn body_poses(&self, model: &Model, q: &[f64], out: &mut Vec<Frame>) {
        out.clear();
        out.resize(model.bodies.len(), Frame::IDENTITY);
        for (j, joint) in model.joints.iter().enumerate() {
            let xpb = self.child_in_parent(model, j, q);
            out[joint.child.index()] = out[joint.parent.index()].compose(&xpb);
        }
    }

    /// Joint frame F in ground, given the parent's pose.
    #[inline]
    pub fn joint_frame_in_ground(&self, j: usize, parent_pose: &Frame) -> Frame {
        parent_pose.compose(&self.parent_offsets[j])
    }
}

/// The skew-symmetric part of a 3×3 matrix as a vector: vee((A − Aᵀ)/2).
#[inline]
pub fn vee(a: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        0.5 * (a[(2, 1)] - a[(1, 2)]),
        0.5 * (a[(0, 2)] - a[(2, 0)]),
        0.5 * (a[(1, 0)] - a[(0, 1)]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ms::function::Function;
    use crate::ms::model::CoordId;

    fn axis(axis: [f64; 3], c: Option<u32>) -> TransformAxis {
        TransformAxis {
            axis: Vector3::from(axis),
            coordinate: c.map(CoordId),
            function: match c {
                Some(_) => Function::Linear {
                    slope: 1.0,
                    intercept: 0.0,
                },
                None => Function::Constant { value: 0.0 },
            },
        }
    }

    #[test]
    fn rotations_are_body_fixed() {
        // Z then X (body-fixed): the X axis is the one rotated by the first rotation.
        let joint = Joint {
            name: "j".into(),
            parent: crate::ms::model::BodyId(0),
            child: crate::ms::model::BodyId(1),
            parent_offset: nalgebra::Isometry3::identity(),
            child_offset: nalgebra::Isometry3::identity(),
            kind: JointKind::Custom {
                rotations: [
                    axis([0.0, 0.0, 1.0], Some(0)),
                    axis([1.0, 0.0, 0.0], Some(1)),
                    axis([0.0, 1.0, 0.0], None),
                ],
                translations: [
                    axis([1.0, 0.0, 0.0], Some(2)),
                    axis([0.0, 1.0, 0.0], None),
                    axis([0.0, 0.0, 1.0], None),
                ],
            },
            coordinates: vec![CoordId(0), CoordId(1), CoordId(2)],
        };
        let h = std::f64::consts::FRAC_PI_2;
        let x = joint_transform(&joint, &[h, h, 0.3]);
        // After Z by 90°, body x points along ground y; rotating about it by 90° takes body z
        // to ground... z' = Rz·Rx·ez = Rz·(-ey) = ex.
        let z_body = x.r * Vector3::z();
        assert!((z_body - Vector3::x()).norm() < 1e-12, "{z_body}");
        // Translations are along axes of F, not rotated.
        assert!((x.p - Vector3::new(0.3, 0.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn frame_inverse_and_compose() {
        let r = *Rotation3::from_euler_angles(0.3, -0.2, 1.1).matrix();
        let f = Frame {
            r,
            p: Vector3::new(1.0, 2.0, 3.0),
        };
        let i = f.compose(&f.inverse());
        assert!((i.r - Matrix3::identity()).norm() < 1e-14 && i.p.norm() < 1e-14);
    }
}
