//! `rpl-sim`: the MuJoCo G1 on the robot's own topics. See the crate docs and README.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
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
use rpl_runtime::{CommonArgs, Publisher, Qos, RplNode, Subscription, Waiter, Wake, dds, paths};
use rpl_sim::{BaseState, Sim, config::Mode, depth::DepthSim, node::SimNodeConfig};

#[derive(Parser)]
#[command(name = "rpl-sim", version, about = "MuJoCo G1 speaking rt/lowcmd and rt/lowstate")]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

struct Io {
    lowcmd: Subscription<LowCmd>,
    lowstate: Publisher<LowState>,
    clock: Publisher<Clock>,
    truth: Publisher<Odometry>,
    height_scan: Option<Publisher<HeightScan>>,
    waiter: Waiter,
    depth: Option<DepthIo>,
}

/// The simulated cameras and their ZED-wrapper-like topics.
struct DepthIo {
    sim: DepthSim,
    images: Vec<Publisher<Image>>,
    infos: Vec<Publisher<CameraInfo>>,
    frames: Vec<String>,
}

/// The camera_info of a rendered camera. The renderer puts pixel `u`'s centre at `u + 0.5`;
/// camera_info (ROS, OpenCV) puts it at `u`: the principal point moves by half a pixel.
fn camera_info(stamp: Time, frame: &str, c: &rpl_raycast::CameraModel) -> CameraInfo {
    let k = [c.fx, c.fy, c.cx - 0.5, c.cy - 0.5];
    CameraInfo::pinhole(Header::new(stamp, frame), c.width as u32, c.height as u32, k)
}

#[derive(Default)]
struct Stats {
    timeouts: u64,
    overruns: u64,
    publish_failures: u64,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.common.config.is_none() {
        bail!("--config FILE is required (e.g. config/sim/falcon_g1_29dof.yaml)");
    }
    let cfg: SimNodeConfig = args.common.load_config(None)?;
    let base = args.common.config.as_deref().and_then(std::path::Path::parent);
    let model = paths::expand(&cfg.sim.model, base);
    let mut sim = Sim::new(cfg.sim.clone(), &model).with_context(|| "building the sim world")?;
    let mut node = RplNode::start("/rpl", "sim", &cfg.runtime, &args.common)?;
    let t = &cfg.sim.topics;
    let mut lowcmd = node.subscription::<LowCmd>(&t.lowcmd, Qos::Control)?;
    let mut waiter = node.waiter()?;
    waiter.register(&mut lowcmd)?;
    let depth = match cfg.depth.as_ref().filter(|d| d.enabled) {
        Some(d) => {
            let cams = DepthSim::new(d, sim.world()).context("building the depth cameras")?;
            let topic = |name: &str, what: &str| format!("/{name}/zed_node/depth/{what}");
            let images = d
                .cameras
                .iter()
                .map(|c| node.publisher(&topic(&c.name, "depth_registered"), Qos::Sensor))
                .collect::<Result<_, _>>()?;
            let infos = d
                .cameras
                .iter()
                .map(|c| node.publisher(&topic(&c.name, "camera_info"), Qos::Sensor))
                .collect::<Result<_, _>>()?;
            let frames =
                d.cameras.iter().map(|c| format!("{}_left_camera_optical_frame", c.name)).collect();
            tracing::info!(cameras = d.cameras.len(), rate_hz = d.rate_hz, "depth cameras on");
            Some(DepthIo { sim: cams, images, infos, frames })
        }
        None => None,
    };
    let mut io = Io {
        lowcmd,
        lowstate: node.publisher(&t.lowstate, Qos::Control)?,
        clock: node.publisher(&t.clock, Qos::Control)?,
        truth: node.publisher(&t.ground_truth, Qos::Control)?,
        height_scan: if cfg.sim.height_scan.enabled {
            Some(node.publisher(&cfg.sim.height_scan.topic, Qos::Control)?)
        } else {
            None
        },
        waiter,
        depth,
    };
    tracing::info!(
        model = %model.display(),
        mode = ?cfg.sim.mode,
        dt = cfg.sim.timestep,
        motors = cfg.sim.motors.len(),
        terrain = ?cfg.sim.terrain.as_ref().map(|t| t.family),
        height_scan = cfg.sim.height_scan.enabled,
        "sim ready"
    );
    let mut stats = Stats::default();
    let started = Instant::now();
    let result = match cfg.sim.mode {
        Mode::Lockstep => lockstep(&mut node, &mut sim, &mut io, &mut stats),
        Mode::Realtime => realtime(&mut node, &mut sim, &mut io, &mut stats),
    };
    let wall = started.elapsed().as_secs_f64();
    node.final_heartbeat("stopped", &counters(&sim, &io, &stats));
    let c = sim.counts();
    let sim_time = sim.world().time();
    tracing::info!(
        steps = c.steps,
        sim_time,
        wall,
        real_time_factor = sim_time / wall.max(1e-9),
        accepted = c.gate.accepted,
        rejected_crc = c.gate.rejected_crc,
        rejected_non_finite = c.gate.rejected_non_finite,
        undecodable = io.lowcmd.malformed(),
        lockstep_timeouts = stats.timeouts,
        overruns = stats.overruns,
        "sim stopped"
    );
    result
}

