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
use rpl_depth::node::{DepthConfig, DepthCore};
use rpl_msgs::{
    rpl_msgs::{DepthObservation, LocomotionCommand},
    sensor_msgs::Image,
};
use rpl_runtime::{CommonArgs, Qos, RplNode, Wake};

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

rpl_runtime::node_file! {
    struct File {
        depth: DepthConfig,
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.common.config.is_none() {
        bail!("--config FILE is required (e.g. config/depth/front_rear.yaml)");
    }
    let file: File = args.common.load_config(None)?;
    if let Some([input, output]) = args.offline.as_deref() {
        let n = rpl_depth::offline::run(&file.depth.preprocess, input, output)
            .context("offline preprocessing")?;
        println!("{n} images -> {}", output.display());
        return Ok(());
    }
    let mut node = RplNode::start("/rpl", "depth_preprocess", &file.runtime, &args.common)?;
    let mut cams = file
        .depth
        .cameras
        .iter()
        .map(|c| node.subscription::<Image>(&c.topic, Qos::Sensor))
        .collect::<Result<Vec<_>, _>>()?;
    let mut cmd =
        node.subscription::<LocomotionCommand>(&file.depth.command_topic, Qos::Command)?;
    let mut out = node.publisher::<DepthObservation>(&file.depth.output_topic, Qos::Sensor)?;
    let mut waiter = node.waiter()?;
    for c in cams.iter_mut() {
        waiter.register(c)?;
    }
    waiter.register(&mut cmd)?;
    let mut core = DepthCore::new(file.depth);
    tracing::info!(cameras = cams.len(), modes = ?core.modes(), "depth preprocessing running");
    loop {
        let c = core.counters();
        let counters = [
            ("frames", c.frames),
            ("observations", c.observations),
            ("rejected", c.rejected),
            ("overwritten", c.overwritten),
            ("restarts", c.restarts),
            ("failed", out.failed()),
        ];
        if node.wait(&mut waiter, None, &counters)? == Wake::Shutdown {
            break;
        }
        let now = node.clock().now().as_secs_f64();
        while let Some((m, _)) = cmd.take() {
            core.on_command(&m, now);
        }
        for (i, sub) in cams.iter_mut().enumerate() {
            while let Some((img, _)) = sub.take() {
                if let Some(obs) = core.on_image(i, &img, now)
                    && let Err(e) = out.publish(obs.clone())
                {
                    tracing::warn!(error = %e, "observation not sent");
                }
            }
        }
    }
    let c = core.counters();
    node.final_heartbeat(
        "stopped",
        &[("frames", c.frames), ("observations", c.observations), ("rejected", c.rejected)],
    );
    Ok(())
}
