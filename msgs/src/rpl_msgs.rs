//! `rpl_msgs`: the project's own messages (commands, policy targets, robot state, depth
//! observation, bridge status and requests, node health). Definitions: `msgs/ros2/rpl_msgs/msg`.

use serde::{Deserialize, Serialize};

use crate::{builtin_interfaces::Time, ros_message, std_msgs::Header};

/// Joints in the G1 29-DoF robot state (unitree_hg motor slots 0..28).
pub const NUM_JOINTS: usize = rpl_g1::MOTORS;

/// Locomotion goal: velocity, yaw rate, stance/walk, base height, torso orientation.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LocomotionCommand {
    /// Stamp of the command.
    pub header: Header,
    /// [`Self::MODE_STANCE`] or [`Self::MODE_WALK`].
    pub mode: u8,
    /// Forward velocity (m/s).
    pub vx: f32,
    /// Lateral velocity (m/s), left positive.
    pub vy: f32,
    /// Yaw rate (rad/s).
    pub yaw_rate: f32,
    /// Pelvis height target (m).
    pub base_height: f32,
    /// Torso yaw target (rad).
    pub waist_yaw: f32,
    /// Torso roll target (rad).
    pub waist_roll: f32,
    /// Torso pitch target (rad).
    pub waist_pitch: f32,
}
ros_message!(LocomotionCommand, "ros2", "rpl_msgs", "LocomotionCommand", [Header]);

impl LocomotionCommand {
    /// Stand in place; base height and torso orientation are tracked.
    pub const MODE_STANCE: u8 = 0;
    /// Walk at the commanded velocity.
    pub const MODE_WALK: u8 = 1;
}

/// Upper-body goal: absolute joint targets by motor index.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct UpperBodyCommand {
    /// Stamp of the command.
    pub header: Header,
    /// unitree_hg motor indices.
    pub joint_indices: Vec<u8>,
    /// Absolute targets (rad), one per index.
    pub q: Vec<f32>,
}
ros_message!(UpperBodyCommand, "ros2", "rpl_msgs", "UpperBodyCommand", [Header]);

/// Joint targets computed by a policy from one robot state.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointTargets {
    /// Stamp: when the targets were computed.
    pub header: Header,
    /// Stamp of the [`RobotState`] they were computed from.
    pub state_stamp: Time,
    /// LowState tick of that state.
    pub state_tick: u32,
    /// Producer.
    pub source: String,
    /// unitree_hg motor indices.
    pub joint_indices: Vec<u8>,
    /// Position targets (rad).
    pub q: Vec<f32>,
    /// Per-joint kp, or empty for the bridge's configured gains.
    pub kp: Vec<f32>,
    /// Per-joint kd, or empty for the bridge's configured gains.
    pub kd: Vec<f32>,
}
ros_message!(JointTargets, "ros2", "rpl_msgs", "JointTargets", [Header, Time]);

/// The G1 wireless remote, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WirelessRemote {
    /// Bit set of `BUTTON_*`.
    pub buttons: u16,
    /// Left stick x.
    pub lx: f32,
    /// Left stick y.
    pub ly: f32,
    /// Right stick x.
    pub rx: f32,
    /// Right stick y.
    pub ry: f32,
}
ros_message!(WirelessRemote, "ros2", "rpl_msgs", "WirelessRemote", []);