fn counters(sim: &Sim, io: &Io, stats: &Stats) -> [(&'static str, u64); 8] {
    let c = sim.counts();
    [
        ("steps", c.steps),
        ("lowcmd_accepted", c.gate.accepted),
        ("lowcmd_rejected_crc", c.gate.rejected_crc),
        ("lowcmd_rejected_non_finite", c.gate.rejected_non_finite),
        ("lowcmd_undecodable", io.lowcmd.malformed()),
        ("lockstep_timeouts", stats.timeouts),
        ("overruns", stats.overruns),
        ("publish_failures", stats.publish_failures),
    ]
}

/// Offers every waiting LowCmd to the sim; returns how many frames arrived.
fn drain_commands(sim: &mut Sim, io: &mut Io) -> usize {
    let mut n = 0;
    while let Some((cmd, _)) = io.lowcmd.take() {
        n += 1;
        if let Err(e) = sim.offer(&cmd) {
            tracing::warn!(reason = %e, "LowCmd rejected; the last good command stays in force");
        }
    }
    n
}

/// Publishes the state (the height scan of a scan tick first, so that it is there when its
/// LowState is; depth frames that are due last); only a lost render worker is fatal.
fn publish(sim: &Sim, io: &mut Io, stats: &mut Stats) -> anyhow::Result<()> {
    if let (Some(p), Some(scan)) = (io.height_scan.as_mut(), sim.height_scan()) {
        stats.publish_failures += u64::from(p.publish(scan.to_msg()).is_err());
    }
    let stamp = Time::from_secs_f64(sim.world().time());
    let ok = [
        io.lowstate.publish(*sim.lowstate()).is_ok(),
        io.clock.publish(Clock { clock: stamp }).is_ok(),
        io.truth.publish(odometry(stamp, &sim.world().base_state())).is_ok(),
    ];
    stats.publish_failures += ok.iter().filter(|o| !**o).count() as u64;
    if let Some(d) = io.depth.as_mut() {
        let DepthIo { sim: cams, images, infos, frames } = d;
        let mut failed = 0;
        let r = cams.after_step(sim.world(), sim.world().time(), |f| {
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
            Err(e @ rpl_sim::SimError::RenderWorkerLost) => return Err(e.into()),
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

fn done(sim: &Sim) -> bool {
    sim.config().duration.is_some_and(|d| sim.world().time() >= d - 1e-9)
}

/// Waits for a controller (a LowCmd writer and a LowState reader), then lets the match settle.
/// Returns false on shutdown.
fn wait_for_controller(
    node: &mut RplNode,
    sim: &mut Sim,
    io: &mut Io,
    stats: &mut Stats,
) -> anyhow::Result<bool> {
    let cfg = sim.config().lockstep.clone();
    let topics = sim.config().topics.clone();
    // Wait for a controller: a LowCmd writer and a LowState reader.
    let deadline = Instant::now() + Duration::from_secs_f64(cfg.start_timeout);
    loop {
        let writers = dds::discovered_writers(node.context(), &topics.lowcmd)?;
        let readers = dds::discovered_readers(node.context(), &topics.lowstate)?;
        if writers > 0 && readers > 0 {
            break;
        }
        if Instant::now() > deadline {
            bail!(
                "no controller after {} s (no {} writer / {} reader)",
                cfg.start_timeout,
                topics.lowcmd,
                topics.lowstate
            );
        }
        let c = counters(sim, io, stats);
        if node.wait(&mut io.waiter, Some(Duration::from_millis(50)), &c)? == Wake::Shutdown {
            return Ok(false);
        }
        drain_commands(sim, io);
    }
    // Let the controller's side of the match settle before the first state goes out.
    let c = counters(sim, io, stats);
    if node.wait(&mut io.waiter, Some(Duration::from_millis(300)), &c)? == Wake::Shutdown {
        return Ok(false);
    }
    drain_commands(sim, io);
    Ok(true)
}

/// The lockstep contract: publish LowState for tick k, wait (bounded) for the next LowCmd,
/// apply it to physics step k+1, repeat.
fn lockstep(
    node: &mut RplNode,
    sim: &mut Sim,
    io: &mut Io,
    stats: &mut Stats,
) -> anyhow::Result<()> {
    let cfg = sim.config().lockstep.clone();
    if !wait_for_controller(node, sim, io, stats)? {
        return Ok(());
    }
    tracing::info!("controller found; lockstep running");
    let timeout = Duration::from_secs_f64(cfg.timeout);
    publish(sim, io, stats)?;
    while !done(sim) {
        let deadline = Instant::now() + timeout;
        loop {
            if drain_commands(sim, io) > 0 {
                break;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                stats.timeouts += 1;
                tracing::warn!(
                    tick = sim.lowstate().tick,
                    timeout = cfg.timeout,
                    "no LowCmd in time; stepping with the command in force"
                );
                break;
            }
            let c = counters(sim, io, stats);
            if node.wait(&mut io.waiter, Some(left), &c)? == Wake::Shutdown {
                return Ok(());
            }
        }
        sim.advance();
        publish(sim, io, stats)?;
    }
    Ok(())
}

/// Real time: one physics step per `timestep` of wall time, with the latest commands.
fn realtime(
    node: &mut RplNode,
    sim: &mut Sim,
    io: &mut Io,
    stats: &mut Stats,
) -> anyhow::Result<()> {
    if sim.config().wait_for_controller {
        if !wait_for_controller(node, sim, io, stats)? {
            return Ok(());
        }
        tracing::info!("controller found; real time running");
    }
    let dt = Duration::from_secs_f64(sim.config().timestep);
    let start = Instant::now();
    publish(sim, io, stats)?;
    let mut k: u32 = 0;
    while !done(sim) {
        drain_commands(sim, io);
        sim.advance();
        publish(sim, io, stats)?;
        k = k.wrapping_add(1);
        let next = start + dt * k;
        let now = Instant::now();
        if now > next + dt {
            stats.overruns += 1;
        }
        while Instant::now() < next {
            let c = counters(sim, io, stats);
            let left = next.saturating_duration_since(Instant::now());
            if node.wait(&mut io.waiter, Some(left), &c)? == Wake::Shutdown {
                return Ok(());
            }
            drain_commands(sim, io);
        }
    }
    Ok(())
}
