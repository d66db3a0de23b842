//! The bridge's configuration (`bridge:` section) and the joint limits it derives from the
//! robot's URDF.

use std::path::Path;

use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

use crate::BridgeError;

/// Motors the bridge commands (G1 29 DoF, unitree_hg slots 0..28).
pub const MOTORS: usize = rpl_g1::MOTORS;

/// Optional per-motor limits that tighten the URDF's.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct LimitOverrides {
    /// Lower position limits (rad), all motors.
    #[serde(default)]
    pub lower: Option<Vec<f64>>,
    /// Upper position limits (rad), all motors.
    #[serde(default)]
    pub upper: Option<Vec<f64>>,
    /// Torque limits (N m), all motors.
    #[serde(default)]
    pub torque: Option<Vec<f64>>,
}

/// Watchdog timing (s).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Watchdog {
    /// Targets older than this stop being followed: the last ones are held.
    #[serde(default = "d_target_timeout")]
    pub target_timeout: f64,
    /// After holding this long with no fresh targets: damping.
    #[serde(default = "d_hold_time")]
    pub hold_time: f64,
    /// A LowState older than this (no new one arriving): damping.
    #[serde(default = "d_state_timeout")]
    pub state_timeout: f64,
}

fn d_target_timeout() -> f64 {
    0.06
}
fn d_hold_time() -> f64 {
    0.25
}
fn d_state_timeout() -> f64 {
    0.05
}

impl Default for Watchdog {
    fn default() -> Self {
        Watchdog {
            target_timeout: d_target_timeout(),
            hold_time: d_hold_time(),
            state_timeout: d_state_timeout(),
        }
    }
}

/// In sim lockstep: the LowCmd of a control tick waits for that tick's targets.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct LockstepWait {
    /// Wait at control ticks.
    #[serde(default)]
    pub enabled: bool,
    /// Ticks per control step (the policies' decimation).
    #[serde(default = "one")]
    pub decimation: u32,
    /// First control tick.
    #[serde(default)]
    pub first_tick: u32,
    /// Target topics that must have delivered the tick's targets.
    #[serde(default)]
    pub wait_for: Vec<String>,
    /// Wall seconds to wait before treating the policy as stale.
    #[serde(default = "d_wait")]
    pub timeout: f64,
}

fn one() -> u32 {
    1
}
fn d_wait() -> f64 {
    1.0
}

/// Topic names.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Topics {
    /// Robot state in.
    #[serde(default = "t_lowstate")]
    pub lowstate: String,
    /// Commands out.
    #[serde(default = "t_lowcmd")]
    pub lowcmd: String,
    /// Robot state for the policies out.
    #[serde(default = "t_state")]
    pub state: String,
    /// Target topics in (any subset of motors each).
    #[serde(default = "t_targets")]
    pub targets: Vec<String>,
    /// Status out.
    #[serde(default = "t_status")]
    pub status: String,
    /// Requests in.
    #[serde(default = "t_request")]
    pub request: String,
}

fn t_lowstate() -> String {
    "rt/lowstate".into()
}
fn t_lowcmd() -> String {
    "rt/lowcmd".into()
}
fn t_state() -> String {
    "/rpl/state".into()
}
fn t_targets() -> Vec<String> {
    vec!["/rpl/action/lower".into(), "/rpl/action/upper".into()]
}
fn t_status() -> String {
    "/rpl/bridge/status".into()
}
fn t_request() -> String {
    "/rpl/bridge/request".into()
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            lowstate: t_lowstate(),
            lowcmd: t_lowcmd(),
            state: t_state(),
            targets: t_targets(),
            status: t_status(),
            request: t_request(),
        }
    }
}

/// Everything the bridge needs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// The robot's URDF (joint limits and torque limits; may use `{assets}`).
    pub urdf: String,
    /// URDF joint name of each motor 0..28.
    pub joints: Vec<String>,
    /// Tighter limits than the URDF's.
    #[serde(default)]
    pub limits: LimitOverrides,
    /// Pose of the start-up ramp and of hold (rad).
    pub default_pose: Vec<f64>,
    /// Gains while ramping and holding, and for targets that carry none.
    pub hold_kp: Vec<f64>,
    /// Damping while ramping and holding, and for targets that carry none.
    pub hold_kd: Vec<f64>,
    /// Damping gains in the damping state (kp = 0).
    pub damping_kd: Vec<f64>,
    /// LowCmd.mode_pr (0 = PR, 1 = AB).
    #[serde(default)]
    pub mode_pr: u8,
    /// Seconds of the start-up ramp from the measured pose to the default pose.
    #[serde(default = "d_ramp")]
    pub ramp_time: f64,
    /// Largest change of a position target per LowCmd (rad).
    #[serde(default = "d_step")]
    pub max_target_step: f64,
    /// Targets are kept within `q +- margin * torque_limit / kp`, so kp * error never exceeds
    /// the motor's torque limit (times the margin).
    #[serde(default = "d_margin")]
    pub torque_error_margin: f64,
    /// Pelvis tilt (rad) beyond which the bridge goes to damping.
    #[serde(default = "d_tilt")]
    pub tilt_limit: f64,
    /// Watchdog timing.
    #[serde(default)]
    pub watchdog: Watchdog,
    /// Start the ramp by itself on the first good LowState (sim); else wait for a request.
    #[serde(default)]
    pub auto_start: bool,
    /// Go from hold to active by itself when fresh targets exist (sim); else wait for a request.
    #[serde(default)]
    pub auto_activate: bool,
    /// Take requests from the G1's wireless remote (start = ramp, A = activate, select = damp,
    /// L2 + B = e-stop).
    #[serde(default = "yes")]
    pub remote: bool,
    /// Sim lockstep waiting.
    #[serde(default)]
    pub lockstep: LockstepWait,
    /// Seconds between periodic status messages.
    #[serde(default = "d_status")]
    pub status_period: f64,
    /// Topic names.
    #[serde(default)]
    pub topics: Topics,
}

