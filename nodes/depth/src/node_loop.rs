//! [`DepthLoop`]: the depth preprocessing node's loop over any [`Io`] (its process over DDS, or a
//! graph on the in-memory bus), around the pure [`DepthCore`]: the locomotion command first (RSM
//! and DFSV follow it), then every camera's images, each complete observation published on
//! `depth.output_topic`.

use rpl_msgs::{
    rpl_msgs::{DepthObservation, LocomotionCommand},
    sensor_msgs::Image,
};
use rpl_runtime::{Io, LoopError, Next, NodeLoop, Publisher, Qos, RuntimeError, Subscription};

use crate::node::{DepthConfig, DepthCore};

rpl_runtime::node_file! {
    /// The depth preprocessing node's config file.
    #[derive(Debug, Clone)]
    pub struct DepthFile {
        /// The preprocessing.
        pub depth: DepthConfig,
    }
}

/// The depth preprocessing node's loop.
pub struct DepthLoop {
    core: DepthCore,
    cams: Vec<Subscription<Image>>,
    cmd: Subscription<LocomotionCommand>,
    out: Publisher<DepthObservation>,
}

impl DepthLoop {
    /// Opens the node's topics on `io`.
    pub fn new(cfg: DepthConfig, io: &mut impl Io) -> Result<DepthLoop, RuntimeError> {
        let cams = cfg
            .cameras
            .iter()
            .map(|c| io.subscription::<Image>(&c.topic, Qos::Sensor))
            .collect::<Result<Vec<_>, _>>()?;
        let cmd = io.subscription(&cfg.command_topic, Qos::Command)?;
        let out = io.publisher(&cfg.output_topic, Qos::Sensor)?;
        let core = DepthCore::new(cfg);
        tracing::info!(cameras = cams.len(), modes = ?core.modes(), "depth preprocessing running");
        Ok(DepthLoop { core, cams, cmd, out })
    }

    /// The core.
    pub fn core(&self) -> &DepthCore {
        &self.core
    }

    fn counters(&self) -> [(&'static str, u64); 6] {
        let c = self.core.counters();
        [
            ("frames", c.frames),
            ("observations", c.observations),
            ("rejected", c.rejected),
            ("overwritten", c.overwritten),
            ("restarts", c.restarts),
            ("failed", self.out.failed()),
        ]
    }
}

impl<I: Io> NodeLoop<I> for DepthLoop {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        io.heartbeat(0, "ok", &self.counters());
        let now = io.clock().now().as_secs_f64();
        while let Some((m, _)) = self.cmd.take() {
            self.core.on_command(&m, now);
        }
        for (i, sub) in self.cams.iter_mut().enumerate() {
            while let Some((img, _)) = sub.take() {
                if let Some(obs) = self.core.on_image(i, &img, now)
                    && let Err(e) = self.out.publish(obs.clone())
                {
                    tracing::warn!(error = %e, "observation not sent");
                }
            }
        }
        Ok(Next::Input)
    }

    fn finish(&mut self, io: &mut I) -> Result<(), LoopError> {
        io.final_heartbeat("stopped", &self.counters());
        Ok(())
    }
}
