//! Real-time mode: the sim paces itself to the wall clock like the robot, publishing every
//! physics step, whether or not anyone commands it.

mod common;

use std::{
    process::{Command, Stdio},
    time::{Duration, Instant},
};

use common::repo;
use rpl_msgs::unitree_hg::LowState;
use rpl_runtime::{CommonArgs, Qos, RplNode, RuntimeConfig, dds::Network};

#[test]
fn realtime_mode_is_paced_to_the_wall_clock() {
    let domain = 110 + (std::process::id() % 30) as u16;
    let mut rc = RuntimeConfig::default();
    rc.dds.network = Network::Loopback;
    rc.dds.domain_id = Some(domain);
    let args = CommonArgs { log: Some("warn".into()), ..CommonArgs::default() };
    let mut node = RplNode::start("/test", "listener", &rc, &args).expect("node");
    let mut state = node.subscription::<LowState>("rt/lowstate", Qos::Control).expect("sub");
    let mut waiter = node.waiter().expect("waiter");
    waiter.register(&mut state).expect("register");

    let mut sim = Command::new(env!("CARGO_BIN_EXE_rpl-sim"))
        .arg("--config")
        .arg(repo().join("config/sim/falcon_g1_29dof.yaml"))
        .args(["--domain-id", &domain.to_string(), "--network", "loopback", "--log", "warn"])
        .args(["--set", "sim.mode=realtime", "--set", "sim.duration=2.0"])
        .args(["--set", "sim.wait_for_controller=false"])
        .stdout(Stdio::null())
        .spawn()
        .expect("start rpl-sim");
    let mut ticks: Vec<(u32, Instant)> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline && sim.try_wait().expect("poll").is_none() {
        waiter.wait(Some(Duration::from_millis(100))).expect("wait");
        while let Some((s, _)) = state.take() {
            assert!(s.crc_ok());
            ticks.push((s.tick, Instant::now()));
        }
    }
    assert!(sim.wait().expect("exit").success());
    // Ticks seen over at least one second of sim time (discovery may miss the first ones).
    let (first, last) = (ticks.first().expect("ticks"), ticks.last().expect("ticks"));
    let sim_seconds = f64::from(last.0 - first.0) * 0.005;
    let wall_seconds = last.1.duration_since(first.1).as_secs_f64();
    assert!(sim_seconds >= 1.0, "only {sim_seconds} s of sim time seen");
    assert!(
        wall_seconds >= 0.9 * sim_seconds,
        "{sim_seconds} s of sim ran in {wall_seconds} s: not paced"
    );
    // Every step is published.
    let distinct = ticks.windows(2).filter(|w| w[1].0 == w[0].0 + 1).count();
    assert!(distinct as f64 >= 0.95 * f64::from(last.0 - first.0), "steps missing from the stream");
}
