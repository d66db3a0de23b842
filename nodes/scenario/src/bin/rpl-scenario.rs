//! `rpl-scenario`: publishes a scenario's commands on sim time (or, without `/clock`, on the wall
//! clock from its start). Each command is stamped with the time it applies from and published
//! `lead` seconds ahead; while sim time stands still, the window ahead is published again every
//! `republish` seconds (stamped commands are idempotent), so a late-joining policy still gets
//! it. Topics: `/rpl/cmd/locomotion` and `/rpl/cmd/upper_body` (Command QoS).
//!
//! A course scenario (`scenario.course`) is closed loop on the sim's ground truth
//! (`/rpl/sim/ground_truth`, Control QoS): at each ground truth whose time reaches the next
//! multiple of `period` it publishes the course's locomotion command stamped with that time
//! (never ahead: it depends on the state), and it publishes the course's state and verdict on
//! `/rpl/scenario/status` (rpl_msgs/TaskStatus, Latched) when it changes and every second of
//! sim time; its final heartbeat's message is the verdict.

use anyhow::bail;
use clap::Parser;
use rpl_runtime::{CommonArgs, RplNode, run_dds};
use rpl_scenario::{
    ScenarioFile,
    node::{ScenarioArgs, ScenarioLoop},
};

#[derive(Parser)]
#[command(name = "rpl-scenario", version, about = "publish a scripted scenario of commands")]
struct Args {
    #[command(flatten)]
    scenario: ScenarioArgs,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.common.config.is_none() {
        bail!("--config FILE is required (e.g. config/scenarios/falcon_walk_fwd.yaml)");
    }
    let file: ScenarioFile = args.common.load_config(None)?;
    let topics = args.scenario.topics();
    let mut node = RplNode::start("/rpl", "scenario", &file.runtime, &args.common)?;
    run_dds(&mut node, |io| ScenarioLoop::new(file.scenario, &topics, io))
        .map_err(|e| anyhow::anyhow!(e))?;
    Ok(())
}