fn d_ramp() -> f64 {
    3.0
}
fn d_step() -> f64 {
    1.0
}
fn d_margin() -> f64 {
    1.0
}
fn d_tilt() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}
fn d_status() -> f64 {
    0.1
}

fn table(key: &str, v: &[f64], nonneg: bool) -> Result<(), KeyError> {
    if v.len() != MOTORS {
        return Err(KeyError::new(key, format!("needs {MOTORS} values, has {}", v.len())));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite() || (nonneg && *x < 0.0)) {
        return Err(KeyError::new(
            format!("{key}[{i}]"),
            if nonneg { "must be finite and >= 0" } else { "must be finite" },
        ));
    }
    Ok(())
}

impl Validate for BridgeConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if self.joints.len() != MOTORS {
            return Err(KeyError::new(
                "joints",
                format!("needs {MOTORS} joint names, has {}", self.joints.len()),
            ));
        }
        table("default_pose", &self.default_pose, false)?;
        table("hold_kp", &self.hold_kp, true)?;
        table("hold_kd", &self.hold_kd, true)?;
        table("damping_kd", &self.damping_kd, true)?;
        for (key, v) in [("limits.lower", &self.limits.lower), ("limits.upper", &self.limits.upper)]
        {
            if let Some(v) = v {
                table(key, v, false)?;
            }
        }
        if let Some(v) = &self.limits.torque {
            table("limits.torque", v, true)?;
        }
        for (key, v, zero_ok) in [
            ("ramp_time", self.ramp_time, true),
            ("max_target_step", self.max_target_step, false),
            ("torque_error_margin", self.torque_error_margin, false),
            ("tilt_limit", self.tilt_limit, false),
            ("status_period", self.status_period, false),
            ("watchdog.target_timeout", self.watchdog.target_timeout, false),
            ("watchdog.hold_time", self.watchdog.hold_time, true),
            ("watchdog.state_timeout", self.watchdog.state_timeout, false),
        ] {
            if !(v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0))) {
                return Err(KeyError::new(
                    key,
                    format!("must be {} 0, got {v}", if zero_ok { ">=" } else { ">" }),
                ));
            }
        }
        if self.mode_pr > 1 {
            return Err(KeyError::new("mode_pr", "must be 0 (PR) or 1 (AB)"));
        }
        if self.lockstep.enabled
            && (self.lockstep.decimation == 0
                || self.lockstep.timeout.is_nan()
                || self.lockstep.timeout <= 0.0)
        {
            return Err(KeyError::new("lockstep", "needs decimation >= 1 and a positive timeout"));
        }
        Ok(())
    }
}

/// Per-motor position and torque limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Lower position limits (rad).
    pub lower: [f64; MOTORS],
    /// Upper position limits (rad).
    pub upper: [f64; MOTORS],
    /// Torque limits (N m).
    pub torque: [f64; MOTORS],
}

impl Limits {
    /// The URDF's joint limits for the configured joints, intersected with the overrides.
    pub fn from_urdf(cfg: &BridgeConfig, urdf: &Path) -> Result<Limits, BridgeError> {
        let robot = urdf_rs::read_file(urdf)
            .map_err(|e| BridgeError::Urdf(format!("{}: {e}", urdf.display())))?;
        let mut l = Limits { lower: [0.0; MOTORS], upper: [0.0; MOTORS], torque: [0.0; MOTORS] };
        for (i, name) in cfg.joints.iter().enumerate() {
            let j = robot.joints.iter().find(|j| &j.name == name).ok_or_else(|| {
                BridgeError::Config {
                    key: format!("joints[{i}]"),
                    message: format!("no joint `{name}` in {}", urdf.display()),
                }
            })?;
            let lim = &j.limit;
            if !(lim.lower < lim.upper && lim.effort > 0.0) {
                return Err(BridgeError::Config {
                    key: format!("joints[{i}]"),
                    message: format!("joint `{name}` has no usable limits in the URDF"),
                });
            }
            l.lower[i] = lim.lower;
            l.upper[i] = lim.upper;
            l.torque[i] = lim.effort;
        }
        let o = &cfg.limits;
        for i in 0..MOTORS {
            if let Some(v) = &o.lower {
                l.lower[i] = l.lower[i].max(v[i]);
            }
            if let Some(v) = &o.upper {
                l.upper[i] = l.upper[i].min(v[i]);
            }
            if let Some(v) = &o.torque {
                l.torque[i] = l.torque[i].min(v[i]);
            }
            if l.lower[i] > l.upper[i] {
                return Err(BridgeError::Config {
                    key: format!("limits.lower[{i}]"),
                    message: "the limits of this motor do not overlap the URDF's".into(),
                });
            }
        }
        Ok(l)
    }
}
