//! The sim node's config file: the shared `runtime:` section and `sim:`.

use rpl_runtime::{
    RuntimeConfig,
    config::{KeyError, Validate},
};
use serde::Deserialize;

use crate::config::SimConfig;

/// The whole YAML file of the sim node.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimNodeConfig {
    /// DDS, clock, heartbeat.
    #[serde(default)]
    pub runtime: RuntimeConfig,
    /// The world and how it runs.
    pub sim: SimConfig,
}

impl Validate for SimNodeConfig {
    fn validate(&self) -> Result<(), KeyError> {
        self.runtime.validate().map_err(|e| e.under("runtime"))?;
        self.sim.validate().map_err(|e| e.under("sim"))
    }
}