impl WirelessRemote {
    /// R1.
    pub const BUTTON_R1: u16 = 1;
    /// L1.
    pub const BUTTON_L1: u16 = 1 << 1;
    /// Start.
    pub const BUTTON_START: u16 = 1 << 2;
    /// Select.
    pub const BUTTON_SELECT: u16 = 1 << 3;
    /// R2.
    pub const BUTTON_R2: u16 = 1 << 4;
    /// L2.
    pub const BUTTON_L2: u16 = 1 << 5;
    /// F1.
    pub const BUTTON_F1: u16 = 1 << 6;
    /// F2.
    pub const BUTTON_F2: u16 = 1 << 7;
    /// A.
    pub const BUTTON_A: u16 = 1 << 8;
    /// B.
    pub const BUTTON_B: u16 = 1 << 9;
    /// X.
    pub const BUTTON_X: u16 = 1 << 10;
    /// Y.
    pub const BUTTON_Y: u16 = 1 << 11;
    /// D-pad up.
    pub const BUTTON_UP: u16 = 1 << 12;
    /// D-pad right.
    pub const BUTTON_RIGHT: u16 = 1 << 13;
    /// D-pad down.
    pub const BUTTON_DOWN: u16 = 1 << 14;
    /// D-pad left.
    pub const BUTTON_LEFT: u16 = 1 << 15;

    /// Decodes `LowState.wireless_remote`: u16 buttons at bytes 2-3, f32 sticks lx @4, rx @8,
    /// ry @12, ly @20 (little endian).
    pub fn from_raw(raw: &[u8; 40]) -> WirelessRemote {
        let f = |o: usize| f32::from_le_bytes([raw[o], raw[o + 1], raw[o + 2], raw[o + 3]]);
        WirelessRemote {
            buttons: u16::from_le_bytes([raw[2], raw[3]]),
            lx: f(4),
            rx: f(8),
            ry: f(12),
            ly: f(20),
        }
    }

    /// Encodes into the raw layout [`Self::from_raw`] reads (other bytes zero).
    pub fn to_raw(&self) -> [u8; 40] {
        let mut raw = [0u8; 40];
        raw[2..4].copy_from_slice(&self.buttons.to_le_bytes());
        raw[4..8].copy_from_slice(&self.lx.to_le_bytes());
        raw[8..12].copy_from_slice(&self.rx.to_le_bytes());
        raw[12..16].copy_from_slice(&self.ry.to_le_bytes());
        raw[20..24].copy_from_slice(&self.ly.to_le_bytes());
        raw
    }

    /// Whether every button in `mask` is held.
    pub fn pressed(&self, mask: u16) -> bool {
        self.buttons & mask == mask
    }
}

/// Robot state for the policies, in motor order 0..28.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RobotState {
    /// Stamp: when the LowState was received (sim time in sim).
    pub header: Header,
    /// LowState tick.
    pub tick: u32,
    /// Robot type from LowState.
    pub mode_machine: u8,
    /// Joint positions (rad).
    pub q: [f32; NUM_JOINTS],
    /// Joint velocities (rad/s).
    pub dq: [f32; NUM_JOINTS],
    /// Estimated joint torques (N m).
    pub tau_est: [f32; NUM_JOINTS],
    /// Pelvis orientation w, x, y, z.
    pub quaternion: [f32; 4],
    /// Pelvis angular velocity, body frame (rad/s).
    pub gyroscope: [f32; 3],
    /// Body-frame acceleration (m/s^2).
    pub accelerometer: [f32; 3],
    /// Roll, pitch, yaw (rad).
    pub rpy: [f32; 3],
    /// Gravity direction (0, 0, -1) in the pelvis frame.
    pub projected_gravity: [f32; 3],
    /// Decoded wireless remote.
    pub remote: WirelessRemote,
}
ros_message!(RobotState, "ros2", "rpl_msgs", "RobotState", [Header, WirelessRemote]);

/// Stacked, preprocessed multi-view depth with per-camera DFSV scales.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DepthObservation {
    /// Stamp of the observation.
    pub header: Header,
    /// Camera names in stacking order.
    pub camera_names: Vec<String>,
    /// Capture stamp per camera.
    pub source_stamps: Vec<Time>,
    /// DFSV scale per camera.
    pub dfsv_scales: Vec<f32>,
    /// Rows per camera image.
    pub height: u32,
    /// Columns per camera image.
    pub width: u32,
    /// Near clip (m).
    pub near: f32,
    /// Far clip (m).
    pub far: f32,
    /// `[camera][row][col]`, `cameras * height * width` values.
    pub data: Vec<f32>,
}
ros_message!(DepthObservation, "ros2", "rpl_msgs", "DepthObservation", [Header, Time]);

