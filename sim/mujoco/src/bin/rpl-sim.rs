//! `rpl-sim`: the MuJoCo G1 on the robot's own topics. See the crate docs and README.

use std::time::Instant;

use anyhow::{Context, bail};
use clap::Parser;
use rpl_runtime::{CommonArgs, RplNode, paths, run_dds};
use rpl_sim::{
    Sim,
    node::{SimLoop, SimNodeConfig},
};

#[derive(Parser)]
#[command(name = "rpl-sim", version, about = "MuJoCo G1 speaking rt/lowcmd and rt/lowstate")]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.common.config.is_none() {
        bail!("--config FILE is required (e.g. config/sim/falcon_g1_29dof.yaml)");
    }
    let cfg: SimNodeConfig = args.common.load_config(None)?;
    let base = args.common.config.as_deref().and_then(std::path::Path::parent);
    let model = paths::expand(&cfg.sim.model, base);
    let sim = Sim::new(cfg.sim.clone(), &model).with_context(|| "building the sim world")?;
    let mut node = RplNode::start("/rpl", "sim", &cfg.runtime, &args.common)?;
    tracing::info!(model = %model.display(), "sim world built");
    let started = Instant::now();
    let lp = run_dds(&mut node, |io| SimLoop::new(sim, cfg.depth.as_ref(), io))
        .map_err(|e| anyhow::anyhow!(e))?;
    let wall = started.elapsed().as_secs_f64();
    let sim_time = lp.sim().world().time();
    tracing::info!(wall, sim_time, real_time_factor = sim_time / wall.max(1e-9), "sim run ended");
    Ok(())
}
