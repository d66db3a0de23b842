//! What the sim accepts from `rt/lowcmd`: frames whose CRC verifies and whose floats are all
//! finite. Anything else is rejected, counted and logged, and the last good command stays in
//! force. With a control delay, accepted commands take effect a fixed number of physics steps
//! after they arrive.

use std::collections::VecDeque;

use rpl_msgs::unitree_hg::{LowCmd, NUM_MOTORS, NonFiniteField};

/// Why a frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// The CRC does not match the fields.
    Crc {
        /// The CRC in the frame.
        got: u32,
        /// The CRC of its fields.
        expected: u32,
    },
    /// A float field is NaN or infinite.
    NonFinite(NonFiniteField),
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rejection::Crc { got, expected } => {
                write!(f, "CRC mismatch (frame {got:#010x}, fields {expected:#010x})")
            }
            Rejection::NonFinite(n) => write!(f, "{n}"),
        }
    }
}

/// Counters of the gate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GateCounts {
    /// Frames accepted.
    pub accepted: u64,
    /// Frames refused for their CRC.
    pub rejected_crc: u64,
    /// Frames refused for a non-finite float.
    pub rejected_non_finite: u64,
}

/// Validates incoming commands and holds the one in force.
#[derive(Debug, Clone)]
pub struct CommandGate {
    in_force: LowCmd,
    received_any: bool,
    delay_steps: usize,
    /// (physics step from which it applies, command), oldest first.
    pending: VecDeque<(u64, LowCmd)>,
    counts: GateCounts,
}

impl CommandGate {
    /// A gate with every motor disabled until the first good frame, applying commands
    /// `delay_steps` physics steps after they arrive.
    pub fn new(delay_steps: usize) -> CommandGate {
        CommandGate {
            in_force: LowCmd::default(),
            received_any: false,
            delay_steps,
            pending: VecDeque::with_capacity(delay_steps + 4),
            counts: GateCounts::default(),
        }
    }

    /// Checks `cmd`, which arrived before physics step `step` was taken. A good frame is queued
    /// to apply from step `step + delay_steps`; a bad one is refused and changes nothing.
    pub fn offer(&mut self, cmd: &LowCmd, step: u64) -> Result<(), Rejection> {
        let expected = cmd.compute_crc();
        if cmd.crc != expected {
            self.counts.rejected_crc += 1;
            return Err(Rejection::Crc { got: cmd.crc, expected });
        }
        if let Err(n) = cmd.check_finite(NUM_MOTORS) {
            self.counts.rejected_non_finite += 1;
            return Err(Rejection::NonFinite(n));
        }
        self.counts.accepted += 1;
        self.received_any = true;
        let due = step + self.delay_steps as u64;
        // A newer command for the same or an earlier step supersedes queued ones.
        while self.pending.back().is_some_and(|(d, _)| *d >= due) {
            self.pending.pop_back();
        }
        self.pending.push_back((due, *cmd));
        Ok(())
    }

    /// The command in force for physics step `step` (promotes queued commands that are due).
    pub fn command_for(&mut self, step: u64) -> &LowCmd {
        while self.pending.front().is_some_and(|(d, _)| *d <= step) {
            if let Some((_, c)) = self.pending.pop_front() {
                self.in_force = c;
            }
        }
        &self.in_force
    }

    /// Whether any good frame arrived.
    pub fn received_any(&self) -> bool {
        self.received_any
    }

    /// The counters.
    pub fn counts(&self) -> GateCounts {
        self.counts
    }

    /// Forgets commands (new episode): all motors disabled again; counters are kept.
    pub fn reset(&mut self, delay_steps: usize) {
        self.in_force = LowCmd::default();
        self.pending.clear();
        self.delay_steps = delay_steps;
        self.received_any = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good(q: f32) -> LowCmd {
        let mut c = LowCmd::default();
        c.motor_cmd[0].mode = 1;
        c.motor_cmd[0].q = q;
        c.stamp_crc();
        c
    }

    #[test]
    fn good_frames_take_effect_bad_ones_do_not() {
        let mut g = CommandGate::new(0);
        assert_eq!(g.command_for(0).motor_cmd[0].mode, 0, "disabled before any command");
        g.offer(&good(0.5), 1).expect("good");
        assert_eq!(g.command_for(1).motor_cmd[0].q, 0.5);

        let mut bad_crc = good(0.9);
        bad_crc.crc ^= 1;
        assert!(matches!(g.offer(&bad_crc, 2), Err(Rejection::Crc { .. })));
        let mut nan = good(0.9);
        nan.motor_cmd[3].kp = f32::NAN;
        nan.stamp_crc();
        let e = g.offer(&nan, 2).expect_err("nan");
        assert_eq!(e.to_string(), "motor_cmd.kp[3] is not finite");
        let mut inf = good(0.9);
        inf.motor_cmd[34].tau = f32::INFINITY;
        inf.stamp_crc();
        assert!(g.offer(&inf, 2).is_err(), "every motor slot is checked");

        assert_eq!(g.command_for(2).motor_cmd[0].q, 0.5, "the last good command stays");
        assert_eq!(g.counts(), GateCounts { accepted: 1, rejected_crc: 1, rejected_non_finite: 2 });
    }

    #[test]
    fn control_delay_applies_commands_later() {
        let mut g = CommandGate::new(3);
        g.offer(&good(0.1), 10).expect("good");
        assert_eq!(g.command_for(12).motor_cmd[0].mode, 0);
        assert_eq!(g.command_for(13).motor_cmd[0].q, 0.1);
        g.offer(&good(0.2), 14).expect("good");
        g.offer(&good(0.3), 15).expect("good");
        assert_eq!(g.command_for(16).motor_cmd[0].q, 0.1);
        assert_eq!(g.command_for(17).motor_cmd[0].q, 0.2);
        assert_eq!(g.command_for(18).motor_cmd[0].q, 0.3);
    }

    #[test]
    fn newer_command_for_the_same_step_wins() {
        let mut g = CommandGate::new(0);
        g.offer(&good(0.1), 5).expect("good");
        g.offer(&good(0.2), 5).expect("good");
        assert_eq!(g.command_for(5).motor_cmd[0].q, 0.2);
    }

    #[test]
    fn reset_disables_motors() {
        let mut g = CommandGate::new(0);
        g.offer(&good(0.1), 0).expect("good");
        g.reset(0);
        assert_eq!(g.command_for(1).motor_cmd[0].mode, 0);
        assert!(!g.received_any());
    }
}
