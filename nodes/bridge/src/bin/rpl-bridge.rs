//! `rpl-bridge`: the PD bridge node.
//!
//! Topics: `rt/lowstate` in (Control QoS; bad CRC or non-finite frames dropped and counted),
//! `/rpl/state` out (RobotState, Control), the target topics in (JointTargets, Control),
//! `rt/lowcmd` out (one per accepted LowState, Control), `/rpl/bridge/status` out (Latched, on
//! every transition and every `status_period`), `/rpl/bridge/request` in (Command). If LowState
//! stops, the watchdog puts the bridge in damping and keeps sending damping commands.

use anyhow::bail;
use clap::Parser;
use rpl_bridge::{BridgeFile, config::Limits, node::BridgeLoop};
use rpl_runtime::{CommonArgs, RplNode, paths, run_dds};

#[derive(Parser)]
#[command(name = "rpl-bridge", version, about = "the PD bridge to the G1 low-level API")]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let Some(path) = args.common.config.clone() else {
        bail!("--config FILE is required (e.g. config/bridge/g1_29dof.yaml)");
    };
    let file: BridgeFile = args.common.load_config(None)?;
    let urdf = paths::expand(&file.bridge.urdf, path.parent());
    let limits = Limits::from_urdf(&file.bridge, &urdf)?;
    let mut node = RplNode::start("/rpl", "bridge", &file.runtime, &args.common)?;
    run_dds(&mut node, |io| Ok(BridgeLoop::new(file.bridge.clone(), limits, io)?))
        .map_err(|e| anyhow::anyhow!(e))?;
    Ok(())
}
