//! `rpl-sim`: a MuJoCo G1 that stands in for the robot by speaking its own interface
//! (`rt/lowcmd` in, `rt/lowstate` out, with Unitree's CRC), plus `/clock` and a ground-truth
//! topic the robot does not have.
//!
//! - [`World`] (the only MuJoCo code): loads the MJCF scene and the configured terrain
//!   ([`rpl_terrain`]; each convex part becomes a mesh geom), maps unitree_hg motor slots to
//!   joints by name, and steps physics with the motor law `tau = tau_ff + kp (q* - q) +
//!   kd (dq* - dq)` ([`pd::motor_torque`]) clipped to the model's limits, recomputed every step.
//! - [`gate::CommandGate`]: only frames whose CRC verifies and whose floats are finite reach the
//!   physics; the last good command stays in force; control delay.
//! - [`Sim`]: world + gate + episode randomization (+ the height scan), the pure core the node
//!   and the tests drive: `offer(cmd)`, `advance()`, `lowstate()`, `height_scan()`.
//! - [`height_scan`]: RPL's teachers' privileged height scan (points in the pelvis yaw frame,
//!   pelvis height above the ground under each, the ground found by rays straight down in
//!   [`World::terrain_heights`]), published on `/rpl/sim/height_scan`.
//! - The `rpl-sim` binary runs it on DDS, in lockstep (deterministic, as fast as the round trips
//!   allow) or in real time; `rpl-sim-bench` measures it.
//!
//! - [`bodies`]: the robot's visual meshes per body and their poses, for the depth renderer
//!   (`rpl-raycast`); [`depth::DepthSim`]: cameras mounted on the robot, rendered at a fixed rate
//!   on sim time with noise, dropout, ZED invalid pixels, randomized mounts and latency.
//!
//! What it does not do: no rendering itself (the depth ray caster is its own crate), no policy.

pub mod bodies;
pub mod config;
pub mod depth;
pub mod gate;
pub mod height_scan;
pub mod imu;
pub mod node;
pub mod pd;
mod sim;
mod world;

pub use pd::PdTarget;
pub use sim::{Sim, SimCounts};
pub use world::{BaseState, EpisodeSample, TERRAIN_GROUP, World};

/// Errors of the sim.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The MJCF model could not be loaded or compiled.
    #[error("model {path}: {message}")]
    Model {
        /// The scene file.
        path: String,
        /// MuJoCo's message.
        message: String,
    },
    /// A config value does not fit the model.
    #[error("config key `{key}`: {message}")]
    Config {
        /// Dotted key under `sim`.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The terrain could not be added to the model.
    #[error("terrain: {0}")]
    Terrain(String),
    /// A depth frame could not be rendered (e.g. non-finite poses).
    #[error("depth render: {0}")]
    Render(String),
    /// The depth render worker is gone (it panicked): no more frames will come.
    #[error("depth render worker stopped")]
    RenderWorkerLost,
}
