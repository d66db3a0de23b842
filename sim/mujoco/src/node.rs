//! The sim node: its config file (the shared `runtime:` section, `sim:` and `depth:`) and its
//! loop, [`SimLoop`], over any [`Io`] (its process over DDS, or a graph on the in-memory bus).
//!
//! The loop waits for a controller (a LowCmd writer and a LowState reader) when the config asks
//! for one, lets the match settle, then runs: in lockstep, LowState for tick k out, the next
//! LowCmd in (bounded by `lockstep.timeout`, counted), applied to physics step k + 1; in real
//! time, one physics step per `timestep` of [`Io::mono`] time with the latest commands
//! (overruns counted). It is done when `duration` of sim time passed.

use std::time::Duration;

use rpl_msgs::{
    builtin_interfaces::Time,
    geometry_msgs::{
        Point, Pose, PoseWithCovariance, Quaternion, Twist, TwistWithCovariance, Vector3,
    },
    nav_msgs::Odometry,
    rosgraph_msgs::Clock,
    rpl_msgs::HeightScan,
    sensor_msgs::{CameraInfo, Image},
    std_msgs::Header,
    unitree_hg::{LowCmd, LowState},
};
use rpl_runtime::{Io, LoopError, Next, NodeLoop, Publisher, Qos, RuntimeError, Subscription};

use crate::{
    BaseState, Sim, SimError,
    config::{Mode, SimConfig},
    depth::{DepthSim, DepthSimConfig},
};

rpl_runtime::node_file! {
    /// The whole YAML file of the sim node.
    #[derive(Debug, Clone)]
    pub struct SimNodeConfig {
        /// The world and how it runs.
        pub sim: SimConfig,
        /// Simulated depth cameras (published like the ZED ROS 2 wrapper).
        #[serde(default)]
        pub depth: Option<DepthSimConfig>,
    }
}

/// The simulated cameras and their ZED-wrapper-like topics.
struct DepthIo {
    sim: DepthSim,
    images: Vec<Publisher<Image>>,
    infos: Vec<Publisher<CameraInfo>>,
    frames: Vec<String>,
}

/// What the loop counted.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct LoopStats {
    /// Lockstep ticks stepped without a LowCmd in time.
    pub timeouts: u64,
    /// Real-time steps more than one period late.
    pub overruns: u64,
    /// Publishes that failed.
    pub publish_failures: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Looking for a controller until this time.
    Discover(Duration),
    /// A controller was found; the first state goes out at this time.
    Settle(Duration),
    /// Stepping; the next step at this time (the lockstep timeout, or the real-time period).
    Run(Duration),
}

/// How often discovery is polled while waiting for a controller.
const DISCOVERY_POLL: Duration = Duration::from_millis(50);
/// How long the controller's side of the match is given before the first state.
const SETTLE: Duration = Duration::from_millis(300);

/// The sim node's loop.
pub struct SimLoop {
    sim: Sim,
    lowcmd: Subscription<LowCmd>,
    lowstate: Publisher<LowState>,
    clock: Publisher<Clock>,
    truth: Publisher<Odometry>,
    height_scan: Option<Publisher<HeightScan>>,
    depth: Option<DepthIo>,
    stats: LoopStats,
    phase: Phase,
    /// Real time: when stepping started and steps since.
    rt_start: Duration,
    rt_steps: u32,
}

/// The camera_info of a rendered camera. The renderer puts pixel `u`'s centre at `u + 0.5`;
/// camera_info (ROS, OpenCV) puts it at `u`: the principal point moves by half a pixel.
fn camera_info(stamp: Time, frame: &str, c: &rpl_raycast::CameraModel) -> CameraInfo {
    let k = [c.fx, c.fy, c.cx - 0.5, c.cy - 0.5];
    CameraInfo::pinhole(Header::new(stamp, frame), c.width as u32, c.height as u32, k)
}

