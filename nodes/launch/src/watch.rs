//! [`MonitorLoop`]: the run monitor as a node loop over any [`Io`]: it feeds the pure
//! [`Monitor`] from the LowStates, the ground truth, the targets, the LowCmds and the locomotion
//! commands, and hands out the trajectory rows as CSV lines (the launcher's `trajectory.csv`).
//! `rpl-launch` drives it from its own wait (it also supervises processes); the in-process graph
//! steps it as a loop.
//!
//! [`SupervisorLoop`]: the launcher's judge of a run over any [`Io`]: it follows the bridge's
//! status and the scenario's task, says when the topics end the run (a course's final verdict
//! completes it, the bridge going to damping fails it), and winds a failed run down to a safe
//! state (asks the bridge for damping, waits for it to confirm). `rpl-launch` drives it beside
//! the processes it supervises; the in-process graph ends on it.
//!
//! What stays in `rpl-launch`'s main: the processes (start order, exits, stop order, signals),
//! the stall and wall-clock limits, node health by heartbeat, the robot's hold in damping until
//! Ctrl-C, and the summary.

use std::time::Duration;

use rpl_msgs::{
    builtin_interfaces::Time,
    nav_msgs::Odometry,
    rpl_msgs::{BridgeRequest, BridgeStatus, JointTargets, LocomotionCommand, TaskStatus},
    std_msgs::Header,
    unitree_hg::{LowCmd, LowState},
};
use rpl_runtime::{
    Io, LoopError, Next, NodeLoop, Publisher, Qos, RuntimeError, Subscription, Waiter,
};

use crate::{
    G1_JOINTS, LaunchError,
    monitor::{Command, Monitor, MonitorConfig, Observed, Pelvis, csv_header, csv_line},
    summary::{BridgeSeen, Transition},
};

/// The monitor's loop.
pub struct MonitorLoop {
    monitor: Monitor,
    lowstate: Subscription<LowState>,
    lowcmd: Subscription<LowCmd>,
    truth: Option<Subscription<Odometry>>,
    targets: Vec<Subscription<JointTargets>>,
    loco: Subscription<LocomotionCommand>,
    lines: Vec<String>,
    states: u64,
}

/// Why the monitor could not start.
#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    /// The monitor's config.
    #[error(transparent)]
    Config(#[from] LaunchError),
    /// A topic.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
}

fn secs(t: Option<Time>) -> Option<f64> {
    t.map(|t| t.as_secs_f64())
}

impl MonitorLoop {
    /// Watches the graph's topics on `io`; `sim` when the run has the sim's ground truth.
    pub fn new(cfg: MonitorConfig, sim: bool, io: &mut impl Io) -> Result<MonitorLoop, WatchError> {
        Ok(MonitorLoop {
            lowstate: io.subscription("rt/lowstate", Qos::Monitor)?,
            lowcmd: io.subscription("rt/lowcmd", Qos::Monitor)?,
            truth: if sim {
                Some(io.subscription("/rpl/sim/ground_truth", Qos::Monitor)?)
            } else {
                None
            },
            targets: cfg
                .targets
                .iter()
                .map(|t| io.subscription(t, Qos::Monitor))
                .collect::<Result<_, _>>()?,
            loco: io.subscription("/rpl/cmd/locomotion", Qos::Monitor)?,
            monitor: Monitor::new(cfg, sim)?,
            lines: Vec::new(),
            states: 0,
        })
    }

    /// Registers the subscriptions with `waiter` (for a driver with its own wait).
    pub fn register(&mut self, waiter: &mut Waiter) -> Result<(), RuntimeError> {
        waiter.register(&mut self.lowstate)?;
        waiter.register(&mut self.lowcmd)?;
        if let Some(t) = self.truth.as_mut() {
            waiter.register(t)?;
        }
        for t in &mut self.targets {
            waiter.register(t)?;
        }
        waiter.register(&mut self.loco)
    }

    /// The monitor.
    pub fn monitor(&self) -> &Monitor {
        &self.monitor
    }

    /// LowStates seen.
    pub fn states(&self) -> u64 {
        self.states
    }

    /// The CSV header of the trajectory.
    pub fn csv_header(&self) -> String {
        let cfg = self.monitor.config();
        csv_header(cfg.format, &G1_JOINTS[..cfg.joints])
    }

    /// The trajectory rows completed since the last call, as CSV lines (no newline).
    pub fn take_lines(&mut self) -> Vec<String> {
        std::mem::take(&mut self.lines)
    }

    /// What was seen so far.
    pub fn observed(&self) -> Observed {
        self.monitor.observed()
    }

