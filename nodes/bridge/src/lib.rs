//! `rpl-bridge`: the PD bridge, the only node that commands the G1's motors.
//!
//! - [`bridge::Bridge`] (pure, time injected): zero-torque -> ramp (from the measured pose) ->
//!   hold -> active (policy targets, any subset of the 29 motors, merged) -> damping on request,
//!   e-stop or fault; damping is left only by an explicit request. Safety rules on every LowCmd:
//!   joint limits (URDF intersected with config), a maximum target change per LowCmd, torque
//!   awareness (kp * error within the motor limit), attitude protection, target and state
//!   watchdogs; malformed or non-finite inputs are refused and counted, never forwarded.
//! - [`config`]: its configuration and the URDF limits.
//! - [`node::BridgeLoop`]: the node's loop over any `rpl_runtime::Io` (DDS or the in-memory
//!   bus).
//! - The `rpl-bridge` node: LowState in, RobotState out for the policies, one LowCmd per LowState
//!   (waiting, in sim lockstep, for the targets computed from that tick's state), status out,
//!   requests in from a topic and from the G1's wireless remote.
//!
//! What it does not do: no policy, no trajectory generation beyond the start-up ramp.

pub mod bridge;
pub mod config;
pub mod node;

/// Errors of the bridge.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The URDF could not be read.
    #[error("URDF {0}")]
    Urdf(String),
    /// A config value does not fit the robot.
    #[error("config key `bridge.{key}`: {message}")]
    Config {
        /// Key under `bridge`.
        key: String,
        /// What is wrong.
        message: String,
    },
}

rpl_runtime::node_file! {
    /// The bridge node's config file.
    #[derive(Debug, Clone)]
    pub struct BridgeFile {
        /// The bridge.
        pub bridge: config::BridgeConfig,
    }
}
