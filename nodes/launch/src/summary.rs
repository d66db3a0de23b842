//! The run summary: `summary.json` in the run folder and a short text for the terminal.

use std::{collections::BTreeMap, fmt::Write};

use serde::Serialize;

use crate::monitor::Observed;

/// How the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The sim reached the end (or, on the robot, the user stopped a healthy run).
    Completed,
    /// A node died, stalled or the bridge went to damping; see `failure`.
    Failed,
    /// Stopped by Ctrl-C / SIGTERM before the end.
    Interrupted,
}

/// One bridge state change seen.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Transition {
    /// Wall seconds since the launch.
    pub wall: f64,
    /// Sim time (s) when it was seen.
    pub sim_time: f64,
    /// New state.
    pub state: String,
    /// Why.
    pub reason: String,
}

/// The bridge as seen on its status topic.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct BridgeSeen {
    /// Last state.
    pub state: String,
    /// Why it got there.
    pub reason: String,
    /// State changes, in order.
    pub transitions: Vec<Transition>,
}

/// A node at the end of the run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NodeEnd {
    /// Short name.
    pub name: String,
    /// Executable.
    pub bin: String,
    /// Process id.
    pub pid: u32,
    /// What became of it ("ran to the end", "exited with status 1", ...).
    pub end: String,
    /// Its final heartbeat counters (as last seen).
    pub counters: BTreeMap<String, u64>,
    /// Log file, relative to the run folder.
    pub log: String,
}

/// Messages lost or refused anywhere on the path.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Dropped {
    /// Total of everything below.
    pub total: u64,
    /// LowState ticks the launcher's monitor never received.
    pub monitor_lowstate_gaps: u64,
    /// Control steps whose trajectory row could not be completed.
    pub rows_incomplete: u64,
    /// The nodes' own non-zero drop, reject, failure and timeout counters.
    pub by_node: BTreeMap<String, BTreeMap<String, u64>>,
}

/// Heartbeat counters that count a loss, a refusal or a missed deadline.
pub fn is_drop_counter(name: &str) -> bool {
    ["rejected", "undecodable", "stale", "refused", "bad_", "failures", "failed", "timeouts"]
        .iter()
        .chain(&["timed_out", "overruns", "dropped", "malformed", "errors"])
        .any(|k| name.contains(k))
}

/// The scenario's task (a course crossing) and its verdict.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskSeen {
    /// The task's name.
    pub task: String,
    /// `PASS` or `FAIL`.
    pub verdict: String,
    /// Why.
    pub reason: String,
    /// The phase it ended in.
    pub phase: String,
    /// How far it got (the pelvis x reached in the last leg, m).
    pub progress: f64,
    /// Legs (crossings) passed.
    pub legs_passed: u32,
    /// Sim seconds of the task.
    pub elapsed: f64,
}

impl TaskSeen {
    /// The last status seen; a task without a verdict failed (with the run's failure, if any,
    /// as the reason).
    pub fn from_status(t: &rpl_msgs::rpl_msgs::TaskStatus, run_failure: Option<&str>) -> TaskSeen {
        use rpl_msgs::rpl_msgs::TaskStatus;
        let (verdict, reason) = match t.state {
            TaskStatus::STATE_PASS => ("PASS", t.reason.clone()),
            TaskStatus::STATE_FAIL => ("FAIL", t.reason.clone()),
            _ => (
                "FAIL",
                match run_failure {
                    Some(f) => format!(
                        "the run failed before a verdict ({} at pelvis x {:.2} m, {:.2} s): {f}",
                        t.phase, t.progress, t.elapsed
                    ),
                    None => format!(
                        "no verdict by the end of the run ({} at pelvis x {:.2} m, {:.2} s)",
                        t.phase, t.progress, t.elapsed
                    ),
                },
            ),
        };
        TaskSeen {
            task: t.task.clone(),
            verdict: verdict.into(),
            reason,
            phase: t.phase.clone(),
            progress: t.progress,
            legs_passed: t.legs_passed,
            elapsed: t.elapsed,
        }
    }

    /// Whether it passed.
    pub fn passed(&self) -> bool {
        self.verdict == "PASS"
    }
}

/// The whole summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// How it ended.
    pub outcome: Outcome,
    /// Why it failed.
    pub failure: Option<String>,
    /// The last lines of the failing node's log.
    pub failure_log: Option<String>,
    /// The safe state the graph was in when it was stopped after a failure.
    pub safe_state: Option<String>,
    /// Launch profile.
    pub profile: String,
    /// Policy.
    pub policy: String,
    /// Scenario, if any.
    pub scenario: Option<String>,
    /// `sim` or `robot`.
    pub target: String,
    /// `lockstep`, `realtime` or `robot`.
    pub pace: String,
    /// DDS domain of the run.
    pub domain_id: u16,
    /// Wall time of the run (s).
    pub wall_time: f64,
    /// Sim seconds per wall second, from the first LowState to the end of the run.
    pub real_time_factor: f64,
    /// What the monitor saw: sim time, rows, fall, motion, tracking, timing.
    #[serde(flatten)]
    pub observed: Observed,
    /// Losses and refusals.
    pub dropped: Dropped,
    /// The bridge.
    pub bridge: Option<BridgeSeen>,
    /// The MCAP recording in the run folder, if any.
    pub recording: Option<String>,
    /// The nodes.
    pub nodes: Vec<NodeEnd>,
    /// Launcher notes (e.g. a node that had to be killed).
    pub notes: Vec<String>,
    /// The scenario's task verdict (course scenarios).
    pub task: Option<TaskSeen>,
}

