//! `rpl-runtime`: what every rpl-rs node shares.
//!
//! - [`config`]: typed YAML config (`deny_unknown_fields`), `--set key=value` overrides, errors
//!   that name the file and the key.
//! - [`dds`]: the ROS 2 context (domain from the command line, config or `ROS_DOMAIN_ID`;
//!   network selection, loopback-only for tests), topic naming (`rt/lowcmd` = `/lowcmd`), QoS
//!   presets, typed [`Publisher`] / [`Subscription`] that count failures.
//! - [`cdr`]: the CDR bytes those publishers put on the wire, for tools and tests.
//! - [`Clock`]: wall clock or `/clock` sim time. [`Shutdown`] + [`Waiter`]: SIGINT/SIGTERM and
//!   waiting for input without spinning; [`doorbell`]: a node's own threads waking its loop. [`logging`]: `tracing` as text or JSON.
//!   [`health`]: the `/rpl/health` heartbeat.
//! - [`RplNode`]: all of the above assembled for a node's `main`.
//! - [`io`]: the node-loop contract ([`Io`], [`NodeLoop`]) and its DDS driver [`run_dds`];
//!   [`bus`]: the in-memory transport and [`bus::Graph`], many loops in one thread on a
//!   virtual clock.
//!
//! What it does not do: no node logic. Node cores are pure libraries that take their inputs and
//! `now` as arguments; only their `main`s use this crate.
//!
//! Quick start (a node's `main`):
//! ```no_run
//! use rpl_runtime::{CommonArgs, Qos, RplNode, RuntimeConfig, Wake};
//! use rpl_msgs::rpl_msgs::RobotState;
//! # fn main() -> Result<(), rpl_runtime::RuntimeError> {
//! let mut node = RplNode::start("/rpl", "example", &RuntimeConfig::default(), &CommonArgs::default())?;
//! let mut state = node.subscription::<RobotState>("/rpl/state", Qos::Control)?;
//! let mut waiter = node.waiter()?;
//! waiter.register(&mut state)?;
//! while node.wait(&mut waiter, None, &[])? != Wake::Shutdown {
//!     while let Some((s, _info)) = state.take() {
//!         println!("tick {}", s.tick);
//!     }
//! }
//! # Ok(()) }
//! ```

pub mod bus;
pub mod cdr;
mod clock;
pub mod config;
pub mod dds;
mod dds_watch;
pub mod doorbell;
pub mod health;
pub mod io;
pub mod logging;
mod node;
pub mod paths;
mod pubsub;
pub mod shm;
mod shutdown;

pub use clock::Clock;
pub use dds::Qos;
pub use io::{DdsIo, Io, LoopError, Next, NodeLoop, run_dds};
pub use node::{CommonArgs, RplNode, RuntimeConfig};
pub use pubsub::{Publisher, SampleInfo, Subscription};
pub use shutdown::{Shutdown, Waiter, Wake};

/// Errors of the runtime.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// A configuration problem (names file and key).
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    /// Domain id unusable.
    #[error("DDS domain: {0}")]
    Domain(String),
    /// Network selection unusable.
    #[error("DDS network: {0}")]
    Network(String),
    /// DDS participant or node creation failed.
    #[error("DDS: {0}")]
    Dds(String),
    /// A topic could not be created.
    #[error("topic `{topic}`: {message}")]
    Topic {
        /// The topic.
        topic: String,
        /// Why.
        message: String,
    },
    /// A write failed.
    #[error("publish on `{topic}`: {message}")]
    Publish {
        /// The topic.
        topic: String,
        /// Why.
        message: String,
    },
    /// An OS resource failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being set up.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The DDS participant lost a thread: the node can neither send nor receive.
    #[error(
        "the DDS thread `{thread}` ended (RustDDS ends it when its poll is interrupted, e.g. the \
         process was stopped and continued): this node can no longer send or receive"
    )]
    DdsLost {
        /// The thread's name.
        thread: String,
    },
}