/// Why the sim loop stopped.
#[derive(Debug, thiserror::Error)]
pub enum SimLoopError {
    /// No controller appeared.
    #[error("no controller after {timeout} s (no {lowcmd} writer / {lowstate} reader)")]
    NoController {
        /// The `lockstep.start_timeout`.
        timeout: f64,
        /// The LowCmd topic.
        lowcmd: String,
        /// The LowState topic.
        lowstate: String,
    },
    /// The sim failed (a render worker was lost).
    #[error(transparent)]
    Sim(#[from] SimError),
}

impl SimLoop {
    /// Opens the sim's topics on `io` (and builds its cameras from `depth`, if enabled).
    pub fn new(
        sim: Sim,
        depth: Option<&DepthSimConfig>,
        io: &mut impl Io,
    ) -> Result<SimLoop, LoopError> {
        let t = sim.config().topics.clone();
        let lowcmd = io.subscription::<LowCmd>(&t.lowcmd, Qos::Control)?;
        let depth = match depth.filter(|d| d.enabled) {
            Some(d) => {
                let cams = DepthSim::new(d, sim.world())?;
                let topic = |name: &str, what: &str| format!("/{name}/zed_node/depth/{what}");
                let images = d
                    .cameras
                    .iter()
                    .map(|c| io.publisher(&topic(&c.name, "depth_registered"), Qos::Sensor))
                    .collect::<Result<_, RuntimeError>>()?;
                let infos = d
                    .cameras
                    .iter()
                    .map(|c| io.publisher(&topic(&c.name, "camera_info"), Qos::Sensor))
                    .collect::<Result<_, RuntimeError>>()?;
                let frames = d
                    .cameras
                    .iter()
                    .map(|c| format!("{}_left_camera_optical_frame", c.name))
                    .collect();
                tracing::info!(cameras = d.cameras.len(), rate_hz = d.rate_hz, "depth cameras on");
                Some(DepthIo { sim: cams, images, infos, frames })
            }
            None => None,
        };
        let height_scan = if sim.config().height_scan.enabled {
            Some(io.publisher(&sim.config().height_scan.topic, Qos::Control)?)
        } else {
            None
        };
        let cfg = sim.config();
        let wait = cfg.mode == Mode::Lockstep || cfg.wait_for_controller;
        let phase = if wait {
            Phase::Discover(io.mono() + Duration::from_secs_f64(cfg.lockstep.start_timeout))
        } else {
            Phase::Settle(io.mono())
        };
        tracing::info!(
            mode = ?cfg.mode,
            dt = cfg.timestep,
            motors = cfg.motors.len(),
            terrain = ?cfg.terrain.as_ref().map(|t| t.family),
            height_scan = cfg.height_scan.enabled,
            "sim ready"
        );
        Ok(SimLoop {
            lowcmd,
            lowstate: io.publisher(&t.lowstate, Qos::Control)?,
            clock: io.publisher(&t.clock, Qos::Control)?,
            truth: io.publisher(&t.ground_truth, Qos::Control)?,
            height_scan,
            depth,
            sim,
            stats: LoopStats::default(),
            phase,
            rt_start: Duration::ZERO,
            rt_steps: 0,
        })
    }

    /// The sim.
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// What the loop counted.
    pub fn stats(&self) -> LoopStats {
        self.stats
    }

    /// LowCmds that did not decode.
    pub fn undecodable(&self) -> u64 {
        self.lowcmd.malformed()
    }

