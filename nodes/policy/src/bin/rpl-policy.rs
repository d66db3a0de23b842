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

use anyhow::{Context, bail};
use clap::Parser;
use rpl_policy::{PolicyFile, node_loop::PolicyLoop};
use rpl_runtime::{CommonArgs, RplNode, run_dds};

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
    run_dds(&mut node, |io| Ok(PolicyLoop::new(policy, node_cfg, io)?))
        .map_err(|e| anyhow::anyhow!(e))?;
    Ok(())
}
