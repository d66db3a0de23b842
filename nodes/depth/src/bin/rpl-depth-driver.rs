//! `rpl-depth-driver`: per-camera depth frames from a source that speaks the ZED ROS 2 wrapper's
//! topics (a ZED with the wrapper, the sim, or `rpl-mcap play` of a recording) checked and relayed
//! to `/rpl/depth/<camera>` with their capture stamps; rate and latency per camera in the
//! heartbeat (`<camera>_frames`, `_rejected`, `_rate_mhz`, `_latency_p50_us`, `_latency_max_us`).
//! Config: `runtime:` and `driver:` (see `rpl_depth::driver::DriverConfig`).

use anyhow::bail;
use clap::Parser;
use rpl_depth::driver::{DriverConfig, DriverCore};
use rpl_msgs::sensor_msgs::Image;
use rpl_runtime::{
    CommonArgs, Qos, RplNode, RuntimeConfig, Wake,
    config::{KeyError, Validate},
};
use serde::Deserialize;

#[derive(Parser)]
#[command(
    name = "rpl-depth-driver",
    version,
    about = "ZED-wrapper depth topics -> /rpl/depth/<camera>"
)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    runtime: RuntimeConfig,
    driver: DriverConfig,
}

impl Validate for File {
    fn validate(&self) -> Result<(), KeyError> {
        self.runtime.validate().map_err(|e| e.under("runtime"))?;
        self.driver.validate().map_err(|e| e.under("driver"))
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.common.config.is_none() {
        bail!("--config FILE is required (e.g. config/depth/driver_front_rear.yaml)");
    }
    let file: File = args.common.load_config(None)?;
    let mut node = RplNode::start("/rpl", "depth_driver", &file.runtime, &args.common)?;
    let mut subs = Vec::new();
    let mut pubs = Vec::new();
    for c in &file.driver.cameras {
        subs.push(node.subscription::<Image>(&c.input, Qos::Sensor)?);
        pubs.push(node.publisher::<Image>(&c.output, Qos::Sensor)?);
    }
    let mut waiter = node.waiter()?;
    for s in subs.iter_mut() {
        waiter.register(s)?;
    }
    let names: Vec<String> = file.driver.cameras.iter().map(|c| c.name.clone()).collect();
    // Heartbeat counter names live as long as the node.
    let keys: Vec<[&'static str; 5]> = names
        .iter()
        .map(|n| {
            ["frames", "rejected", "rate_mhz", "latency_p50_us", "latency_max_us"]
                .map(|k| &*Box::leak(format!("{n}_{k}").into_boxed_str()))
        })
        .collect();
    let mut core = DriverCore::new(file.driver);
    tracing::info!(cameras = names.len(), "depth driver running");
    let counters = |core: &DriverCore| -> Vec<(&'static str, u64)> {
        let mut v = Vec::new();
        for (i, k) in keys.iter().enumerate() {
            let s = core.stats(i);
            let vals = [
                s.frames,
                s.rejected,
                (s.rate_hz * 1e3) as u64,
                (s.latency_p50 * 1e6) as u64,
                (s.latency_max * 1e6) as u64,
            ];
            v.extend(k.iter().copied().zip(vals));
        }
        v
    };
    loop {
        if node.wait(&mut waiter, None, &counters(&core))? == Wake::Shutdown {
            break;
        }
        let now = node.clock().now().as_secs_f64();
        for (i, sub) in subs.iter_mut().enumerate() {
            while let Some((img, _)) = sub.take() {
                if core.on_frame(i, &img, now)
                    && let Err(e) = pubs[i].publish(img)
                {
                    tracing::warn!(camera = %names[i], error = %e, "frame not relayed");
                }
            }
        }
    }
    node.final_heartbeat("stopped", &counters(&core));
    Ok(())
}
