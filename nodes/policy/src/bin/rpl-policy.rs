//! `rpl-policy`: runs one policy config as a node (locomotion, upper body, or both for a
//! whole-body model such as FALCON).
//!
//! Topics: subscribes the robot state (`node.state_topic`, Control QoS), the locomotion and
//! upper-body commands (Command QoS), for perceptive models the depth observation
//! (`node.perception_topic`, Sensor QoS), for privileged teachers the sim's height scan
//! (`node.height_scan_topic`, Control QoS), and, when it reads either, the bridge's status
//! (Latched), and a peer policy's rpl_msgs/PolicyOutput (`node.peer_action_topic`, Control
//! QoS) when its last action is observed; publishes JointTargets on each `node.outputs` topic
//! (Control QoS), its own PolicyOutput on `node.action_topic` if set (Control QoS, before the
//! targets) and, on stale perception, damping requests on `node.bridge_request_topic` (Command
//! QoS). It acts on the
//! states whose tick is `first_tick + k * decimation`, so it runs the same in real time and in
//! sim lockstep. Faults: a stale or non-finite state, a non-finite model output or a missing
//! depth input produce no targets (the bridge's watchdog takes over); depth or a height scan
//! older than `node.perception_timeout.stop` withholds the targets and asks an active bridge
//! for damping; a silent locomotion command decays to stance. `node.dump_inputs` writes every
//! step's model inputs to an `.npz` when the node stops.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use rpl_msgs::rpl_msgs::{
    BridgeRequest, BridgeStatus, DepthObservation, HeightScan, JointTargets, LocomotionCommand,
    PolicyOutput, RobotState, UpperBodyCommand,
};
use rpl_policy::{
    PolicyFile,
    node::{NodeCounts, PolicyNode},
};
use rpl_runtime::{CommonArgs, Publisher, Qos, RplNode, Subscription, Wake};