    /// Feeds every waiting sample to the monitor and keeps the rows that completed.
    pub fn drain(&mut self) {
        while let Some((s, info)) = self.lowstate.take() {
            self.states += 1;
            let q: Vec<f32> = s.motor_state.iter().map(|m| m.q).collect();
            self.monitor.lowstate(s.tick, &q, secs(info.source_time));
        }
        if let Some(truth) = self.truth.as_mut() {
            while let Some((o, _)) = truth.take() {
                let p = &o.pose.pose;
                let (l, a) = (&o.twist.twist.linear, &o.twist.twist.angular);
                self.monitor.pelvis(
                    o.header.stamp.as_secs_f64(),
                    Pelvis {
                        position: [p.position.x, p.position.y, p.position.z],
                        orientation: [
                            p.orientation.w,
                            p.orientation.x,
                            p.orientation.y,
                            p.orientation.z,
                        ],
                        linear_velocity: [l.x, l.y, l.z],
                        angular_velocity: [a.x, a.y, a.z],
                    },
                );
            }
        }
        for (i, sub) in self.targets.iter_mut().enumerate() {
            while let Some((t, info)) = sub.take() {
                self.monitor.targets(i, t.state_tick, secs(info.source_time));
            }
        }
        while let Some((_, info)) = self.lowcmd.take() {
            self.monitor.lowcmd(secs(info.source_time));
        }
        while let Some((c, _)) = self.loco.take() {
            self.monitor.command(
                c.header.stamp.as_secs_f64(),
                Command {
                    walk: c.mode == LocomotionCommand::MODE_WALK,
                    vx: f64::from(c.vx),
                    vy: f64::from(c.vy),
                    yaw_rate: f64::from(c.yaw_rate),
                    base_height: f64::from(c.base_height),
                },
            );
        }
        let format = self.monitor.config().format;
        while let Some(row) = self.monitor.take_row() {
            self.lines.push(csv_line(format, &row));
        }
    }
}

impl<I: Io> NodeLoop<I> for MonitorLoop {
    fn step(&mut self, _io: &mut I) -> Result<Next, LoopError> {
        self.drain();
        Ok(Next::Input)
    }

    fn finish(&mut self, _io: &mut I) -> Result<(), LoopError> {
        self.drain();
        Ok(())
    }
}

/// How long a failed run waits for the bridge to confirm damping before it stops the nodes.
pub const DAMPING_CONFIRM: Duration = Duration::from_secs(3);

/// The bridge's state by name, as the summary gives it.
pub fn bridge_state_name(s: u8) -> &'static str {
    match s {
        BridgeStatus::STATE_ZERO_TORQUE => "ZERO_TORQUE",
        BridgeStatus::STATE_RAMP => "RAMP",
        BridgeStatus::STATE_HOLD => "HOLD",
        BridgeStatus::STATE_ACTIVE => "ACTIVE",
        BridgeStatus::STATE_DAMPING => "DAMPING",
        _ => "UNKNOWN",
    }
}

/// How the topics ended a run.
#[derive(Debug, Clone, PartialEq)]
pub enum RunEnd {
    /// The scenario's task has its final verdict (PASS or FAIL: the run itself completed).
    Completed(String),
    /// The run failed (the bridge went to damping by itself), with the reason.
    Failed(String),
}

/// The launcher's judge: bridge status, task verdict, the wind-down to damping.
pub struct SupervisorLoop {
    status: Subscription<BridgeStatus>,
    task: Subscription<TaskStatus>,
    request: Publisher<BridgeRequest>,
    bridge: Option<BridgeSeen>,
    bridge_state: Option<u8>,
    task_seen: Option<TaskStatus>,
    end: Option<RunEnd>,
    /// When damping was asked for (on `Io::mono`).
    damping_asked: Option<Duration>,
    safe_state: Option<String>,
}

impl SupervisorLoop {
    /// Follows `/rpl/bridge/status` and `/rpl/scenario/status`, and may write
    /// `/rpl/bridge/request`, on `io`.
    pub fn new(io: &mut impl Io) -> Result<SupervisorLoop, RuntimeError> {
        Ok(SupervisorLoop {
            status: io.subscription("/rpl/bridge/status", Qos::Latched)?,
            task: io.subscription("/rpl/scenario/status", Qos::Latched)?,
            request: io.publisher("/rpl/bridge/request", Qos::Command)?,
            bridge: None,
            bridge_state: None,
            task_seen: None,
            end: None,
            damping_asked: None,
            safe_state: None,
        })
    }

