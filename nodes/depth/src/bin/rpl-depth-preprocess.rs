//! `rpl-depth-preprocess`: camera depth images (sensor_msgs/Image 32FC1 in metres, as the ZED ROS 2
//! wrapper or the sim publishes them) and the locomotion command in, the stacked
//! rpl_msgs/DepthObservation for a perceptive policy out (`/rpl/perception` by default): invalid
//! pixels, clipping, downsampling (block mean/min, or RPL's OpenCV bicubic with
//! `preprocess.method: rpl`), normalization, the capture delay (`delay_frames`), DFSV scales, and
//! RSM masks in `collect` mode. Config: `runtime:` and `depth:` (see
//! `rpl_depth::node::DepthConfig`; `config/depth/rpl_front_back.yaml` is RPL's released
//! sim-to-sim).
//!
//! Offline, without DDS: `rpl-depth-preprocess --config FILE --offline IN.npz OUT.npz` runs the
//! file's `depth.preprocess` on every image of `IN.npz`'s `depth` (`float32 [n, in_height,
//! in_width]`, metres) and writes `OUT.npz` with `depth` (`float32 [n, out_height, out_width]`,
//! normalized as the node publishes it) and, with `method: rpl`, `resized` (the bicubic resize
//! alone, metres, unclipped). Per image: no delay, DFSV or RSM (see `rpl_depth::offline`).
//! `--set depth.preprocess.in_width=...` overrides work as for the node.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Parser;
use rpl_depth::node_loop::{DepthFile, DepthLoop};
use rpl_runtime::{CommonArgs, RplNode, run_dds};

#[derive(Parser)]
#[command(name = "rpl-depth-preprocess", version, about = "depth images -> policy observation")]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Offline, no DDS: preprocess IN.npz's `depth` (float32 [n, in_height, in_width], metres)
    /// with the config's `depth.preprocess` into OUT.npz's `depth` (float32 [n, out_height,
    /// out_width], as published) and, with `method: rpl`, `resized` (the bicubic resize alone,
    /// metres, unclipped). Per image: no delay, DFSV or RSM.
    #[arg(long, num_args = 2, value_names = ["IN.npz", "OUT.npz"])]
    offline: Option<Vec<PathBuf>>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.common.config.is_none() {
        bail!("--config FILE is required (e.g. config/depth/front_rear.yaml)");
    }
    let file: DepthFile = args.common.load_config(None)?;
    if let Some([input, output]) = args.offline.as_deref() {
        let n = rpl_depth::offline::run(&file.depth.preprocess, input, output)
            .context("offline preprocessing")?;
        println!("{n} images -> {}", output.display());
        return Ok(());
    }
    let mut node = RplNode::start("/rpl", "depth_preprocess", &file.runtime, &args.common)?;
    run_dds(&mut node, |io| Ok(DepthLoop::new(file.depth, io)?)).map_err(|e| anyhow::anyhow!(e))?;
    Ok(())
}
