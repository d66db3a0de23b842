//! Conversions between the robot's messages and the project's: what the PD bridge publishes for
//! the policies from each LowState.

use crate::{
    rpl_msgs::{NUM_JOINTS, RobotState, WirelessRemote},
    std_msgs::Header,
    unitree_hg::LowState,
};

/// The gravity direction (0, 0, -1) expressed in the frame of the unit quaternion `q` (w, x, y,
/// z): R(q)^T (0, 0, -1), the policies' `projected_gravity`.
pub fn projected_gravity(q: [f32; 4]) -> [f32; 3] {
    let [w, x, y, z] = q.map(f64::from);
    [
        (2.0 * (w * y - x * z)) as f32,
        (-2.0 * (w * x + y * z)) as f32,
        (-(1.0 - 2.0 * (x * x + y * y))) as f32,
    ]
}

/// The policies' view of a LowState: motors 0..28, pelvis IMU, projected gravity, the decoded
/// wireless remote, stamped with `header`.
pub fn robot_state(ls: &LowState, header: Header) -> RobotState {
    let mut s = RobotState {
        header,
        tick: ls.tick,
        mode_machine: ls.mode_machine,
        quaternion: ls.imu_state.quaternion,
        gyroscope: ls.imu_state.gyroscope,
        accelerometer: ls.imu_state.accelerometer,
        rpy: ls.imu_state.rpy,
        projected_gravity: projected_gravity(ls.imu_state.quaternion),
        remote: WirelessRemote::from_raw(&ls.wireless_remote),
        ..RobotState::default()
    };
    for (i, m) in ls.motor_state.iter().take(NUM_JOINTS).enumerate() {
        s.q[i] = m.q;
        s.dq[i] = m.dq;
        s.tau_est[i] = m.tau_est;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_points_down_when_level_and_sideways_when_rolled() {
        assert_eq!(projected_gravity([1.0, 0.0, 0.0, 0.0]), [0.0, 0.0, -1.0]);
        // Rolled +90 deg about x: the body z axis points along world -y, gravity is body -y.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let g = projected_gravity([h, h, 0.0, 0.0]);
        assert!(g[0].abs() < 1e-6 && (g[1] + 1.0).abs() < 1e-6 && g[2].abs() < 1e-6, "{g:?}");
        // Pitched +90 deg about y: (1, 0, 0).
        let g = projected_gravity([h, 0.0, h, 0.0]);
        assert!((g[0] - 1.0).abs() < 1e-6 && g[1].abs() < 1e-6 && g[2].abs() < 1e-6, "{g:?}");
    }

    #[test]
    fn matches_unitree_deploy_formula() {
        // unitree_rl_gym deploy: [2(-qz qx + qw qy), -2(qz qy + qw qx), 1 - 2(qw^2 + qz^2)].
        let q = [0.9f32, 0.1, -0.3, 0.2];
        let n = q.iter().map(|v| v * v).sum::<f32>().sqrt();
        let [w, x, y, z] = q.map(|v| v / n);
        let r = [2.0 * (-z * x + w * y), -2.0 * (z * y + w * x), 1.0 - 2.0 * (w * w + z * z)];
        let g = projected_gravity([w, x, y, z]);
        for k in 0..3 {
            assert!((g[k] - r[k]).abs() < 1e-6, "{g:?} vs {r:?}");
        }
    }

    #[test]
    fn robot_state_copies_the_motors_and_imu() {
        let mut ls = LowState { tick: 9, mode_machine: 5, ..LowState::default() };
        ls.motor_state[28].q = 1.5;
        ls.motor_state[29].q = 7.0; // beyond the 29 joints: ignored
        ls.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
        ls.imu_state.gyroscope = [0.1, 0.2, 0.3];
        ls.wireless_remote[2] = 1;
        let s = robot_state(&ls, Header::default());
        assert_eq!((s.tick, s.mode_machine, s.q[28]), (9, 5, 1.5));
        assert_eq!(s.gyroscope, [0.1, 0.2, 0.3]);
        assert_eq!(s.projected_gravity, [0.0, 0.0, -1.0]);
        assert!(s.remote.pressed(WirelessRemote::BUTTON_R1));
    }
}
