//! Shared by the teleop tests: the teleop core's test config.

use rpl_runtime::config::{self, Origin};
use rpl_teleop::{Teleop, TeleopConfig};

/// The teleop core's test config (accel 1 m/s^2 on vx, input timeout 0.2 s).
pub const TELEOP: &str = r#"
dead_zone: 0.1
vx_forward: 0.8
vx_backward: 0.4
vy_max: 0.3
yaw_rate_max: 1.0
accel: [1.0, 1.0, 2.0]
base_height: [0.75, 0.02, 0.65, 0.79]
input_timeout: 0.2
buttons: {enable: x, walk: y, height_up: up, height_down: down}
"#;

/// The parsed [`TELEOP`].
pub fn teleop_config() -> TeleopConfig {
    config::from_str(TELEOP, Origin("test".into()), &[]).expect("teleop config")
}

/// A core on [`TELEOP`].
#[allow(dead_code)]
pub fn teleop() -> Teleop {
    Teleop::new(teleop_config())
}
