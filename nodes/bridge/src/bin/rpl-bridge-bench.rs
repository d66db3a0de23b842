//! `rpl-bridge-bench`: latency from a LowState arriving to the LowCmd leaving.
//!
//! - in-process: the bridge core alone (`on_lowstate` + the robot state for the policies +
//!   `command`), in the active state with targets for all 29 motors;
//! - over DDS and over iceoryx2 shared memory: this process plays the robot, publishing LowState
//!   and timing until the bridge's LowCmd for it arrives (the `rpl-bridge` binary, a separate
//!   process). That round trip is two transport hops plus the bridge; the transport's own cost
//!   on the same sizes is in `rpl-bench transport`.

use std::{
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    time::{Duration, Instant},
};

use anyhow::{Context, bail};
use clap::Parser;
use rpl_bridge::{
    BridgeFile,
    bridge::{Bridge, Mode},
    config::Limits,
};
use rpl_msgs::{
    rpl_msgs::{BridgeRequest, JointTargets},
    std_msgs::Header,
    unitree_hg::{LowCmd, LowState},
};
use rpl_runtime::{
    CommonArgs, Qos, RplNode, RuntimeConfig, config, dds::Network, paths, shm::ShmConfig,
};

#[derive(Parser)]
#[command(name = "rpl-bridge-bench", about = "LowState -> LowCmd latency of the PD bridge")]
struct Args {
    /// Measured LowState -> LowCmd cycles per row.
    #[arg(long, default_value_t = 3000)]
    iters: usize,
    /// DDS domain for the runs.
    #[arg(long, default_value_t = 93)]
    domain_id: u16,
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn percentiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

fn lowstate(k: u32) -> LowState {
    let mut s = LowState { mode_machine: 5, tick: k, ..LowState::default() };
    s.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
    for (i, m) in s.motor_state.iter_mut().take(29).enumerate() {
        m.q = 0.01 * i as f32;
    }
    s.stamp_crc();
    s
}

fn in_process(iters: usize) -> anyhow::Result<(f64, f64)> {
    let path = repo().join("config/bridge/g1_29dof.yaml");
    let f: BridgeFile = config::load(&path, &["bridge.ramp_time=0".into()])?;
    let limits = Limits::from_urdf(&f.bridge, &paths::expand(&f.bridge.urdf, path.parent()))?;
    let mut b = Bridge::new(f.bridge, limits, 0);
    let targets = JointTargets {
        joint_indices: (0..29).collect(),
        q: vec![0.1; 29],
        kp: vec![50.0; 29],
        kd: vec![1.0; 29],
        ..JointTargets::default()
    };
    let s = lowstate(0);
    b.on_lowstate(&s, 0).map_err(|e| anyhow::anyhow!("{e}"))?;
    b.on_request(BridgeRequest::REQUEST_START, "bench", 0);
    b.command(0);
    let mut times = Vec::with_capacity(iters);
    for k in 0..iters + 100 {
        let now = 1_000_000 + k as i64 * 2_000_000;
        b.on_targets(0, &targets, now).map_err(|e| anyhow::anyhow!("{e}"))?;
        if k == 0 {
            b.on_request(BridgeRequest::REQUEST_ACTIVATE, "bench", now);
        }
        let t0 = Instant::now();
        b.on_lowstate(&s, now).map_err(|e| anyhow::anyhow!("{e}"))?;
        let state = b.robot_state(Header::default());
        let cmd = b.command(now);
        std::hint::black_box((&state, cmd));
        if k >= 100 {
            times.push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    if b.mode() != Mode::Active {
        bail!("bench bridge not active: {:?}", b.mode());
    }
    Ok(percentiles(times))
}

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn over_transport(iters: usize, domain: u16, shm: bool) -> anyhow::Result<(f64, f64)> {
    let exe = std::env::current_exe()?.with_file_name("rpl-bridge");
    let mut cmd = Command::new(&exe);
    cmd.arg("--config").arg(repo().join("config/bridge/g1_29dof.yaml"));
    cmd.args(["--network", "loopback", "--domain-id", &domain.to_string(), "--log", "warn"]);
    cmd.args(["--set", "bridge.watchdog.state_timeout=1.0"]);
    let prefix = "rplbench_";
    if shm {
        cmd.args([
            "--set",
            "runtime.shm.topics=[rt/lowstate, rt/lowcmd]",
            "--set",
            &format!("runtime.shm.prefix={prefix}"),
        ]);
    }
    let _child = Kill(
        cmd.stdout(Stdio::null()).spawn().with_context(|| format!("starting {}", exe.display()))?,
    );
    let mut rc = RuntimeConfig::default();
    rc.dds.network = Network::Loopback;
    rc.dds.domain_id = Some(domain);
    rc.heartbeat_period = 3600.0;
    if shm {
        rc.shm = ShmConfig {
            prefix: prefix.into(),
            topics: vec!["rt/lowstate".into(), "rt/lowcmd".into()],
        };
    }
    let args = CommonArgs { log: Some("warn".into()), ..CommonArgs::default() };
    let mut node = RplNode::start("/rpl_bench", "robot", &rc, &args)?;
    let mut state_pub = node.publisher::<LowState>("rt/lowstate", Qos::Control)?;
    let mut cmd_sub = node.subscription::<LowCmd>("rt/lowcmd", Qos::Control)?;
    let mut waiter = node.waiter()?;
    waiter.register(&mut cmd_sub)?;
    // Until the bridge answers (discovery, start-up).
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if Instant::now() > deadline {
            bail!("the bridge never answered ({})", if shm { "shm" } else { "DDS" });
        }
        state_pub.publish(lowstate(0))?;
        waiter.wait(Some(Duration::from_millis(50)))?;
        if cmd_sub.take_latest().is_some() {
            break;
        }
    }
    let mut times = Vec::with_capacity(iters);
    for k in 0..iters + 100 {
        while cmd_sub.take().is_some() {}
        let t0 = Instant::now();
        state_pub.publish(lowstate(k as u32 + 1))?;
        let end = t0 + Duration::from_secs(1);
        let mut got = false;
        while !got && Instant::now() < end {
            waiter.wait(Some(end.saturating_duration_since(Instant::now())))?;
            got = cmd_sub.take().is_some();
        }
        if !got {
            bail!("no LowCmd for LowState {k}");
        }
        if k >= 100 {
            times.push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    Ok(percentiles(times))
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    println!("PD bridge: LowState in -> LowCmd out, {} cycles per row.\n", a.iters);
    println!("| path | p50 us | p99 us |");
    println!("|---|---:|---:|");
    let (p50, p99) = in_process(a.iters)?;
    println!(
        "| bridge core in-process (state in, robot state + LowCmd out) | {p50:.2} | {p99:.2} |"
    );
    let (p50, p99) = over_transport(a.iters, a.domain_id, false)?;
    println!(
        "| robot peer -> rpl-bridge -> robot peer over DDS (round trip) | {p50:.1} | {p99:.1} |"
    );
    let (p50, p99) = over_transport(a.iters, a.domain_id + 1, true)?;
    println!(
        "| robot peer -> rpl-bridge -> robot peer over iceoryx2 (round trip) | {p50:.1} | {p99:.1} |"
    );
    Ok(())
}
