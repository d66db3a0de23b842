//! [`BridgeLoop`]: the bridge node's loop over any [`Io`] (its process over DDS, or a graph on
//! the in-memory bus).
//!
//! On each step: requests and targets are taken first; then each LowState is checked, its
//! RobotState published and one LowCmd sent for it. In sim lockstep (`lockstep.enabled`) the
//! LowCmd of a tick waits until the targets computed from that tick's state are in, or until
//! `lockstep.timeout` passed (counted; the command in force goes out). With no LowState, the
//! watchdog runs every `min(state_timeout / 2, status_period)` and, once the state is stale,
//! damping commands keep going out. Status goes out at start, on every transition and every
//! `status_period`.

use std::time::Duration;

use rpl_msgs::{
    rpl_msgs::{BridgeRequest, BridgeStatus, JointTargets, RobotState},
    std_msgs::Header,
    unitree_hg::{LowCmd, LowState},
};
use rpl_runtime::{Io, LoopError, Next, NodeLoop, Publisher, Qos, RuntimeError, Subscription};

use crate::{
    bridge::{Bridge, Counts, Mode},
    config::{BridgeConfig, Limits},
};

/// The bridge node's loop.
pub struct BridgeLoop {
    bridge: Bridge,
    lowstate: Subscription<LowState>,
    targets: Vec<Subscription<JointTargets>>,
    requests: Subscription<BridgeRequest>,
    state: Publisher<RobotState>,
    lowcmd: Publisher<LowCmd>,
    status: Publisher<BridgeStatus>,
    status_period: Duration,
    watchdog_tick: Duration,
    lockstep_timeout: Duration,
    next_status: Duration,
    last_transitions: usize,
    lockstep_timeouts: u64,
    /// A LowState's tick whose LowCmd waits for its targets, and until when.
    pending: Option<(u32, Duration)>,
}

impl BridgeLoop {
    /// Opens the bridge's topics on `io` and sends the first status (zero torque, before any
    /// input).
    pub fn new(cfg: BridgeConfig, limits: Limits, io: &mut impl Io) -> Result<Self, RuntimeError> {
        let t = &cfg.topics;
        let lowstate = io.subscription(&t.lowstate, Qos::Control)?;
        let targets = t
            .targets
            .iter()
            .map(|topic| io.subscription(topic, Qos::Control))
            .collect::<Result<_, _>>()?;
        let requests = io.subscription(&t.request, Qos::Command)?;
        let state = io.publisher(&t.state, Qos::Control)?;
        let lowcmd = io.publisher(&t.lowcmd, Qos::Control)?;
        let mut status = io.publisher(&t.status, Qos::Latched)?;
        let status_period = Duration::from_secs_f64(cfg.status_period);
        let watchdog_tick =
            Duration::from_secs_f64((cfg.watchdog.state_timeout / 2.0).min(cfg.status_period));
        let lockstep_timeout = Duration::from_secs_f64(cfg.lockstep.timeout);
        let now = io.clock().now_ns();
        tracing::info!(
            lockstep = cfg.lockstep.enabled,
            auto_start = cfg.auto_start,
            "bridge running"
        );
        let bridge = Bridge::new(cfg, limits, now);
        if let Err(e) = status.publish(bridge.status(now, io.clock().now())) {
            tracing::debug!(error = %e, "status not sent");
        }
        Ok(BridgeLoop {
            bridge,
            lowstate,
            targets,
            requests,
            state,
            lowcmd,
            status,
            status_period,
            watchdog_tick,
            lockstep_timeout,
            next_status: io.mono() + status_period,
            last_transitions: 0,
            lockstep_timeouts: 0,
            pending: None,
        })
    }

    /// The bridge's state machine.
    pub fn bridge(&self) -> &Bridge {
        &self.bridge
    }

    /// LowCmds sent.
    pub fn lowcmd_sent(&self) -> u64 {
        self.lowcmd.sent()
    }

    /// Lockstep waits that ran out.
    pub fn lockstep_timeouts(&self) -> u64 {
        self.lockstep_timeouts
    }

