//! `rosgraph_msgs`: [`Clock`], the sim time published on `/clock`.

use serde::{Deserialize, Serialize};

use crate::{builtin_interfaces::Time, ros_message};

/// The current simulation time.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Clock {
    /// Sim time now.
    pub clock: Time,
}
ros_message!(Clock, "defs", "rosgraph_msgs", "Clock", [Time]);
