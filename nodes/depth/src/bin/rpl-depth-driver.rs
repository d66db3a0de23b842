//! `rpl-depth-driver`: per-camera depth frames from a source that speaks the ZED ROS 2 wrapper's
//! topics (a ZED with the wrapper, the sim, or `rpl-mcap play` of a recording) checked and relayed
//! to `/rpl/depth/<camera>` with their capture stamps, and its camera_info (the wrapper's, beside
//! the depth topic, or from `info_input`) to `/rpl/depth/<camera>/camera_info`; rate and latency
//! per camera in the heartbeat (`<camera>_frames`, `_rejected`, `_rate_mhz`, `_latency_p50_us`, `_latency_max_us`,
//! `_infos`, `_infos_rejected`). A camera with `zed:` instead of `input:` is read through the ZED
//! SDK (a build with the `zed-sdk` feature; the calibration is the SDK's, scaled to the retrieved
//! size; the thread's drops and errors are `<camera>_sdk_dropped`, `_sdk_errors`).
//! Config: `runtime:` and `driver:` (see `rpl_depth::driver::DriverConfig`).

use anyhow::bail;
use clap::Parser;
use rpl_depth::driver::{DriverConfig, DriverCore};
use rpl_msgs::sensor_msgs::{CameraInfo, Image};
use rpl_runtime::{CommonArgs, Qos, RplNode, Wake};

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

rpl_runtime::node_file! {
    struct File {
        driver: DriverConfig,
    }
}

/// Where a camera's frames come from.
enum Source {
    Topic {
        images: rpl_runtime::Subscription<Image>,
        infos: rpl_runtime::Subscription<CameraInfo>,
    },
    #[cfg(feature = "zed-sdk")]
    Sdk(rpl_depth::zed_sdk::ZedSource),
}

impl Source {
    fn take(&mut self) -> Option<Image> {
        match self {
            Source::Topic { images, .. } => images.take().map(|(img, _)| img),
            #[cfg(feature = "zed-sdk")]
            Source::Sdk(z) => z.take(),
        }
    }

    fn take_info(&mut self) -> Option<CameraInfo> {
        match self {
            Source::Topic { infos, .. } => infos.take().map(|(info, _)| info),
            #[cfg(feature = "zed-sdk")]
            Source::Sdk(z) => z.take_info(),
        }
    }
}

#[cfg(feature = "zed-sdk")]
fn sdk_source(name: &str, z: &rpl_depth::zed::ZedSdkCamera) -> anyhow::Result<Source> {
    Ok(Source::Sdk(rpl_depth::zed_sdk::ZedSource::spawn(name, z.clone())?))
}

#[cfg(not(feature = "zed-sdk"))]
fn sdk_source(name: &str, _: &rpl_depth::zed::ZedSdkCamera) -> anyhow::Result<Source> {
    bail!(
        "driver.cameras `{name}`: `zed:` reads the camera through the ZED SDK, and this build \
         has no SDK backend: on a machine with the ZED SDK and its C API, build with \
         `cargo build --release -p rpl-depth --features zed-sdk`, or use `input:` with the \
         ZED ROS 2 wrapper's topic"
    )
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.common.config.is_none() {
        bail!("--config FILE is required (e.g. config/depth/driver_front_rear.yaml)");
    }
    let file: File = args.common.load_config(None)?;
    let mut node = RplNode::start("/rpl", "depth_driver", &file.runtime, &args.common)?;
    let mut sources = Vec::new();
    let mut pubs = Vec::new();
    let mut info_pubs = Vec::new();
    for c in &file.driver.cameras {
        sources.push(match (&c.input, &c.zed, c.info_topic()) {
            (Some(topic), _, Some(info)) => Source::Topic {
                images: node.subscription::<Image>(topic, Qos::Sensor)?,
                infos: node.subscription::<CameraInfo>(&info, Qos::Sensor)?,
            },
            (None, Some(z), _) => sdk_source(&c.name, z)?,
            _ => unreachable!("validated: input or zed"),
        });
        pubs.push(node.publisher::<Image>(&c.output, Qos::Sensor)?);
        info_pubs.push(node.publisher::<CameraInfo>(&c.info_output(), Qos::Sensor)?);
    }
    let mut waiter = node.waiter()?;
    for s in sources.iter_mut() {
        match s {
            Source::Topic { images, infos } => {
                waiter.register(images)?;
                waiter.register(infos)?;
            }
            #[cfg(feature = "zed-sdk")]
            Source::Sdk(z) => waiter.register_source(z.wake_source())?,
        }
    }
    let names: Vec<String> = file.driver.cameras.iter().map(|c| c.name.clone()).collect();
    // Heartbeat counter names live as long as the node.
    let keys: Vec<[&'static str; 7]> = names
        .iter()
        .map(|n| {
            [
                "frames",
                "rejected",
                "rate_mhz",
                "latency_p50_us",
                "latency_max_us",
                "infos",
                "infos_rejected",
            ]
            .map(|k| &*Box::leak(format!("{n}_{k}").into_boxed_str()))
        })
        .collect();
    #[cfg(feature = "zed-sdk")]
    let sources_stats: Vec<_> = sources
        .iter()
        .map(|s| match s {
            Source::Sdk(z) => Some(z.stats.clone()),
            Source::Topic { .. } => None,
        })
        .collect();
    #[cfg(feature = "zed-sdk")]
    let sdk_keys: Vec<[&'static str; 2]> = names
        .iter()
        .map(|n| {
            ["sdk_dropped", "sdk_errors"].map(|k| &*Box::leak(format!("{n}_{k}").into_boxed_str()))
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
                s.infos,
                s.infos_rejected,
            ];
            v.extend(k.iter().copied().zip(vals));
        }
        #[cfg(feature = "zed-sdk")]
        for (s, k) in sources_stats.iter().zip(&sdk_keys) {
            use std::sync::atomic::Ordering::Relaxed;
            if let Some(s) = s {
                v.extend([(k[0], s.dropped.load(Relaxed)), (k[1], s.errors.load(Relaxed))]);
            }
        }
        v
    };
    loop {
        if node.wait(&mut waiter, None, &counters(&core))? == Wake::Shutdown {
            break;
        }
        let now = node.clock().now().as_secs_f64();
        for (i, source) in sources.iter_mut().enumerate() {
            while let Some(img) = source.take() {
                if core.on_frame(i, &img, now)
                    && let Err(e) = pubs[i].publish(img)
                {
                    tracing::warn!(camera = %names[i], error = %e, "frame not relayed");
                }
            }
            while let Some(info) = source.take_info() {
                if core.on_info(i, &info)
                    && let Err(e) = info_pubs[i].publish(info)
                {
                    tracing::warn!(camera = %names[i], error = %e, "camera_info not relayed");
                }
            }
        }
    }
    node.final_heartbeat("stopped", &counters(&core));
    Ok(())
}