    /// The heartbeat counters.
    pub fn counters(&self) -> [(&'static str, u64); 8] {
        let c = self.sim.counts();
        [
            ("steps", c.steps),
            ("lowcmd_accepted", c.gate.accepted),
            ("lowcmd_rejected_crc", c.gate.rejected_crc),
            ("lowcmd_rejected_non_finite", c.gate.rejected_non_finite),
            ("lowcmd_undecodable", self.lowcmd.malformed()),
            ("lockstep_timeouts", self.stats.timeouts),
            ("overruns", self.stats.overruns),
            ("publish_failures", self.stats.publish_failures),
        ]
    }

    /// Offers every waiting LowCmd to the sim; returns how many frames arrived.
    fn drain_commands(&mut self) -> usize {
        let mut n = 0;
        while let Some((cmd, _)) = self.lowcmd.take() {
            n += 1;
            if let Err(e) = self.sim.offer(&cmd) {
                tracing::warn!(reason = %e, "LowCmd rejected; the last good command stays in force");
            }
        }
        n
    }

    fn done(&self) -> bool {
        self.sim.config().duration.is_some_and(|d| self.sim.world().time() >= d - 1e-9)
    }

    /// Publishes the state (the height scan of a scan tick first, so that it is there when its
    /// LowState is; depth frames that are due last); only a lost render worker is fatal.
    fn publish(&mut self) -> Result<(), SimError> {
        let stats = &mut self.stats;
        if let (Some(p), Some(scan)) = (self.height_scan.as_mut(), self.sim.height_scan()) {
            stats.publish_failures += u64::from(p.publish(scan.to_msg()).is_err());
        }
        let stamp = Time::from_secs_f64(self.sim.world().time());
        let ok = [
            self.lowstate.publish(*self.sim.lowstate()).is_ok(),
            self.clock.publish(Clock { clock: stamp }).is_ok(),
            self.truth.publish(odometry(stamp, &self.sim.world().base_state())).is_ok(),
        ];
        stats.publish_failures += ok.iter().filter(|o| !**o).count() as u64;
        if let Some(d) = self.depth.as_mut() {
            let DepthIo { sim: cams, images, infos, frames } = d;
            let mut failed = 0;
            let world = self.sim.world();
            let r = cams.after_step(world, world.time(), |f| {
                let stamp = Time::from_secs_f64(f.stamp);
                let c = f.model;
                let img = Image {
                    header: Header::new(stamp, &frames[f.camera]),
                    height: c.height as u32,
                    width: c.width as u32,
                    encoding: "32FC1".into(),
                    is_bigendian: 0,
                    step: c.width as u32 * 4,
                    data: f.data.iter().flat_map(|v| v.to_le_bytes()).collect(),
                };
                failed += u64::from(images[f.camera].publish(img).is_err());
                failed += u64::from(
                    infos[f.camera].publish(camera_info(stamp, &frames[f.camera], c)).is_err(),
                );
            });
            match r {
                Err(e @ SimError::RenderWorkerLost) => return Err(e),
                Err(e) => {
                    tracing::warn!(error = %e, "depth frame not rendered");
                    failed += 1;
                }
                Ok(()) => {}
            }
            stats.publish_failures += failed;
        }
        Ok(())
    }

    /// Starts stepping at `now`: the first state goes out.
    fn start(&mut self, now: Duration) -> Result<(), SimError> {
        self.publish()?;
        let cfg = self.sim.config();
        self.phase = match cfg.mode {
            Mode::Lockstep => {
                tracing::info!("lockstep running");
                Phase::Run(now + Duration::from_secs_f64(cfg.lockstep.timeout))
            }
            Mode::Realtime => {
                tracing::info!("real time running");
                self.rt_start = now;
                Phase::Run(now)
            }
        };
        Ok(())
    }

    fn step_lockstep(&mut self, io: &impl Io, mut deadline: Duration) -> Result<Next, LoopError> {
        let timeout = Duration::from_secs_f64(self.sim.config().lockstep.timeout);
        loop {
            if self.done() {
                return Ok(Next::Done);
            }
            if self.drain_commands() == 0 {
                if io.mono() < deadline {
                    self.phase = Phase::Run(deadline);
                    return Ok(Next::At(deadline));
                }
                self.stats.timeouts += 1;
                tracing::warn!(
                    tick = self.sim.lowstate().tick,
                    timeout = timeout.as_secs_f64(),
                    "no LowCmd in time; stepping with the command in force"
                );
            }
            self.sim.advance();
            self.publish()?;
            deadline = io.mono() + timeout;
        }
    }

    fn step_realtime(&mut self, io: &impl Io) -> Result<Next, LoopError> {
        let dt = Duration::from_secs_f64(self.sim.config().timestep);
        self.drain_commands();
        let mut next = self.rt_start + dt * self.rt_steps;
        while io.mono() >= next {
            if self.done() {
                return Ok(Next::Done);
            }
            self.sim.advance();
            self.publish()?;
            self.rt_steps = self.rt_steps.wrapping_add(1);
            next = self.rt_start + dt * self.rt_steps;
            if io.mono() > next + dt {
                self.stats.overruns += 1;
            }
        }
        self.phase = Phase::Run(next);
        Ok(Next::At(next))
    }
}

impl<I: Io> NodeLoop<I> for SimLoop {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        io.heartbeat(0, "ok", &self.counters());
        let now = io.mono();
        match self.phase {
            Phase::Discover(deadline) => {
                self.drain_commands();
                let t = self.sim.config().topics.clone();
                if io.writers(&t.lowcmd)? > 0 && io.readers(&t.lowstate)? > 0 {
                    tracing::info!("controller found");
                    self.phase = Phase::Settle(now + SETTLE);
                    return Ok(Next::At(now + SETTLE));
                }
                if now > deadline {
                    return Err(SimLoopError::NoController {
                        timeout: self.sim.config().lockstep.start_timeout,
                        lowcmd: t.lowcmd,
                        lowstate: t.lowstate,
                    }
                    .into());
                }
                Ok(Next::At(now + DISCOVERY_POLL))
            }
            Phase::Settle(at) => {
                self.drain_commands();
                if now < at {
                    return Ok(Next::At(at));
                }
                self.start(now)?;
                self.step(io)
            }
            Phase::Run(deadline) => match self.sim.config().mode {
                Mode::Lockstep => self.step_lockstep(io, deadline),
                Mode::Realtime => self.step_realtime(io),
            },
        }
    }

    fn finish(&mut self, io: &mut I) -> Result<(), LoopError> {
        io.final_heartbeat("stopped", &self.counters());
        let c = self.sim.counts();
        tracing::info!(
            steps = c.steps,
            sim_time = self.sim.world().time(),
            accepted = c.gate.accepted,
            rejected_crc = c.gate.rejected_crc,
            rejected_non_finite = c.gate.rejected_non_finite,
            undecodable = self.lowcmd.malformed(),
            lockstep_timeouts = self.stats.timeouts,
            overruns = self.stats.overruns,
            "sim stopped"
        );
        Ok(())
    }
}

fn odometry(stamp: Time, b: &BaseState) -> Odometry {
    let v = |a: [f64; 3]| Vector3 { x: a[0], y: a[1], z: a[2] };
    let [w, x, y, z] = b.orientation;
    Odometry {
        header: Header::new(stamp, "world"),
        child_frame_id: "pelvis".into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point { x: b.position[0], y: b.position[1], z: b.position[2] },
                orientation: Quaternion { x, y, z, w },
            },
            covariance: [0.0; 36],
        },
        twist: TwistWithCovariance {
            twist: Twist { linear: v(b.linear_velocity), angular: v(b.angular_velocity) },
            covariance: [0.0; 36],
        },
    }
}
