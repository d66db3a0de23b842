//! Inverse kinematics of a G1 arm from the robot's URDF: a 7-joint serial chain from a base link
//! (the torso) to a tip link (the wrist), forward kinematics, and a Levenberg-Marquardt solver
//! with joint limits: damping grows with the error (Sugihara's error-damped least squares), so
//! unreachable targets converge to the nearest pose instead of oscillating, and a posture step
//! in the task's null space pulls the arm's redundant degree of freedom toward a rest pose, so it
//! does not drift from solve to solve (without biasing the reached pose). No allocation per
//! solve (fixed-size matrices); the result is always within the limits and finite.
//!
//! Not here: collision avoidance between the arms and the body, the waist joints (the chain starts
//! at the torso, which the locomotion policy moves).

use std::path::Path;

use nalgebra::{Isometry3, SMatrix, SVector, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use thiserror::Error;

/// Joints in an arm chain (shoulder pitch, roll, yaw, elbow, wrist roll, pitch, yaw).
pub const ARM_DOF: usize = rpl_g1::ARM_DOF;

/// Why a chain could not be built or a target solved.
#[derive(Debug, Error)]
pub enum IkError {
    /// The URDF could not be read.
    #[error("URDF {path}: {source}")]
    Urdf {
        /// The file.
        path: String,
        /// What went wrong.
        source: urdf_rs::UrdfError,
    },
    /// No joint path between the links.
    #[error("URDF: no joint chain from `{base}` to `{tip}`")]
    NoChain {
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
    },
    /// The path has the wrong number of moving joints.
    #[error("URDF: the chain from `{base}` to `{tip}` has {n} revolute joints, want {ARM_DOF}")]
    Dof {
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
        /// Revolute joints found.
        n: usize,
    },
    /// A joint type the chain cannot move (prismatic, continuous without limits, floating).
    #[error("URDF: joint `{0}` is neither fixed nor revolute")]
    JointType(String),
    /// A target with NaN or infinite entries.
    #[error("IK target is not finite")]
    NonFinite,
}

/// One revolute joint: its fixed origin in the previous joint's frame, axis, limits.
#[derive(Debug, Clone, Copy)]
struct ChainJoint {
    origin: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
    lower: f64,
    upper: f64,
}

/// A 7-joint chain.
#[derive(Debug, Clone)]
pub struct Chain {
    names: [String; ARM_DOF],
    joints: [ChainJoint; ARM_DOF],
    /// Fixed transform from the last joint's frame to the tip link.
    tip: Isometry3<f64>,
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(r, pi, ya))
}

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    /// Iterations at most.
    pub max_iters: usize,
    /// Damping floor (lambda) of the least squares; the error adds to it.
    pub damping: f64,
    /// Fraction of the way toward the rest pose moved per iteration in the task's null space.
    pub posture: f64,
    /// Weight of the orientation error (m per rad).
    pub rot_weight: f64,
    /// Largest joint step per iteration (rad).
    pub max_step: f64,
    /// Stop when the position error is below this (m) ...
    pub tol_pos: f64,
    /// ... and the orientation error below this (rad).
    pub tol_rot: f64,
}

impl Default for IkOptions {
    fn default() -> IkOptions {
        IkOptions {
            max_iters: 50,
            damping: 1e-3,
            posture: 0.05,
            rot_weight: 0.3,
            max_step: 0.3,
            tol_pos: 1e-3,
            tol_rot: 0.5f64.to_radians(),
        }
    }
}

/// What a solve reached.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkResult {
    /// Position error left (m).
    pub pos_err: f64,
    /// Orientation error left (rad).
    pub rot_err: f64,
    /// Iterations used.
    pub iters: usize,
}

impl Chain {
    /// The chain from `base` to `tip` in the URDF at `path`.
    pub fn from_urdf_file(path: &Path, base: &str, tip: &str) -> Result<Chain, IkError> {
        let robot = urdf_rs::read_file(path)
            .map_err(|source| IkError::Urdf { path: path.display().to_string(), source })?;
        Chain::from_urdf(&robot, base, tip)
    }

    /// The chain from `base` to `tip` in `robot`: fixed joints fold into the next joint's
    /// origin (or the tip transform).
    pub fn from_urdf(robot: &urdf_rs::Robot, base: &str, tip: &str) -> Result<Chain, IkError> {
        let no_chain = || IkError::NoChain { base: base.into(), tip: tip.into() };
        // Walk from the tip up to the base.
        let mut path = Vec::new();
        let mut link = tip.to_string();
        while link != base {
            let j = robot.joints.iter().find(|j| j.child.link == link).ok_or_else(no_chain)?;
            path.push(j);
            link = j.parent.link.clone();
            if path.len() > robot.joints.len() {
                return Err(no_chain());
            }
        }
        path.reverse();
        let mut acc = Isometry3::identity();
        let mut joints = Vec::new();
        let mut names = Vec::new();
        for j in path {
            acc *= pose(&j.origin);
            match j.joint_type {
                urdf_rs::JointType::Fixed => {}
                urdf_rs::JointType::Revolute => {
                    let axis = Unit::new_normalize(Vector3::from(j.axis.xyz.0));
                    joints.push(ChainJoint {
                        origin: acc,
                        axis,
                        lower: j.limit.lower,
                        upper: j.limit.upper,
                    });
                    names.push(j.name.clone());
                    acc = Isometry3::identity();
                }
                _ => return Err(IkError::JointType(j.name.clone())),
            }
        }
        let n = joints.len();
        let dof = || IkError::Dof { base: base.into(), tip: tip.into(), n };
        Ok(Chain {
            names: names.try_into().map_err(|_| dof())?,
            joints: joints.try_into().map_err(|_| dof())?,
            tip: acc,
        })
    }