/// State and counters of the PD bridge.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BridgeStatus {
    /// Stamp.
    pub header: Header,
    /// `STATE_*`.
    pub state: u8,
    /// Why the last transition happened.
    pub reason: String,
    /// Time in the current state (s).
    pub time_in_state: f64,
    /// `FAULT_*` bits active now.
    pub faults: u32,
    /// LowState frames received.
    pub lowstate_received: u64,
    /// LowState frames rejected (CRC, non-finite).
    pub lowstate_rejected: u64,
    /// Target messages received.
    pub targets_received: u64,
    /// Target messages rejected.
    pub targets_rejected: u64,
    /// LowCmd frames sent.
    pub lowcmd_sent: u64,
    /// Age of the newest targets (s), -1 if none.
    pub target_age: f64,
}
ros_message!(BridgeStatus, "ros2", "rpl_msgs", "BridgeStatus", [Header]);

impl BridgeStatus {
    /// All motors disabled (start).
    pub const STATE_ZERO_TORQUE: u8 = 0;
    /// Moving from the measured pose to the default pose.
    pub const STATE_RAMP: u8 = 1;
    /// Holding the default pose.
    pub const STATE_HOLD: u8 = 2;
    /// Forwarding policy targets.
    pub const STATE_ACTIVE: u8 = 3;
    /// Damping: kp = 0, kd from config.
    pub const STATE_DAMPING: u8 = 4;
    /// LowState too old.
    pub const FAULT_STATE_STALE: u32 = 1;
    /// Targets too old.
    pub const FAULT_TARGETS_STALE: u32 = 1 << 1;
    /// Pelvis tilt beyond the limit.
    pub const FAULT_TILT: u32 = 1 << 2;
    /// Emergency stop requested.
    pub const FAULT_ESTOP: u32 = 1 << 3;
    /// Malformed or non-finite input.
    pub const FAULT_BAD_INPUT: u32 = 1 << 4;
}

/// A request to change the bridge's state.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BridgeRequest {
    /// Stamp.
    pub header: Header,
    /// `REQUEST_*`.
    pub request: u8,
    /// Logged with the transition.
    pub reason: String,
}
ros_message!(BridgeRequest, "ros2", "rpl_msgs", "BridgeRequest", [Header]);

impl BridgeRequest {
    /// Disable all motors.
    pub const REQUEST_ZERO_TORQUE: u8 = 0;
    /// Ramp to the default pose, then hold.
    pub const REQUEST_START: u8 = 1;
    /// Forward policy targets.
    pub const REQUEST_ACTIVATE: u8 = 2;
    /// Damping mode.
    pub const REQUEST_DAMP: u8 = 3;
    /// Emergency stop (damping with the e-stop fault).
    pub const REQUEST_ESTOP: u8 = 4;
}

/// Heartbeat of a node.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct NodeHealth {
    /// Stamp.
    pub header: Header,
    /// Fully qualified node name.
    pub node: String,
    /// `LEVEL_*`.
    pub level: u8,
    /// Human-readable summary.
    pub message: String,
    /// Heartbeat counter.
    pub seq: u64,
    /// Seconds since start.
    pub uptime: f64,
    /// Counter names.
    pub counter_names: Vec<String>,
    /// Counter values, one per name.
    pub counter_values: Vec<u64>,
}
ros_message!(NodeHealth, "ros2", "rpl_msgs", "NodeHealth", [Header]);

impl NodeHealth {
    /// Working normally.
    pub const LEVEL_OK: u8 = 0;
    /// Degraded.
    pub const LEVEL_WARN: u8 = 1;
    /// Failing.
    pub const LEVEL_ERROR: u8 = 2;
}

