//! `rpl-policy`: runs learned policies from a config file.
//!
//! - [`spec`]: the declarative description: ONNX inputs (observation terms with scale, clip,
//!   order and frame history; recurrent state; depth and DFSV tensors), the action mapping
//!   (clip, scale, default offset, residual upper-body reference, passthrough, joint-limit clip),
//!   timing and PD gains. A new policy is a new YAML file.
//! - [`obs::ObservationBuilder`] and [`action::ActionMapper`]: the pure parts, buffers sized
//!   once.
//! - [`engine::Engine`]: planned once at load with fixed shapes, on tract-onnx (any model) or
//!   the [`native`] executor (MLP and transformer policies, faster, bit-identical across CPUs);
//!   a model whose inputs do not match its spec is refused with a message naming the input.
//! - [`Policy`]: one control step = check inputs, build observations, infer, check outputs,
//!   map to targets. Non-finite values never leave it.
//! - [`node_loop::PolicyLoop`]: the node's loop over any `rpl_runtime::Io` (DDS or the
//!   in-memory bus).
//! - The `rpl-policy` node runs a policy on `/rpl/state` (and the commands), publishing
//!   `/rpl/action/*` targets stamped with the state they came from.
//!
//! What it does not do: no DDS in the library core, no motor safety (the PD bridge owns that).

pub mod action;
pub mod dump;
pub mod engine;
mod model;
pub mod native;
pub mod node;
pub mod node_loop;
pub mod obs;
mod policy;
pub mod spec;

use std::path::{Path, PathBuf};

pub use policy::Policy;
use rpl_runtime::{
    config::{self, ConfigError},
    paths,
};

/// Errors of the policy runtime.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The model could not be loaded or does not fit the spec.
    #[error("model {0}")]
    Model(String),
    /// A configuration problem.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// An input has the wrong size.
    #[error("bad input: {0}")]
    BadInput(String),
    /// An input the model needs has not arrived.
    #[error("missing input `{0}`")]
    MissingInput(String),
    /// A non-finite value in an input or output.
    #[error("non-finite value in {0}")]
    NonFinite(String),
    /// The input dump could not be written.
    #[error("input dump {0}")]
    Dump(String),
}

rpl_runtime::node_file! {
    /// A policy config file: `runtime:` (node runtime), `policy:` (the spec) and `node:` (topics).
    #[derive(Debug, Clone)]
    pub struct PolicyFile {
        /// The policy.
        pub policy: spec::PolicySpec,
        /// Topics and input handling when run as a node.
        #[serde(default)]
        pub node: Option<node::NodeConfig>,
    }
}

/// Loads a policy config and its model; the model path resolves `{assets}` and is relative to
/// the config file.
pub fn load(path: &Path, overrides: &[String]) -> Result<(PolicyFile, Policy), PolicyError> {
    let file: PolicyFile = config::load(path, overrides)?;
    let policy = build(&file.policy, path.parent())?;
    Ok((file, policy))
}

/// Loads the model of `spec` and builds the policy.
pub fn build(spec: &spec::PolicySpec, base: Option<&Path>) -> Result<Policy, PolicyError> {
    let model: PathBuf = paths::expand(&spec.model, base);
    let shapes: Vec<(&str, &[usize])> = spec.inputs.iter().map(|i| (i.name(), i.shape())).collect();
    let engine = engine::Engine::load_on(spec.engine, &model, &shapes)?;
    Policy::new(spec.clone(), engine)
}
