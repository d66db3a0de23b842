//! `rpl-g1`: the Unitree G1 29-DoF joint table, the one place the stack learns which motor is
//! which: names (as the URDF and MuJoCo model spell them), unitree_hg motor indices (the order
//! of `LowCmd.motor_cmd` / `LowState.motor_state`, the policies' and the bridge's order), and the
//! body groups (legs, waist, arms).
//!
//! What it does not do: no limits, gains or poses (configs and the URDF hold those), no other
//! robot.

use std::ops::Range;

/// Motors of the G1 29-DoF (unitree_hg slots 0..28).
pub const MOTORS: usize = 29;

/// Joint names by motor index.
pub const JOINTS: [&str; MOTORS] = [
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
];

/// The left leg's motors (hip pitch, roll, yaw, knee, ankle pitch, roll).
pub const LEFT_LEG: Range<usize> = 0..6;
/// The right leg's motors.
pub const RIGHT_LEG: Range<usize> = 6..12;
/// Both legs.
pub const LEGS: Range<usize> = 0..12;
/// The waist (yaw, roll, pitch).
pub const WAIST: Range<usize> = 12..15;
/// Legs and waist: what a locomotion policy drives.
pub const LOWER_BODY: Range<usize> = 0..15;
/// Joints per arm (shoulder pitch, roll, yaw, elbow, wrist roll, pitch, yaw).
pub const ARM_DOF: usize = 7;
/// The left arm's motors.
pub const LEFT_ARM: Range<usize> = 15..22;
/// The right arm's motors.
pub const RIGHT_ARM: Range<usize> = 22..29;
/// Both arms: the upper body a teleoperator or an upper-body policy drives.
pub const ARMS: Range<usize> = 15..29;

/// A body group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    /// Left leg.
    LeftLeg,
    /// Right leg.
    RightLeg,
    /// Waist.
    Waist,
    /// Left arm.
    LeftArm,
    /// Right arm.
    RightArm,
}

impl Group {
    /// The group's motors.
    pub fn motors(self) -> Range<usize> {
        match self {
            Group::LeftLeg => LEFT_LEG,
            Group::RightLeg => RIGHT_LEG,
            Group::Waist => WAIST,
            Group::LeftArm => LEFT_ARM,
            Group::RightArm => RIGHT_ARM,
        }
    }
}

/// The group of motor `m` (None past the last motor).
pub fn group(m: usize) -> Option<Group> {
    [Group::LeftLeg, Group::RightLeg, Group::Waist, Group::LeftArm, Group::RightArm]
        .into_iter()
        .find(|g| g.motors().contains(&m))
}

/// The motor index of joint `name` (with or without the `_joint` suffix).
pub fn motor(name: &str) -> Option<usize> {
    JOINTS.iter().position(|j| *j == name || j.strip_suffix("_joint") == Some(name))
}

/// The arm joints' names without their side (`shoulder_pitch_joint`, ...), in motor order.
pub fn arm_joint(k: usize) -> Option<&'static str> {
    JOINTS.get(LEFT_ARM.start + k).filter(|_| k < ARM_DOF).and_then(|j| j.strip_prefix("left_"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_groups_tile_the_motors_in_order() {
        let mut all: Vec<usize> = Vec::new();
        for g in [Group::LeftLeg, Group::RightLeg, Group::Waist, Group::LeftArm, Group::RightArm] {
            all.extend(g.motors());
        }
        assert_eq!(all, (0..MOTORS).collect::<Vec<_>>());
        assert_eq!((LEGS.end, WAIST.end, ARMS.start), (RIGHT_LEG.end, LOWER_BODY.end, WAIST.end));
        assert_eq!(group(18), Some(Group::LeftArm));
        assert_eq!(group(29), None);
    }

    #[test]
    fn names_match_their_groups_and_find_their_motor() {
        for (m, name) in JOINTS.iter().enumerate() {
            let side = match group(m) {
                Some(Group::LeftLeg | Group::LeftArm) => "left_",
                Some(Group::RightLeg | Group::RightArm) => "right_",
                Some(Group::Waist) => "waist_",
                None => unreachable!(),
            };
            assert!(name.starts_with(side) && name.ends_with("_joint"), "{name}");
            assert_eq!(motor(name), Some(m));
        }
        assert_eq!(motor("left_knee"), Some(3));
        assert_eq!(motor("knee"), None);
        assert_eq!(arm_joint(3), Some("elbow_joint"));
        assert_eq!(arm_joint(7), None);
        for k in 0..ARM_DOF {
            let right = JOINTS[RIGHT_ARM.start + k].strip_prefix("right_");
            assert_eq!(arm_joint(k), right, "the arms mirror each other");
        }
    }
}