    /// Registers the subscriptions with `waiter` (for a driver with its own wait).
    pub fn register(&mut self, waiter: &mut Waiter) -> Result<(), RuntimeError> {
        waiter.register(&mut self.status)?;
        waiter.register(&mut self.task)
    }

    /// Takes the waiting statuses; a transition is stamped with `wall` (s since the launch) and
    /// `sim_time`.
    pub fn drain(&mut self, wall: f64, sim_time: f64) {
        while let Some((st, _)) = self.status.take() {
            let b = self.bridge.get_or_insert_with(BridgeSeen::default);
            if self.bridge_state != Some(st.state) {
                self.bridge_state = Some(st.state);
                b.transitions.push(Transition {
                    wall,
                    sim_time,
                    state: bridge_state_name(st.state).into(),
                    reason: st.reason.clone(),
                });
            }
            b.state = bridge_state_name(st.state).into();
            b.reason = st.reason;
        }
        while let Some((t, _)) = self.task.take() {
            self.task_seen = Some(t);
        }
    }

    /// The bridge as seen so far.
    pub fn bridge(&self) -> Option<&BridgeSeen> {
        self.bridge.as_ref()
    }

    /// The bridge's last state (`BridgeStatus::STATE_*`).
    pub fn bridge_state(&self) -> Option<u8> {
        self.bridge_state
    }

    /// The scenario's task as last reported.
    pub fn task(&self) -> Option<&TaskStatus> {
        self.task_seen.as_ref()
    }

    /// The task's final verdict as a line (`rpl_course PASS: ...`), once there is one: it ends
    /// the run as the sim's end would.
    pub fn task_end(&self) -> Option<String> {
        let t = self.task_seen.as_ref().filter(|t| t.state != TaskStatus::STATE_RUNNING)?;
        let v = if t.state == TaskStatus::STATE_PASS { "PASS" } else { "FAIL" };
        Some(format!("{} {v}: {}", t.task, t.reason))
    }

    /// Why the run fails, once the bridge went to damping by itself.
    pub fn bridge_failure(&self) -> Option<String> {
        (self.bridge_state == Some(BridgeStatus::STATE_DAMPING)).then(|| {
            let reason = self.bridge.as_ref().map_or("", |b| b.reason.as_str());
            format!("the bridge went to damping: {reason}")
        })
    }

    /// Asks the bridge for damping because of `why` (from now on `io.mono()`).
    pub fn request_damping(&mut self, io: &mut impl Io, why: &str) -> Result<(), RuntimeError> {
        self.damping_asked.get_or_insert(io.mono());
        self.request.publish(BridgeRequest {
            header: Header::new(io.clock().now(), ""),
            request: BridgeRequest::REQUEST_DAMP,
            reason: format!("rpl-launch: {why}"),
        })
    }

    /// The bridge says it is damping.
    pub fn damping_confirmed(&self) -> bool {
        self.bridge_state == Some(BridgeStatus::STATE_DAMPING)
    }

    /// The safe state a wind-down reached: the bridge damping, or that it did not confirm.
    pub fn damping_state(&self) -> String {
        if self.damping_confirmed() {
            format!("bridge damping ({})", self.bridge.as_ref().map_or("", |b| b.reason.as_str()))
        } else {
            format!("the bridge did not confirm damping within {} s", DAMPING_CONFIRM.as_secs())
        }
    }

    /// How the topics ended the run (in-process), if they did.
    pub fn end(&self) -> Option<&RunEnd> {
        self.end.as_ref()
    }

    /// The safe state the in-process wind-down reached, if the run failed.
    pub fn safe_state(&self) -> Option<&str> {
        self.safe_state.as_deref()
    }
}

impl<I: Io> NodeLoop<I> for SupervisorLoop {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        let now = io.mono();
        self.drain(now.as_secs_f64(), io.clock().now().as_secs_f64());
        if let Some(asked) = self.damping_asked {
            // Winding down: done once the bridge confirms, or when the wait runs out.
            if self.damping_confirmed() || now >= asked + DAMPING_CONFIRM {
                self.safe_state = Some(self.damping_state());
                return Ok(Next::Done);
            }
            return Ok(Next::At(asked + DAMPING_CONFIRM));
        }
        if let Some(line) = self.task_end() {
            tracing::info!(%line, "task verdict");
            self.end = Some(RunEnd::Completed(line));
            return Ok(Next::Done);
        }
        if let Some(why) = self.bridge_failure() {
            tracing::warn!(%why, "run failed");
            self.request_damping(io, &why)?;
            self.end = Some(RunEnd::Failed(why));
            return Ok(Next::At(now));
        }
        Ok(Next::Input)
    }
}