    /// The heartbeat counters.
    pub fn counters(&self) -> [(&'static str, u64); 8] {
        let c: Counts = self.bridge.counts();
        [
            ("lowstate_received", c.lowstate_received),
            ("lowstate_rejected_crc", c.lowstate_rejected_crc),
            ("lowstate_rejected_non_finite", c.lowstate_rejected_non_finite),
            ("targets_received", c.targets_received),
            ("targets_rejected", c.targets_rejected),
            ("lowcmd_sent", self.lowcmd.sent()),
            ("targets_limited", c.targets_limited),
            ("lockstep_timeouts", self.lockstep_timeouts),
        ]
    }

    fn drain_inputs(&mut self, now: i64) {
        while let Some((r, _)) = self.requests.take() {
            self.bridge.on_request(r.request, &r.reason, now);
        }
        for (k, sub) in self.targets.iter_mut().enumerate() {
            while let Some((t, _)) = sub.take() {
                if let Err(e) = self.bridge.on_targets(k, &t, now) {
                    tracing::warn!(topic = %sub.topic(), error = %e, "targets refused");
                }
            }
        }
    }

    fn send_command(&mut self, now: i64) {
        let cmd = *self.bridge.command(now);
        if let Err(e) = self.lowcmd.publish(cmd) {
            tracing::warn!(error = %e, "LowCmd not sent");
        }
    }

    fn publish_status(&mut self, io: &impl Io) {
        let transitions = self.bridge.transitions().len();
        if transitions != self.last_transitions || io.mono() >= self.next_status {
            self.last_transitions = transitions;
            self.next_status = io.mono() + self.status_period;
            let st = self.bridge.status(io.clock().now_ns(), io.clock().now());
            if let Err(e) = self.status.publish(st) {
                tracing::debug!(error = %e, "status not sent");
            }
        }
    }
}

impl<I: Io> NodeLoop<I> for BridgeLoop {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        io.heartbeat(0, "ok", &self.counters());
        let now = io.clock().now_ns();
        self.drain_inputs(now);
        let mut got_state = false;
        loop {
            if let Some((tick, deadline)) = self.pending {
                if !self.bridge.ready_for(tick) {
                    if io.mono() < deadline {
                        // Sim lockstep: this tick's LowCmd waits for the targets from its state.
                        self.publish_status(io);
                        return Ok(Next::At(deadline));
                    }
                    self.lockstep_timeouts += 1;
                    tracing::warn!(tick, "no targets for this tick in time");
                }
                self.pending = None;
                self.send_command(io.clock().now_ns());
            }
            let Some((ls, _)) = self.lowstate.take() else { break };
            if let Err(e) = self.bridge.on_lowstate(&ls, io.clock().now_ns()) {
                tracing::warn!(error = %e, "LowState dropped");
                continue;
            }
            got_state = true;
            if let Some(s) = self.bridge.robot_state(Header::new(io.clock().now(), "pelvis"))
                && let Err(e) = self.state.publish(s)
            {
                tracing::debug!(error = %e, "robot state not sent");
            }
            self.pending = Some((ls.tick, io.mono() + self.lockstep_timeout));
        }
        if !got_state {
            // No LowState: let the watchdog act, and keep damping commands going out.
            self.bridge.update(now);
            if self.bridge.mode() == Mode::Damping
                && self.bridge.faults() & BridgeStatus::FAULT_STATE_STALE != 0
            {
                self.send_command(now);
            }
        }
        self.publish_status(io);
        Ok(Next::At((io.mono() + self.watchdog_tick).min(self.next_status)))
    }

    fn finish(&mut self, io: &mut I) -> Result<(), LoopError> {
        io.final_heartbeat("stopped", &self.counters());
        let c = self.bridge.counts();
        tracing::info!(
            lowstate_received = c.lowstate_received,
            lowstate_rejected_crc = c.lowstate_rejected_crc,
            lowstate_rejected_non_finite = c.lowstate_rejected_non_finite,
            targets_received = c.targets_received,
            targets_rejected = c.targets_rejected,
            lowcmd_sent = self.lowcmd.sent(),
            targets_limited = c.targets_limited,
            lockstep_timeouts = self.lockstep_timeouts,
            final_state = ?self.bridge.mode(),
            "bridge stopped"
        );
        Ok(())
    }
}