    /// Joint names, base to tip.
    pub fn names(&self) -> &[String; ARM_DOF] {
        &self.names
    }

    /// Joint limits (lower, upper) in rad.
    pub fn limits(&self) -> [(f64, f64); ARM_DOF] {
        self.joints.map(|j| (j.lower, j.upper))
    }

    /// The tip's pose in the base frame at joint positions `q`.
    pub fn fk(&self, q: &[f64; ARM_DOF]) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for (j, qi) in self.joints.iter().zip(q) {
            t = t * j.origin * UnitQuaternion::from_axis_angle(&j.axis, *qi);
        }
        t * self.tip
    }

    /// Tip pose and the geometric Jacobian (rows: linear x y z, angular x y z) at `q`.
    fn jacobian(&self, q: &[f64; ARM_DOF]) -> (Isometry3<f64>, SMatrix<f64, 6, ARM_DOF>) {
        let mut t = Isometry3::identity();
        let mut axes = [(Vector3::zeros(), Vector3::zeros()); ARM_DOF];
        for (i, (j, qi)) in self.joints.iter().zip(q).enumerate() {
            t *= j.origin;
            axes[i] = (t.translation.vector, t.rotation * j.axis.into_inner());
            t *= UnitQuaternion::from_axis_angle(&j.axis, *qi);
        }
        let tip = t * self.tip;
        let mut jac = SMatrix::<f64, 6, ARM_DOF>::zeros();
        for (i, (p, a)) in axes.iter().enumerate() {
            let lin = a.cross(&(tip.translation.vector - p));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(a);
        }
        (tip, jac)
    }

    /// Clamps `q` into the joint limits.
    pub fn clamp(&self, q: &mut [f64; ARM_DOF]) {
        for (qi, j) in q.iter_mut().zip(&self.joints) {
            *qi = qi.clamp(j.lower, j.upper);
        }
    }

    /// Solves for `target` (tip pose in the base frame) from the start `q` (updated in place,
    /// kept within the limits), the redundancy pulled toward `rest`. Minimizes the position error
    /// and the weighted orientation error.
    pub fn solve(
        &self,
        target: &Isometry3<f64>,
        q: &mut [f64; ARM_DOF],
        rest: &[f64; ARM_DOF],
        opt: &IkOptions,
    ) -> Result<IkResult, IkError> {
        let finite = target.translation.vector.iter().all(|v| v.is_finite())
            && target.rotation.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(IkError::NonFinite);
        }
        if q.iter().any(|v| !v.is_finite()) {
            *q = self.joints.map(|j| 0.0f64.clamp(j.lower, j.upper));
        }
        self.clamp(q);
        let lambda2 = opt.damping * opt.damping;
        let rest = SVector::<f64, ARM_DOF>::from(*rest);
        let mut iters = 0;
        loop {
            let (tip, mut jac) = self.jacobian(q);
            let ep = target.translation.vector - tip.translation.vector;
            let er = (target.rotation * tip.rotation.inverse()).scaled_axis();
            let done = ep.norm() < opt.tol_pos && er.norm() < opt.tol_rot;
            if done || iters >= opt.max_iters {
                return Ok(IkResult { pos_err: ep.norm(), rot_err: er.norm(), iters });
            }
            iters += 1;
            let mut e = Vector6::zeros();
            e.fixed_rows_mut::<3>(0).copy_from(&ep);
            e.fixed_rows_mut::<3>(3).copy_from(&(er * opt.rot_weight));
            for mut row in jac.fixed_rows_mut::<3>(3).row_iter_mut() {
                row *= opt.rot_weight;
            }
            // (J^T J + (E + lambda^2 + mu) I) dq = J^T e + mu (rest - q), E = |e|^2 / 2.
            // The task step: (J^T J + (E + lambda^2) I) dq = J^T e, E = |e|^2 / 2.
            let damp = 0.5 * e.norm_squared() + lambda2;
            let eye = SMatrix::<f64, ARM_DOF, ARM_DOF>::identity();
            let h = jac.transpose() * jac + eye * damp;
            let jjt = jac * jac.transpose() + SMatrix::<f64, 6, 6>::identity() * lambda2;
            let (Some(chol), Some(chol6)) = (h.cholesky(), jjt.cholesky()) else {
                return Ok(IkResult { pos_err: ep.norm(), rot_err: er.norm(), iters });
            };
            // The posture step toward `rest`, projected into the task's null space
            // (N = I - J^T (J J^T + lambda^2)^-1 J), so it moves only the redundant freedom and
            // does not bias the reached pose.
            let null = eye - jac.transpose() * chol6.solve(&jac);
            let posture = null * (rest - SVector::from(*q)) * opt.posture;
            let mut dq = chol.solve(&(jac.transpose() * e)) + posture;
            let n = dq.norm();
            if n > opt.max_step {
                dq *= opt.max_step / n;
            }
            if dq.iter().any(|v| !v.is_finite()) {
                // Cannot happen for finite input (the system is positive definite); never let a
                // non-finite step through.
                return Ok(IkResult { pos_err: ep.norm(), rot_err: er.norm(), iters });
            }
            for (qi, d) in q.iter_mut().zip(dq.iter()) {
                *qi += d;
            }
            self.clamp(q);
        }
    }
}
