//! `rpl-launch`: starts a whole rpl-rs graph (sim, PD bridge, policy, command source) as separate
//! processes talking over DDS, supervises them, watches the run from outside and writes a run
//! folder: `summary.json`, `trajectory.csv` (the shared reference CSV columns, one row per control
//! step: the state before that step's command) and one log per node.
//!
//! - [`profile`]: launch profiles (`config/launch/*.yaml`): nodes, start order, configs and the
//!   overrides for lockstep, real-time and robot runs.
//! - [`monitor`]: the pure core that turns the topics of a run into trajectory rows and metrics
//!   (fall, distance, height, yaw, command tracking, control-path latencies, drops).
//! - [`supervise`]: child processes: logs to files, exits noticed, ordered SIGTERM/SIGKILL, no
//!   orphans on Linux even when the launcher is killed.
//! - [`summary`]: the run summary (JSON and the terminal text).
//!
//! What it does not do: no robot logic of its own (it never commands motors; on the robot it
//! only asks the bridge for damping when a node fails), no recording (that is the recorder's
//! job), no ROS 2 launch system (the `launch_scripts/ros2/` files wrap the same binaries).
//!
//! Quick start: `rpl-launch --profile falcon_sim --scenario falcon_walk_fwd` (lockstep, the
//! default) or `--realtime`; on the robot `rpl-launch --profile falcon_robot --network eth0
//! --domain-id 0`. See the README.

use std::path::PathBuf;

pub mod monitor;
pub mod profile;
pub mod summary;
pub mod supervise;
pub mod watch;

/// Motors of the G1 29-DoF.
pub const G1_MOTORS: usize = rpl_g1::MOTORS;

pub use rpl_g1::JOINTS as G1_JOINTS;

/// What can go wrong before or around a run (a failed run is a [`summary::Summary`], not this).
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A profile or option value is wrong.
    #[error("{key}: {reason}")]
    Config {
        /// The key (with its file) or option.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A node's executable was not found.
    #[error("no executable {bin} (looked in: {looked}); build the workspace or pass --bin-dir")]
    NoBinary {
        /// The executable.
        bin: String,
        /// Where it was looked for.
        looked: String,
    },
    /// A node could not be started.
    #[error("starting node {node} ({}): {source}", exe.display())]
    Spawn {
        /// The node.
        node: String,
        /// Its executable.
        exe: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}
