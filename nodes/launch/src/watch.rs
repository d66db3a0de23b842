//! [`MonitorLoop`]: the run monitor as a node loop over any [`Io`]: it feeds the pure
//! [`Monitor`] from the LowStates, the ground truth, the targets, the LowCmds and the locomotion
//! commands, and hands out the trajectory rows as CSV lines (the launcher's `trajectory.csv`).
//! `rpl-launch` drives it from its own wait (it also supervises processes); the in-process graph
//! steps it as a loop.
//!
//! What it does not do (yet): the launcher's bridge, health and task watching stays in
//! `rpl-launch`'s main.

use rpl_msgs::{
    builtin_interfaces::Time,
    nav_msgs::Odometry,
    rpl_msgs::{JointTargets, LocomotionCommand},
    unitree_hg::{LowCmd, LowState},
};
use rpl_runtime::{Io, LoopError, Next, NodeLoop, Qos, RuntimeError, Subscription, Waiter};

use crate::{
    G1_JOINTS, LaunchError,
    monitor::{Command, Monitor, MonitorConfig, Observed, Pelvis, csv_header, csv_line},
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
