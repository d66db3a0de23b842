//! The sim node's config file: the shared `runtime:` section and `sim:`.

use rpl_runtime::{
    RuntimeConfig,
    config::{KeyError, Validate},
};
use serde::Deserialize;

use crate::{config::SimConfig, depth::DepthSimConfig};

/// The whole YAML file of the sim node.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimNodeConfig {
    /// DDS, clock, heartbeat.
    #[serde(default)]
    pub runtime: RuntimeConfig,
    /// The world and how it runs.
    pub sim: SimConfig,
    /// Simulated depth cameras (published like the ZED ROS 2 wrapper).
    #[serde(default)]
    pub depth: Option<DepthSimConfig>,
}

impl Validate for SimNodeConfig {
    fn validate(&self) -> Result<(), KeyError> {
        self.runtime.validate().map_err(|e| e.under("runtime"))?;
        self.sim.validate().map_err(|e| e.under("sim"))?;
        if let Some(d) = &self.depth {
            d.validate().map_err(|e| e.under("depth"))?;
        }
        Ok(())
    }
}
