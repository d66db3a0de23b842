//! The sim node's config file: the shared `runtime:` section and `sim:`.

use crate::{config::SimConfig, depth::DepthSimConfig};

rpl_runtime::node_file! {
    /// The whole YAML file of the sim node.
    #[derive(Debug, Clone)]
    pub struct SimNodeConfig {
        /// The world and how it runs.
        pub sim: SimConfig,
        /// Simulated depth cameras (published like the ZED ROS 2 wrapper).
        #[serde(default)]
        pub depth: Option<DepthSimConfig>,
    }
}