#[derive(Parser)]
#[command(name = "rpl-policy", version, about = "run a policy config as a node")]
struct Args {
    /// Node name (default: the policy's name).
    #[arg(long)]
    name: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let Some(path) = args.common.config.clone() else {
        bail!("--config FILE is required (e.g. config/policies/falcon_g1_29dof.yaml)");
    };
    let file: PolicyFile = args.common.load_config(None)?;
    let node_cfg = file
        .node
        .clone()
        .context(format!("{}: needs a `node:` section to run as a node", path.display()))?;
    let policy = rpl_policy::build(&file.policy, path.parent())?;
    let name = args.name.clone().unwrap_or_else(|| file.policy.name.clone());
    let mut node = RplNode::start("/rpl", &name, &file.runtime, &args.common)?;
    let mut state = node.subscription::<RobotState>(&node_cfg.state_topic, Qos::Control)?;
    let mut loco =
        node.subscription::<LocomotionCommand>(&node_cfg.locomotion_topic, Qos::Command)?;
    let mut upper =
        node.subscription::<UpperBodyCommand>(&node_cfg.upper_body_topic, Qos::Command)?;
    let mut core = PolicyNode::new(policy, node_cfg.clone());
    let perceptive = core.reads_depth();
    let privileged = core.reads_height_scan();
    let mut depth = if perceptive {
        Some(node.subscription::<DepthObservation>(&node_cfg.perception_topic, Qos::Sensor)?)
    } else {
        None
    };
    let mut scan = if privileged {
        Some(node.subscription::<HeightScan>(&node_cfg.height_scan_topic, Qos::Control)?)
    } else {
        None
    };
    let (mut status, mut request) = if perceptive || privileged {
        (
            Some(node.subscription::<BridgeStatus>(&node_cfg.bridge_status_topic, Qos::Latched)?),
            Some(node.publisher::<BridgeRequest>(&node_cfg.bridge_request_topic, Qos::Command)?),
        )
    } else {
        (None, None)
    };
    let mut pubs: Vec<Publisher<JointTargets>> = node_cfg
        .outputs
        .iter()
        .map(|o| node.publisher(&o.topic, Qos::Control))
        .collect::<Result<_, _>>()?;
    let mut peer = match &node_cfg.peer_action_topic {
        Some(t) => Some(node.subscription::<PolicyOutput>(t, Qos::Control)?),
        None => None,
    };
    let mut action_pub = match &node_cfg.action_topic {
        Some(t) => Some(node.publisher::<PolicyOutput>(t, Qos::Control)?),
        None => None,
    };
    let mut waiter = node.waiter()?;
    waiter.register(&mut state)?;
    if let Some(p) = peer.as_mut() {
        waiter.register(p)?;
    }
    waiter.register(&mut loco)?;
    waiter.register(&mut upper)?;
    if let Some(d) = depth.as_mut() {
        waiter.register(d)?;
    }
    if let Some(h) = scan.as_mut() {
        waiter.register(h)?;
    }
    if let Some(s) = status.as_mut() {
        waiter.register(s)?;
    }
    let wait_commands = node_cfg.lockstep.wait_for_commands;
    let wait_timeout = Duration::from_secs_f64(node_cfg.lockstep.timeout);
    let mut waits = Waits::default();
    tracing::info!(policy = %file.policy.name, perceptive, privileged, "policy node running");
    'main: loop {
        let failed = pubs.iter().map(Publisher::failed).sum();
        let counters = counters(&core.counts(), failed, &waits);
        if node.wait(&mut waiter, None, &counters)? == Wake::Shutdown {
            break;
        }
        let now = node.clock().now();
        while let Some((cmd, _)) = loco.take() {
            if let Err(e) = core.on_locomotion(&cmd, now) {
                tracing::warn!(error = %e, "locomotion command refused");
            }
        }
        while let Some((cmd, _)) = upper.take() {
            if let Err(e) = core.on_upper_body(&cmd) {
                tracing::warn!(error = %e, "upper-body command refused");
            }
        }
        take_perception(&mut core, &mut depth, &mut scan, &mut status);
        take_peer(&mut core, &mut peer);
        while let Some((s, _)) = state.take() {
            // A new episode first, so its state waits for its own commands and perception.
            core.observe_tick(s.tick);
            // Sim lockstep: act only once the commands (and the perception) for this state's
            // time are here.
            let covered = |c: &PolicyNode| {
                (!wait_commands || c.commands_cover(s.tick))
                    && c.perception_covers(s.tick)
                    && c.peer_covers(s.tick)
            };
            if core.acts_on(s.tick) && !covered(&core) {
                let deadline = Instant::now() + wait_timeout;
                while !covered(&core) {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        if wait_commands && !core.commands_cover(s.tick) {
                            waits.commands += 1;
                            tracing::warn!(tick = s.tick, "no command for this tick in time");
                        } else if !core.peer_covers(s.tick) {
                            waits.peer += 1;
                            tracing::warn!(tick = s.tick, "no peer action for this tick in time");
                        } else {
                            waits.perception += 1;
                            tracing::warn!(tick = s.tick, "no perception for this tick in time");
                        }
                        break;
                    }
                    if node.wait(&mut waiter, Some(left), &[])? == Wake::Shutdown {
                        break 'main;
                    }
                    let now = node.clock().now();
                    while let Some((cmd, _)) = loco.take() {
                        let _ = core.on_locomotion(&cmd, now);
                    }
                    while let Some((cmd, _)) = upper.take() {
                        let _ = core.on_upper_body(&cmd);
                    }
                    take_perception(&mut core, &mut depth, &mut scan, &mut status);
                    take_peer(&mut core, &mut peer);
                }
            }
            let now = node.clock().now();
            let steps = core.counts().steps;
            let result = core.on_state(&s, now).map(|m| m.map(<[JointTargets]>::to_vec));
            // The raw action first: a peer policy waits for it before the bridge moves on.
            if core.counts().steps > steps
                && let Some(p) = action_pub.as_mut()
                && let Err(e) = p.publish(core.policy_output().clone())
            {
                tracing::warn!(error = %e, "policy output not sent");
            }
            match result {
                Ok(Some(msgs)) => {
                    for (p, m) in pubs.iter_mut().zip(msgs) {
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
            if let (Some(r), Some(p)) = (core.take_bridge_request(), request.as_mut()) {
                tracing::error!(reason = %r.reason, "asking the bridge for damping");
                if let Err(e) = p.publish(r) {
                    tracing::warn!(error = %e, "damping request not sent");
                }
            }
        }
    }
    let c = core.counts();
    let failed = pubs.iter().map(Publisher::failed).sum();
    if let (Some(d), Some(cfg)) = (core.dump(), node_cfg.dump_inputs.as_ref()) {
        match d.write(std::path::Path::new(&cfg.path)) {
            Ok(()) => {
                tracing::info!(path = %cfg.path, steps = d.len(), dropped = d.dropped(), "inputs dumped")
            }
            Err(e) => tracing::error!(error = %e, "inputs not dumped"),
        }
    }
    node.final_heartbeat("stopped", &counters(&c, failed, &waits));
    tracing::info!(
        states = c.states,
        steps = c.steps,
        stale = c.stale_states,
        refused = c.refused,
        "policy node stopped"
    );
    Ok(())
}

/// Lockstep waits that ran out.
#[derive(Default)]
struct Waits {
    commands: u64,
    perception: u64,
    peer: u64,
}

/// Hands the peer policy's outputs to the core.
fn take_peer(core: &mut PolicyNode, peer: &mut Option<Subscription<PolicyOutput>>) {
    if let Some(p) = peer.as_mut() {
        while let Some((o, _)) = p.take() {
            if let Err(e) = core.on_peer_action(o) {
                tracing::warn!(error = %e, "peer action refused");
            }
        }
    }
}

/// Hands the newest depth observation, height scan and bridge status to the core.
fn take_perception(
    core: &mut PolicyNode,
    depth: &mut Option<Subscription<DepthObservation>>,
    scan: &mut Option<Subscription<HeightScan>>,
    status: &mut Option<Subscription<BridgeStatus>>,
) {
    if let Some(d) = depth.as_mut()
        && let Some((obs, _)) = d.take_latest()
    {
        core.on_depth(obs);
    }
    if let Some(h) = scan.as_mut()
        && let Some((s, _)) = h.take_latest()
    {
        core.on_height_scan(s);
    }
    if let Some(s) = status.as_mut()
        && let Some((st, _)) = s.take_latest()
    {
        core.on_bridge_status(&st);
    }
}

/// The heartbeat counters.
fn counters(c: &NodeCounts, publish_failures: u64, w: &Waits) -> [(&'static str, u64); 14] {
    [
        ("states", c.states),
        ("steps", c.steps),
        ("stale_states", c.stale_states),
        ("refused", c.refused),
        ("bad_commands", c.bad_commands),
        ("decayed_steps", c.decayed_steps),
        ("publish_failures", publish_failures),
        ("command_waits_timed_out", w.commands),
        ("perception_waits_timed_out", w.perception),
        ("stale_perception", c.stale_perception),
        ("damping_requests", c.damping_requests),
        ("perception_messages", c.perception_messages),
        ("peer_waits_timed_out", w.peer),
        ("bad_peer_actions", c.bad_peer_actions),
    ]
}
