//! The policy node's loop (`PolicyLoop`) in-process on the bus with a virtual clock: the lockstep
//! wait for a state's command and its timeout, no targets for a stale state, the raw action
//! before the targets, and the damping request on stale depth reaching the bridge's topic. The
//! test plays the sim, bridge and scenario by publishing on the bus itself; nothing waits on the
//! wall clock. Each test would fail without the rule it names.

mod common;

use std::{
    path::{Path, PathBuf},
    sync::{Arc, Mutex},
    time::Duration,
};

use rpl_msgs::{
    builtin_interfaces::Time,
    rosgraph_msgs::Clock,
    rpl_msgs::{
        BridgeRequest, BridgeStatus, DepthObservation, JointTargets, LocomotionCommand,
        PolicyOutput, RobotState,
    },
    std_msgs::Header,
};
use rpl_policy::{PolicyFile, node_loop::PolicyLoop};
use rpl_runtime::{
    Io, Publisher, Qos, Subscription,
    bus::{Bus, BusIo, Graph},
    config,
};

fn config_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/policies").join(name)
}

fn t(s: f64) -> Time {
    Time::from_secs_f64(s)
}

/// The test's own endpoints: it is the sim's clock, the bridge and the scenario.
struct Peer {
    io: BusIo,
    clock: Publisher<Clock>,
    state: Publisher<RobotState>,
    loco: Publisher<LocomotionCommand>,
    lower: Subscription<JointTargets>,
}

impl Peer {
    fn new(bus: &Bus) -> Peer {
        let mut io = bus.io("/test", false, Duration::from_secs(1)).expect("io");
        Peer {
            clock: io.publisher("/clock", Qos::Control).expect("pub"),
            state: io.publisher("/rpl/state", Qos::Control).expect("pub"),
            loco: io.publisher("/rpl/cmd/locomotion", Qos::Command).expect("pub"),
            lower: io.subscription("/rpl/action/lower", Qos::Control).expect("sub"),
            io,
        }
    }

    /// Sim time `tick * 5 ms` and the standing state of that tick.
    fn tick(&mut self, tick: u32) {
        let stamp = t(f64::from(tick) * 0.005);
        self.clock.publish(Clock { clock: stamp }).expect("clock");
        let mut s = RobotState { header: Header::new(stamp, ""), tick, ..RobotState::default() };
        s.quaternion = [1.0, 0.0, 0.0, 0.0];
        s.projected_gravity = [0.0, 0.0, -1.0];
        (s.q[0], s.q[3], s.q[4], s.q[6], s.q[9], s.q[10]) = (-0.1, 0.3, -0.2, -0.1, 0.3, -0.2);
        self.state.publish(s).expect("state");
    }

    fn command(&mut self, stamp: f64) {
        let c = LocomotionCommand {
            header: Header::new(t(stamp), ""),
            mode: LocomotionCommand::MODE_WALK,
            vx: 0.5,
            base_height: 0.75,
            ..LocomotionCommand::default()
        };
        self.loco.publish(c).expect("command");
    }

    fn targets(&mut self) -> Vec<u32> {
        std::iter::from_fn(|| self.lower.take()).map(|(m, _)| m.state_tick).collect()
    }
}

fn falcon(bus: &Bus, overrides: &[&str]) -> (BusIo, PolicyLoop) {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let f: PolicyFile = config::load(&config_path("falcon_g1_29dof.yaml"), &o).expect("config");
    let policy = rpl_policy::build(&f.policy, config_path("x").parent()).expect("policy");
    let mut io = bus.io("/rpl/falcon", true, Duration::from_secs(1)).expect("io");
    let lp = PolicyLoop::new(policy, f.node.expect("node section"), &mut io).expect("loop");
    (io, lp)
}

const LOCKSTEP: [&str; 3] = [
    "node.command_timing=stamped",
    "node.lockstep.wait_for_commands=true",
    "node.lockstep.timeout=2.0",
];

#[test]
fn a_state_waits_for_its_command_and_acts_at_the_timeout_without_one() {
    let bus = Bus::new();
    let mut peer = Peer::new(&bus);
    let (io, mut lp) = falcon(&bus, &LOCKSTEP);
    let mut g = Graph::new(bus.clone());
    g.add("policy", io, Box::new(&mut lp), false);
    // Tick 0 with its command: targets at once.
    peer.command(0.0);
    peer.tick(0);
    g.advance(Some(bus.now())).expect("step");
    assert_eq!(peer.targets(), vec![0]);
    // Tick 4 (0.02 s) before the scenario's command for it: the policy waits ...
    peer.tick(4);
    g.advance(Some(bus.now() + Duration::from_millis(1999))).expect("step");
    assert_eq!(peer.targets(), Vec::<u32>::new(), "no targets while the command may come");
    // ... and acts the instant it comes.
    peer.command(0.02);
    g.advance(Some(bus.now())).expect("step");
    assert_eq!(peer.targets(), vec![4]);
    // Tick 8 without a command: after the 2 s timeout it acts on the last one, counted.
    let before = bus.now();
    peer.tick(8);
    g.advance(Some(before + Duration::from_secs(3))).expect("step");
    assert_eq!(peer.targets(), vec![8]);
    assert_eq!(bus.now(), before + Duration::from_secs(2), "acted exactly at the timeout");
    g.finish().expect("finish");
    drop(g);
    assert_eq!(lp.waits().commands, 1);
}

