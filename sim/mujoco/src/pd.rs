//! The motor law of the G1's joint drivers, as the sim applies it every physics step.

use rpl_msgs::unitree_hg::MotorCmd;

/// One motor's command in the sim's precision (f64). A [`MotorCmd`] widens into it exactly.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PdTarget {
    /// Whether the motor produces torque (`MotorCmd.mode != 0`).
    pub enabled: bool,
    /// Target position (rad).
    pub q: f64,
    /// Target velocity (rad/s).
    pub dq: f64,
    /// Feed-forward torque (N m).
    pub tau: f64,
    /// Position gain.
    pub kp: f64,
    /// Velocity gain.
    pub kd: f64,
}

impl From<&MotorCmd> for PdTarget {
    fn from(c: &MotorCmd) -> PdTarget {
        PdTarget {
            enabled: c.mode != 0,
            q: f64::from(c.q),
            dq: f64::from(c.dq),
            tau: f64::from(c.tau),
            kp: f64::from(c.kp),
            kd: f64::from(c.kd),
        }
    }
}

/// Torque of one motor: `tau_ff + kp (q* - q) + kd (dq* - dq)`, clipped to `[lo, hi]`; zero when
/// the motor is disabled. Inputs are finite (the command gate rejects anything else), so the
/// result is finite.
pub fn motor_torque(t: &PdTarget, q: f64, dq: f64, (lo, hi): (f64, f64)) -> f64 {
    if !t.enabled {
        return 0.0;
    }
    let tau = t.kp * (t.q - q) + t.kd * (t.dq - dq) + t.tau;
    tau.clamp(lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(mode: u8, q: f32, dq: f32, tau: f32, kp: f32, kd: f32) -> PdTarget {
        PdTarget::from(&MotorCmd { mode, q, dq, tau, kp, kd, reserve: 0 })
    }

    #[test]
    fn pd_law_with_feed_forward() {
        let t = motor_torque(&cmd(1, 0.5, 0.1, 2.0, 100.0, 2.0), 0.4, -0.4, (-88.0, 88.0));
        assert!((t - (2.0 + 100.0 * 0.1 + 2.0 * 0.5)).abs() < 1e-5);
    }

    #[test]
    fn disabled_motor_gives_no_torque() {
        assert_eq!(motor_torque(&cmd(0, 1.0, 0.0, 5.0, 100.0, 2.0), 0.0, 0.0, (-88.0, 88.0)), 0.0);
    }

    #[test]
    fn torque_is_clipped_to_the_motor_limit() {
        assert_eq!(motor_torque(&cmd(1, 3.0, 0.0, 0.0, 100.0, 0.0), 0.0, 0.0, (-50.0, 50.0)), 50.0);
        assert_eq!(
            motor_torque(&cmd(1, -3.0, 0.0, 0.0, 100.0, 0.0), 0.0, 0.0, (-25.0, 25.0)),
            -25.0
        );
        let huge = cmd(1, f32::MAX, 0.0, f32::MAX, f32::MAX, f32::MAX);
        let t = motor_torque(&huge, -1e3, 1e3, (-5.0, 5.0));
        assert!(t.is_finite() && (-5.0..=5.0).contains(&t));
    }

    #[test]
    fn matches_the_reference_deploy_formula_bit_for_bit() {
        // FALCON's deploy: tau = kp (target - q) - kd dq, with dq* = tau_ff = 0, in f64.
        let (kp, kd, target, q, dq) = (200.0, 0.2, 0.3, 0.25, 0.7);
        let t = PdTarget { enabled: true, q: target, dq: 0.0, tau: 0.0, kp, kd };
        let r = kp * (target - q) - kd * dq;
        assert_eq!(motor_torque(&t, q, dq, (-139.0, 139.0)), r);
    }
}