/// Terrain heights around the robot for privileged (teacher) policies, from the sim's ground
/// truth: a grid in the pelvis yaw frame, the world height of the terrain under each point and
/// of the pelvis, in f64 (a consumer computes its value in the order it needs).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct HeightScan {
    /// Stamp: the sim time of the state it was computed from.
    pub header: Header,
    /// LowState tick of that state.
    pub tick: u32,
    /// Point offsets along x (m), rear to front.
    pub x: Vec<f32>,
    /// Point offsets along y (m), right to left.
    pub y: Vec<f32>,
    /// Pelvis height (world z, m).
    pub pelvis_z: f64,
    /// `x.len() * y.len()` terrain heights (world z, m), x-major: index `y.len() * ix + iy`;
    /// `-inf` where no terrain is under the point.
    pub terrain_z: Vec<f64>,
}
ros_message!(HeightScan, "ros2", "rpl_msgs", "HeightScan", [Header]);

/// The state of a scripted task with a verdict (e.g. crossing RPL's sim-to-sim course).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TaskStatus {
    /// Stamp (sim time).
    pub header: Header,
    /// The task's name.
    pub task: String,
    /// `STATE_*`.
    pub state: u8,
    /// The phase now.
    pub phase: String,
    /// Why it passed or failed (empty while running).
    pub reason: String,
    /// How far it got: the pelvis x reached in the current leg (m).
    pub progress: f64,
    /// Legs (crossings) passed so far.
    pub legs_passed: u32,
    /// Seconds of the task so far (sim time).
    pub elapsed: f64,
}
ros_message!(TaskStatus, "ros2", "rpl_msgs", "TaskStatus", [Header]);

impl TaskStatus {
    /// Not decided yet.
    pub const STATE_RUNNING: u8 = 0;
    /// Passed.
    pub const STATE_PASS: u8 = 1;
    /// Failed.
    pub const STATE_FAIL: u8 = 2;
}