#[test]
fn a_stale_state_gets_no_targets() {
    let bus = Bus::new();
    let mut peer = Peer::new(&bus);
    let (io, mut lp) = falcon(&bus, &["node.state_timeout=0.05"]);
    let mut g = Graph::new(bus.clone());
    g.add("policy", io, Box::new(&mut lp), false);
    peer.command(0.0);
    peer.tick(0);
    g.advance(Some(bus.now())).expect("step");
    assert_eq!(peer.targets(), vec![0]);
    // The state of tick 4 arrives while the clock already says 0.1 s: 80 ms old.
    peer.clock.publish(Clock { clock: t(0.1) }).expect("clock");
    let mut s = RobotState { header: Header::new(t(0.02), ""), tick: 4, ..RobotState::default() };
    s.quaternion = [1.0, 0.0, 0.0, 0.0];
    peer.state.publish(s).expect("state");
    g.advance(Some(bus.now())).expect("step");
    assert_eq!(peer.targets(), Vec::<u32>::new(), "a stale state moves no motor");
    g.finish().expect("finish");
    drop(g);
    assert_eq!(lp.core().counts().stale_states, 1);
}

#[test]
fn stale_depth_reaches_the_bridge_as_a_damping_request_after_the_raw_action() {
    let Some(model) = common::rpl_fixture(common::RPL_STUDENT) else { return };
    let bus = Bus::new();
    let order = Arc::new(Mutex::new(Vec::new()));
    let seen = order.clone();
    bus.set_tap(Box::new(move |s| {
        if let Ok(mut v) = seen.lock() {
            v.push(s.topic.to_string());
        }
    }));
    let mut peer = Peer::new(&bus);
    let mut status =
        peer.io.publisher::<BridgeStatus>("/rpl/bridge/status", Qos::Latched).expect("pub");
    let mut depth =
        peer.io.publisher::<DepthObservation>("/rpl/perception", Qos::Sensor).expect("pub");
    let mut requests =
        peer.io.subscription::<BridgeRequest>("/rpl/bridge/request", Qos::Command).expect("sub");
    let set =
        [format!("policy.model={}", model.display()), "node.action_topic=/rpl/policy/out".into()];
    let f: PolicyFile = config::load(&config_path("rpl_student.yaml"), &set).expect("config");
    let mut pio =
        peer.io.subscription::<PolicyOutput>("/rpl/policy/out", Qos::Control).expect("sub");
    let policy = rpl_policy::build(&f.policy, None).expect("policy");
    let mut io = bus.io("/rpl/rpl_student", true, Duration::from_secs(1)).expect("io");
    let mut lp = PolicyLoop::new(policy, f.node.expect("node"), &mut io).expect("loop");
    let mut g = Graph::new(bus.clone());
    g.add("policy", io, Box::new(&mut lp), false);
    status
        .publish(BridgeStatus { state: BridgeStatus::STATE_ACTIVE, ..BridgeStatus::default() })
        .expect("status");
    peer.command(0.0);
    let mut first_request = None;
    for step in 0..80u32 {
        let tick = 4 * step;
        let now = f64::from(tick) * 0.005;
        // Depth at 10 Hz until 0.5 s, then silence.
        if step % 5 == 0 && now <= 0.5 {
            let obs = DepthObservation {
                header: Header::new(t(now), ""),
                camera_names: vec!["front".into(), "back".into()],
                dfsv_scales: vec![1.0, 1.0],
                height: 27,
                width: 48,
                near: 0.1,
                far: 2.0,
                data: vec![0.0; 2592],
                ..DepthObservation::default()
            };
            depth.publish(obs).expect("depth");
        }
        peer.tick(tick);
        g.advance(Some(bus.now())).expect("step");
        if first_request.is_none()
            && let Some((r, _)) = requests.take()
        {
            first_request = Some((now, r));
        }
    }
    g.finish().expect("finish");
    drop(g);
    let (at, r) = first_request.expect("a damping request");
    assert_eq!(r.request, BridgeRequest::REQUEST_DAMP);
    assert!((1.0..=1.04).contains(&at), "requested at {at} s (depth stopped at 0.5 s)");
    assert!(r.reason.contains("perception stale"), "{}", r.reason);
    // Every step's raw action went out before its targets (a peer policy waits for it).
    let order = order.lock().expect("order").clone();
    let outs: Vec<_> = order
        .iter()
        .filter(|t| t.starts_with("/rpl/policy/out") || t.starts_with("/rpl/action"))
        .collect();
    assert!(outs.len() > 50);
    assert!(
        outs[0].starts_with("/rpl/policy/out") && outs[1].starts_with("/rpl/action"),
        "{outs:?}"
    );
    // A Control reader keeps the last 8, as over DDS.
    assert_eq!(std::iter::from_fn(|| pio.take()).count(), 8);
}
