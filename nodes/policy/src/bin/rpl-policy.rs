//! `rpl-policy`: runs one policy config as a node (locomotion, upper body, or both for a
//! whole-body model such as FALCON).
//!
//! Topics: subscribes the robot state (`node.state_topic`, Control QoS), the locomotion and
//! upper-body commands (Command QoS) and, for perceptive models, the depth observation (Sensor
//! QoS); publishes JointTargets on each `node.outputs` topic (Control QoS). It acts on the states
//! whose tick is `first_tick + k * decimation`, so it runs the same in real time and in sim
//! lockstep. Faults: a stale or non-finite state, a non-finite model output or a missing depth
//! observation produce no targets (the bridge's watchdog takes over); a silent locomotion
//! command decays to stance.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use rpl_msgs::rpl_msgs::{
    DepthObservation, JointTargets, LocomotionCommand, RobotState, UpperBodyCommand,
};
use rpl_policy::{
    PolicyFile,
    node::{NodeCounts, PolicyNode},
};
use rpl_runtime::{CommonArgs, Publisher, Qos, RplNode, Wake};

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
    let perceptive = file.policy.inputs.iter().any(|i| {
        matches!(
            i,
            rpl_policy::spec::InputSpec::Depth { .. } | rpl_policy::spec::InputSpec::Dfsv { .. }
        )
    });
    let mut depth = if perceptive {
        Some(node.subscription::<DepthObservation>(&node_cfg.perception_topic, Qos::Sensor)?)
    } else {
        None
    };
    let mut pubs: Vec<Publisher<JointTargets>> = node_cfg
        .outputs
        .iter()
        .map(|o| node.publisher(&o.topic, Qos::Control))
        .collect::<Result<_, _>>()?;
    let mut waiter = node.waiter()?;
    waiter.register(&mut state)?;
    waiter.register(&mut loco)?;
    waiter.register(&mut upper)?;
    if let Some(d) = depth.as_mut() {
        waiter.register(d)?;
    }
    let wait_commands = node_cfg.lockstep.wait_for_commands;
    let wait_timeout = Duration::from_secs_f64(node_cfg.lockstep.timeout);
    let mut command_waits_timed_out = 0u64;
    let mut core = PolicyNode::new(policy, node_cfg);
    tracing::info!(policy = %file.policy.name, perceptive, "policy node running");
    'main: loop {
        let failed = pubs.iter().map(Publisher::failed).sum();
        let counters = counters(&core.counts(), failed, command_waits_timed_out);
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
        if let Some(d) = depth.as_mut()
            && let Some((obs, _)) = d.take_latest()
        {
            core.on_depth(obs);
        }
        while let Some((s, _)) = state.take() {
            // Sim lockstep: act only once the commands for this state's time are here.
            if wait_commands && core.acts_on(s.tick) && !core.commands_cover(s.tick) {
                let deadline = Instant::now() + wait_timeout;
                while !core.commands_cover(s.tick) {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        command_waits_timed_out += 1;
                        tracing::warn!(tick = s.tick, "no command for this tick in time");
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
                }
            }
            let now = node.clock().now();
            match core.on_state(&s, now) {
                Ok(Some(msgs)) => {
                    for (p, m) in pubs.iter_mut().zip(msgs) {
                        if !m.joint_indices.is_empty()
                            && let Err(e) = p.publish(m.clone())
                        {
                            tracing::warn!(error = %e, "targets not sent");
                        }
                    }
                }
                Ok(None) => {}
                Err(e) => tracing::warn!(tick = s.tick, error = %e, "no targets for this state"),
            }
        }
    }
    let c = core.counts();
    let failed = pubs.iter().map(Publisher::failed).sum();
    node.final_heartbeat("stopped", &counters(&c, failed, command_waits_timed_out));
    tracing::info!(
        states = c.states,
        steps = c.steps,
        stale = c.stale_states,
        refused = c.refused,
        "policy node stopped"
    );
    Ok(())
}

/// The heartbeat counters.
fn counters(c: &NodeCounts, publish_failures: u64, waits: u64) -> [(&'static str, u64); 8] {
    [
        ("states", c.states),
        ("steps", c.steps),
        ("stale_states", c.stale_states),
        ("refused", c.refused),
        ("bad_commands", c.bad_commands),
        ("decayed_steps", c.decayed_steps),
        ("publish_failures", publish_failures),
        ("command_waits_timed_out", waits),
    ]
}