/// A policy's raw output at one step: its action after the clip, by motor.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PolicyOutput {
    /// Stamp: when it was computed.
    pub header: Header,
    /// Stamp of the RobotState it was computed from.
    pub state_stamp: Time,
    /// LowState tick of that state.
    pub state_tick: u32,
    /// The policy.
    pub source: String,
    /// unitree_hg motor of each action element.
    pub joint_indices: Vec<u8>,
    /// Clipped raw action, one per index.
    pub action: Vec<f32>,
}
ros_message!(PolicyOutput, "ros2", "rpl_msgs", "PolicyOutput", [Header, Time]);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remote_decodes_the_documented_layout() {
        let mut raw = [0u8; 40];
        raw[2] = 0b0000_0101; // R1 + start
        raw[3] = 0b0000_0001; // A
        raw[4..8].copy_from_slice(&0.5f32.to_le_bytes());
        raw[8..12].copy_from_slice(&(-0.25f32).to_le_bytes());
        raw[12..16].copy_from_slice(&1.0f32.to_le_bytes());
        raw[20..24].copy_from_slice(&(-1.0f32).to_le_bytes());
        let r = WirelessRemote::from_raw(&raw);
        assert_eq!(
            r.buttons,
            WirelessRemote::BUTTON_R1 | WirelessRemote::BUTTON_START | WirelessRemote::BUTTON_A
        );
        assert!(r.pressed(WirelessRemote::BUTTON_A | WirelessRemote::BUTTON_R1));
        assert!(!r.pressed(WirelessRemote::BUTTON_B));
        assert_eq!((r.lx, r.rx, r.ry, r.ly), (0.5, -0.25, 1.0, -1.0));
        assert_eq!(r.to_raw(), raw);
    }

    #[test]
    fn constants_match_the_msg_definitions() {
        // The Rust constants and the .msg constants are written twice; keep them equal.
        let check = |def: &str, name: &str, value: u64| {
            let line = def
                .lines()
                .find(|l| l.split('#').next().unwrap_or("").contains(&format!(" {name}=")))
                .unwrap_or_else(|| panic!("{name} missing"));
            let v: u64 = line
                .split('=')
                .nth(1)
                .and_then(|v| v.split('#').next())
                .map(str::trim)
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{name} unparsable"));
            assert_eq!(v, value, "{name}");
        };
        use crate::RosMessage;
        let lc = LocomotionCommand::TYPE.definition;
        check(lc, "MODE_STANCE", 0);
        check(lc, "MODE_WALK", 1);
        let wr = WirelessRemote::TYPE.definition;
        for (n, v) in [
            ("BUTTON_R1", WirelessRemote::BUTTON_R1),
            ("BUTTON_L1", WirelessRemote::BUTTON_L1),
            ("BUTTON_START", WirelessRemote::BUTTON_START),
            ("BUTTON_SELECT", WirelessRemote::BUTTON_SELECT),
            ("BUTTON_R2", WirelessRemote::BUTTON_R2),
            ("BUTTON_L2", WirelessRemote::BUTTON_L2),
            ("BUTTON_F1", WirelessRemote::BUTTON_F1),
            ("BUTTON_F2", WirelessRemote::BUTTON_F2),
            ("BUTTON_A", WirelessRemote::BUTTON_A),
            ("BUTTON_B", WirelessRemote::BUTTON_B),
            ("BUTTON_X", WirelessRemote::BUTTON_X),
            ("BUTTON_Y", WirelessRemote::BUTTON_Y),
            ("BUTTON_UP", WirelessRemote::BUTTON_UP),
            ("BUTTON_RIGHT", WirelessRemote::BUTTON_RIGHT),
            ("BUTTON_DOWN", WirelessRemote::BUTTON_DOWN),
            ("BUTTON_LEFT", WirelessRemote::BUTTON_LEFT),
        ] {
            check(wr, n, u64::from(v));
        }
        let bs = BridgeStatus::TYPE.definition;
        for (n, v) in [
            ("STATE_ZERO_TORQUE", BridgeStatus::STATE_ZERO_TORQUE),
            ("STATE_RAMP", BridgeStatus::STATE_RAMP),
            ("STATE_HOLD", BridgeStatus::STATE_HOLD),
            ("STATE_ACTIVE", BridgeStatus::STATE_ACTIVE),
            ("STATE_DAMPING", BridgeStatus::STATE_DAMPING),
        ] {
            check(bs, n, u64::from(v));
        }
        for (n, v) in [
            ("FAULT_STATE_STALE", BridgeStatus::FAULT_STATE_STALE),
            ("FAULT_TARGETS_STALE", BridgeStatus::FAULT_TARGETS_STALE),
            ("FAULT_TILT", BridgeStatus::FAULT_TILT),
            ("FAULT_ESTOP", BridgeStatus::FAULT_ESTOP),
            ("FAULT_BAD_INPUT", BridgeStatus::FAULT_BAD_INPUT),
        ] {
            check(bs, n, u64::from(v));
        }
        let br = BridgeRequest::TYPE.definition;
        for (n, v) in [
            ("REQUEST_ZERO_TORQUE", BridgeRequest::REQUEST_ZERO_TORQUE),
            ("REQUEST_START", BridgeRequest::REQUEST_START),
            ("REQUEST_ACTIVATE", BridgeRequest::REQUEST_ACTIVATE),
            ("REQUEST_DAMP", BridgeRequest::REQUEST_DAMP),
            ("REQUEST_ESTOP", BridgeRequest::REQUEST_ESTOP),
        ] {
            check(br, n, u64::from(v));
        }
        let nh = NodeHealth::TYPE.definition;
        check(nh, "LEVEL_OK", 0);
        check(nh, "LEVEL_WARN", 1);
        check(nh, "LEVEL_ERROR", 2);
        let ts = TaskStatus::TYPE.definition;
        check(ts, "STATE_RUNNING", u64::from(TaskStatus::STATE_RUNNING));
        check(ts, "STATE_PASS", u64::from(TaskStatus::STATE_PASS));
        check(ts, "STATE_FAIL", u64::from(TaskStatus::STATE_FAIL));
    }
}