impl Summary {
    /// The short human summary.
    pub fn text(&self) -> String {
        let o = &self.observed;
        let mut s = String::new();
        let outcome = match self.outcome {
            Outcome::Completed => "completed",
            Outcome::Failed => "FAILED",
            Outcome::Interrupted => "interrupted",
        };
        let _ = writeln!(
            s,
            "run {outcome}: {} ({}) on {}, scenario {}, {}",
            self.profile,
            self.policy,
            self.target,
            self.scenario.as_deref().unwrap_or("none"),
            self.pace
        );
        if let Some(t) = &self.task {
            let _ = writeln!(s, "  {}: {} ({})", t.task, t.verdict, t.reason);
        }
        if let Some(f) = &self.failure {
            let _ = writeln!(s, "  failure: {f}");
        }
        if let Some(st) = &self.safe_state {
            let _ = writeln!(s, "  safe state: {st}");
        }
        if self.target == "sim" {
            let _ = writeln!(
                s,
                "  {:.2} s sim in {:.1} s wall ({:.2}x real time), {} control steps, {} trajectory rows",
                o.sim_time, self.wall_time, self.real_time_factor, o.control_steps, o.rows
            );
        } else {
            let _ = writeln!(
                s,
                "  {:.1} s, {} policy steps, {} trajectory rows (joints only: no ground truth on the robot)",
                self.wall_time, o.control_steps, o.rows
            );
        }
        let m = &o.motion;
        let fall = match o.fell_t {
            Some(t) => format!("FELL at {t:.2} s"),
            None => "no fall".into(),
        };
        if self.target == "sim" {
            let _ = writeln!(
                s,
                "  moved {:.2} m forward, {:.2} m left (path {:.2} m), yaw {:+.2} rad; pelvis z mean {:.3} m, min {:.3} m; {fall}",
                m.fwd, m.lat, m.path, m.yaw_change, m.mean_z, m.min_z
            );
        }
        let t = &o.tracking;
        if t.walk_samples > 0 {
            let _ = writeln!(
                s,
                "  tracking (walking, settled): vx rmse {:.3} m/s (mean {:.3}), vy {:.3} m/s, yaw rate {:.3} rad/s",
                t.vx_rmse, t.vx_mean, t.vy_rmse, t.yaw_rate_rmse
            );
        }
        if t.stance_samples > 0 {
            let _ = writeln!(s, "  tracking (stance): base height rmse {:.3} m", t.height_rmse);
        }
        let tm = &o.timing;
        let _ = writeln!(
            s,
            "  control path: state->targets p50 {:.2} ms p99 {:.2} ms; state->LowCmd p50 {:.2} ms p99 {:.2} ms; policy period {:.2} ms (std {:.2}, jitter p99 {:.2})",
            tm.state_to_action_ms.p50,
            tm.state_to_action_ms.p99,
            tm.state_to_lowcmd_ms.p50,
            tm.state_to_lowcmd_ms.p99,
            tm.policy_period_mean_ms,
            tm.policy_period_std_ms,
            tm.policy_jitter_p99_ms
        );
        let d = &self.dropped;
        let mut parts = vec![
            format!("{} LowState gaps at the monitor", d.monitor_lowstate_gaps),
            format!("{} incomplete rows", d.rows_incomplete),
        ];
        for (node, cs) in &d.by_node {
            for (k, v) in cs {
                parts.push(format!("{node} {k} {v}"));
            }
        }
        let _ = writeln!(s, "  dropped/refused: {} ({})", d.total, parts.join(", "));
        if let Some(b) = &self.bridge {
            let _ = writeln!(s, "  bridge: {} ({})", b.state, b.reason);
        }
        if let Some(r) = &self.recording {
            let _ = writeln!(s, "  recording: {r}");
        }
        for n in &self.notes {
            let _ = writeln!(s, "  note: {n}");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drop_counters_are_recognised() {
        for c in [
            "lowcmd_rejected_crc",
            "stale_states",
            "publish_failures",
            "lockstep_timeouts",
            "write_errors",
        ] {
            assert!(is_drop_counter(c), "{c}");
        }
        for c in ["steps", "lowcmd_sent", "targets_received", "commands_sent"] {
            assert!(!is_drop_counter(c), "{c}");
        }
    }
}
