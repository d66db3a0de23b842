//! [`PolicyLoop`]: the policy node's loop over any [`Io`] (its process over DDS, or a graph on
//! the in-memory bus), around the pure [`PolicyNode`].
//!
//! On each step the commands, the perception (newest only), the bridge status and a peer's
//! outputs are taken first; then each state. A state the policy acts on waits (in sim lockstep)
//! until the commands, the perception and the peer's output that cover its time are in, or until
//! `node.lockstep.timeout` passed (counted by what was missing); the step's outputs go out in
//! order: the raw action (a peer waits for it), the targets, a damping request if perception was
//! stale. `node.dump_inputs` is written at the end.

use std::time::Duration;

use rpl_msgs::rpl_msgs::{
    BridgeRequest, BridgeStatus, DepthObservation, HeightScan, JointTargets, LocomotionCommand,
    PolicyOutput, RobotState, UpperBodyCommand,
};
use rpl_runtime::{Io, LoopError, Next, NodeLoop, Publisher, Qos, RuntimeError, Subscription};

use crate::{
    Policy,
    node::{NodeConfig, NodeCounts, PolicyNode},
};

/// Lockstep waits that ran out, by what was missing.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Waits {
    /// The commands for the state's time.
    pub commands: u64,
    /// The perception for it.
    pub perception: u64,
    /// The peer policy's output for the previous step.
    pub peer: u64,
}

/// The policy node's loop.
pub struct PolicyLoop {
    core: PolicyNode,
    state: Subscription<RobotState>,
    loco: Subscription<LocomotionCommand>,
    upper: Subscription<UpperBodyCommand>,
    depth: Option<Subscription<DepthObservation>>,
    scan: Option<Subscription<HeightScan>>,
    status: Option<Subscription<BridgeStatus>>,
    request: Option<Publisher<BridgeRequest>>,
    targets: Vec<Publisher<JointTargets>>,
    peer: Option<Subscription<PolicyOutput>>,
    action: Option<Publisher<PolicyOutput>>,
    wait_commands: bool,
    wait_timeout: Duration,
    waits: Waits,
    /// A state waiting for what covers it, and until when.
    pending: Option<(RobotState, Duration)>,
}

impl PolicyLoop {
    /// Opens the node's topics on `io` for `policy`.
    pub fn new(policy: Policy, cfg: NodeConfig, io: &mut impl Io) -> Result<Self, RuntimeError> {
        let state = io.subscription(&cfg.state_topic, Qos::Control)?;
        let loco = io.subscription(&cfg.locomotion_topic, Qos::Command)?;
        let upper = io.subscription(&cfg.upper_body_topic, Qos::Command)?;
        let core = PolicyNode::new(policy, cfg.clone());
        let perceptive = core.reads_depth();
        let privileged = core.reads_height_scan();
        let depth = if perceptive {
            Some(io.subscription(&cfg.perception_topic, Qos::Sensor)?)
        } else {
            None
        };
        let scan = if privileged {
            Some(io.subscription(&cfg.height_scan_topic, Qos::Control)?)
        } else {
            None
        };
        let (status, request) = if perceptive || privileged {
            (
                Some(io.subscription(&cfg.bridge_status_topic, Qos::Latched)?),
                Some(io.publisher(&cfg.bridge_request_topic, Qos::Command)?),
            )
        } else {
            (None, None)
        };
        let targets = cfg
            .outputs
            .iter()
            .map(|o| io.publisher(&o.topic, Qos::Control))
            .collect::<Result<_, _>>()?;
        let peer = match &cfg.peer_action_topic {
            Some(t) => Some(io.subscription(t, Qos::Control)?),
            None => None,
        };
        let action = match &cfg.action_topic {
            Some(t) => Some(io.publisher(t, Qos::Control)?),
            None => None,
        };
        tracing::info!(policy = %core.policy().spec().name, perceptive, privileged, "policy node running");
        Ok(PolicyLoop {
            wait_commands: cfg.lockstep.wait_for_commands,
            wait_timeout: Duration::from_secs_f64(cfg.lockstep.timeout),
            core,
            state,
            loco,
            upper,
            depth,
            scan,
            status,
            request,
            targets,
            peer,
            action,
            waits: Waits::default(),
            pending: None,
        })
    }

    /// The node's core.
    pub fn core(&self) -> &PolicyNode {
        &self.core
    }

    /// Lockstep waits that ran out.
    pub fn waits(&self) -> Waits {
        self.waits
    }

    /// The heartbeat counters.
    pub fn counters(&self) -> [(&'static str, u64); 14] {
        let c: NodeCounts = self.core.counts();
        let w = &self.waits;
        [
            ("states", c.states),
            ("steps", c.steps),
            ("stale_states", c.stale_states),
            ("refused", c.refused),
            ("bad_commands", c.bad_commands),
            ("decayed_steps", c.decayed_steps),
            ("publish_failures", self.targets.iter().map(Publisher::failed).sum()),
            ("command_waits_timed_out", w.commands),
            ("perception_waits_timed_out", w.perception),
            ("stale_perception", c.stale_perception),
            ("damping_requests", c.damping_requests),
            ("perception_messages", c.perception_messages),
            ("peer_waits_timed_out", w.peer),
            ("bad_peer_actions", c.bad_peer_actions),
        ]
    }

    fn take_inputs(&mut self, io: &impl Io) {
        let now = io.clock().now();
        while let Some((cmd, _)) = self.loco.take() {
            if let Err(e) = self.core.on_locomotion(&cmd, now) {
                tracing::warn!(error = %e, "locomotion command refused");
            }
        }
        while let Some((cmd, _)) = self.upper.take() {
            if let Err(e) = self.core.on_upper_body(&cmd) {
                tracing::warn!(error = %e, "upper-body command refused");
            }
        }
        if let Some((obs, _)) = self.depth.as_mut().and_then(Subscription::take_latest) {
            self.core.on_depth(obs);
        }
        if let Some((s, _)) = self.scan.as_mut().and_then(Subscription::take_latest) {
            self.core.on_height_scan(s);
        }
        if let Some((st, _)) = self.status.as_mut().and_then(Subscription::take_latest) {
            self.core.on_bridge_status(&st);
        }
        if let Some(p) = self.peer.as_mut() {
            while let Some((o, _)) = p.take() {
                if let Err(e) = self.core.on_peer_action(o) {
                    tracing::warn!(error = %e, "peer action refused");
                }
            }
        }
    }

    /// Whether what a state at `tick` waits for is in.
    fn covered(&self, tick: u32) -> bool {
        (!self.wait_commands || self.core.commands_cover(tick))
            && self.core.perception_covers(tick)
            && self.core.peer_covers(tick)
    }

    /// Counts (and logs) a wait for `tick` that ran out, by what was missing.
    fn timed_out(&mut self, tick: u32) {
        if self.wait_commands && !self.core.commands_cover(tick) {
            self.waits.commands += 1;
            tracing::warn!(tick, "no command for this tick in time");
        } else if !self.core.peer_covers(tick) {
            self.waits.peer += 1;
            tracing::warn!(tick, "no peer action for this tick in time");
        } else {
            self.waits.perception += 1;
            tracing::warn!(tick, "no perception for this tick in time");
        }
    }

    fn act(&mut self, s: &RobotState, io: &impl Io) {
        let steps = self.core.counts().steps;
        let result =
            self.core.on_state(s, io.clock().now()).map(|m| m.map(<[JointTargets]>::to_vec));
        // The raw action first: a peer policy waits for it before the bridge moves on.
        if self.core.counts().steps > steps
            && let Some(p) = self.action.as_mut()
            && let Err(e) = p.publish(self.core.policy_output().clone())
        {
            tracing::warn!(error = %e, "policy output not sent");
        }
        match result {
            Ok(Some(msgs)) => {
                for (p, m) in self.targets.iter_mut().zip(msgs) {
                    if !m.joint_indices.is_empty()
                        && let Err(e) = p.publish(m)
                    {
                        tracing::warn!(error = %e, "targets not sent");
                    }
                }
            }
            Ok(None) => {}
            Err(e) => tracing::warn!(tick = s.tick, error = %e, "no targets for this state"),
        }
        if let (Some(r), Some(p)) = (self.core.take_bridge_request(), self.request.as_mut()) {
            tracing::error!(reason = %r.reason, "asking the bridge for damping");
            if let Err(e) = p.publish(r) {
                tracing::warn!(error = %e, "damping request not sent");
            }
        }
    }
}

impl<I: Io> NodeLoop<I> for PolicyLoop {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        io.heartbeat(0, "ok", &self.counters());
        self.take_inputs(io);
        loop {
            if let Some((s, deadline)) = self.pending.take() {
                // Sim lockstep: act only once the commands (and the perception) for this state's
                // time are here.
                if self.core.acts_on(s.tick) && !self.covered(s.tick) {
                    if io.mono() < deadline {
                        self.pending = Some((s, deadline));
                        return Ok(Next::At(deadline));
                    }
                    self.timed_out(s.tick);
                }
                self.act(&s, io);
            }
            let Some((s, _)) = self.state.take() else { break };
            // A new episode first, so its state waits for its own commands and perception.
            self.core.observe_tick(s.tick);
            self.pending = Some((s, io.mono() + self.wait_timeout));
        }
        Ok(Next::Input)
    }

    fn finish(&mut self, io: &mut I) -> Result<(), LoopError> {
        if let (Some(d), Some(cfg)) = (self.core.dump(), self.core.config().dump_inputs.as_ref()) {
            match d.write(std::path::Path::new(&cfg.path)) {
                Ok(()) => {
                    tracing::info!(path = %cfg.path, steps = d.len(), dropped = d.dropped(), "inputs dumped")
                }
                Err(e) => tracing::error!(error = %e, "inputs not dumped"),
            }
        }
        io.final_heartbeat("stopped", &self.counters());
        let c = self.core.counts();
        tracing::info!(
            states = c.states,
            steps = c.steps,
            stale = c.stale_states,
            refused = c.refused,
            "policy node stopped"
        );
        Ok(())
    }
}
