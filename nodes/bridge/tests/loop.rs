//! The bridge node's loop (`BridgeLoop`) in-process on the bus with a virtual clock, between a
//! scripted robot (LowState every 5 ms) and a scripted policy (targets every 4th tick): the
//! lockstep wait and its timeout, damping on LowState silence with damping commands repeated.
//! Each test would fail without the rule it names; none waits on the wall clock.

use std::{
    path::{Path, PathBuf},
    time::Duration,
};

use rpl_bridge::{BridgeFile, bridge::Mode, config::Limits, node::BridgeLoop};
use rpl_msgs::{
    rpl_msgs::{BridgeStatus, JointTargets, RobotState},
    unitree_hg::{LowCmd, LowState},
};
use rpl_runtime::{
    Io, LoopError, Next, NodeLoop, Publisher, Qos, Subscription,
    bus::{Bus, Graph, GraphEnd},
    config, paths,
};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

const DT: Duration = Duration::from_millis(5);

fn bridge_loop(bus: &Bus, overrides: &[&str]) -> (rpl_runtime::bus::BusIo, BridgeLoop) {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let f: BridgeFile =
        config::load(&repo().join("config/bridge/g1_29dof_sim.yaml"), &o).expect("bridge config");
    let urdf = paths::expand(&f.bridge.urdf, Some(&repo().join("config/bridge")));
    let limits = Limits::from_urdf(&f.bridge, &urdf).expect("limits");
    let mut io = bus.io("/rpl/bridge", false, Duration::from_secs(1)).expect("io");
    let lp = BridgeLoop::new(f.bridge, limits, &mut io).expect("bridge loop");
    (io, lp)
}

/// The robot: LowState for tick k at k * DT while k < `ticks`; records each LowCmd's arrival.
struct Robot {
    lowstate: Publisher<LowState>,
    lowcmd: Subscription<LowCmd>,
    status: Subscription<BridgeStatus>,
    ticks: u32,
    sent: u32,
    end: Duration,
    /// (virtual time, the last LowState's tick, LowCmd) per LowCmd received.
    cmds: Vec<(Duration, u32, LowCmd)>,
    statuses: Vec<(Duration, BridgeStatus)>,
}

impl Robot {
    fn new(io: &mut impl Io, ticks: u32, end: Duration) -> Robot {
        Robot {
            lowstate: io.publisher("rt/lowstate", Qos::Control).expect("pub"),
            lowcmd: io.subscription("rt/lowcmd", Qos::Control).expect("sub"),
            status: io.subscription("/rpl/bridge/status", Qos::Latched).expect("sub"),
            ticks,
            sent: 0,
            end,
            cmds: Vec::new(),
            statuses: Vec::new(),
        }
    }
}

impl<I: Io> NodeLoop<I> for Robot {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        let now = io.mono();
        while let Some((c, _)) = self.lowcmd.take() {
            self.cmds.push((now, self.sent.saturating_sub(1), c));
        }
        while let Some((s, _)) = self.status.take() {
            self.statuses.push((now, s));
        }
        if now >= self.end {
            return Ok(Next::Done);
        }
        let due = DT * self.sent;
        if self.sent < self.ticks && now >= due {
            let mut s = LowState { mode_machine: 6, tick: self.sent, ..LowState::default() };
            s.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
            let pose = [-0.1f32, 0.0, 0.0, 0.3, -0.2, 0.0, -0.1, 0.0, 0.0, 0.3, -0.2, 0.0];
            for (m, q) in s.motor_state.iter_mut().zip(pose) {
                m.q = q;
            }
            s.stamp_crc();
            self.lowstate.publish(s)?;
            self.sent += 1;
        }
        let next = if self.sent < self.ticks { DT * self.sent } else { self.end };
        Ok(Next::At(next.min(self.end)))
    }
}

/// The policy: targets for both awaited topics on every 4th state, until tick `silent_from`.
struct Policy {
    state: Subscription<RobotState>,
    lower: Publisher<JointTargets>,
    upper: Publisher<JointTargets>,
    silent_from: u32,
}

impl<I: Io> NodeLoop<I> for Policy {
    fn step(&mut self, _io: &mut I) -> Result<Next, LoopError> {
        while let Some((s, _)) = self.state.take() {
            if s.tick % 4 != 0 || s.tick >= self.silent_from {
                continue;
            }
            let t = |joints: std::ops::Range<u8>, q: f32| JointTargets {
                joint_indices: joints.clone().collect(),
                q: vec![q; joints.len()],
                state_tick: s.tick,
                ..JointTargets::default()
            };
            self.lower.publish(t(0..12, 0.0))?;
            self.upper.publish(t(12..29, 0.0))?;
        }
        Ok(Next::Input)
    }
}

fn policy(io: &mut impl Io, silent_from: u32) -> Policy {
    Policy {
        state: io.subscription("/rpl/state", Qos::Control).expect("sub"),
        lower: io.publisher("/rpl/action/lower", Qos::Control).expect("pub"),
        upper: io.publisher("/rpl/action/upper", Qos::Control).expect("pub"),
        silent_from,
    }
}

/// Runs bridge, robot and policy; returns the robot and the bridge loop.
fn run(overrides: &[&str], ticks: u32, end: Duration, silent_from: u32) -> (Robot, BridgeLoop) {
    let bus = Bus::new();
    let (bio, mut bridge) = bridge_loop(&bus, overrides);
    let mut rio = bus.io("/robot", false, Duration::from_secs(1)).expect("io");
    let mut robot = Robot::new(&mut rio, ticks, end);
    let mut pio = bus.io("/policy", false, Duration::from_secs(1)).expect("io");
    let mut pol = policy(&mut pio, silent_from);
    {
        let mut g = Graph::new(bus.clone());
        g.add("robot", rio, Box::new(&mut robot), true);
        g.add("bridge", bio, Box::new(&mut bridge), false);
        g.add("policy", pio, Box::new(&mut pol), false);
        assert_eq!(g.run(None).expect("run"), GraphEnd::Done("robot".into()));
    }
    (robot, bridge)
}

#[test]
fn in_lockstep_each_lowcmd_waits_for_its_ticks_targets_and_no_longer() {
    let (robot, bridge) = run(&[], 100, DT * 100, u32::MAX);
    // One LowCmd per LowState, each at the instant of its state: the policy answered at once.
    assert_eq!(robot.cmds.len(), 100);
    for (k, (t, _, _)) in robot.cmds.iter().enumerate() {
        assert_eq!(*t, DT * k as u32, "LowCmd {k}");
    }
    assert_eq!((bridge.lockstep_timeouts(), bridge.bridge().mode()), (0, Mode::Active));
}

#[test]
fn a_silent_policy_holds_the_lowcmd_for_the_lockstep_timeout_then_it_is_counted() {
    // Silent from tick 40: the LowCmd of tick 40 waits the whole 2 s lockstep timeout.
    let (robot, bridge) = run(&[], 41, DT * 40 + Duration::from_secs(3), 40);
    let late = robot.cmds.iter().find(|(t, _, _)| *t > DT * 40).expect("the late LowCmd");
    assert_eq!(late.0, DT * 40 + Duration::from_secs(2));
    assert_eq!(bridge.lockstep_timeouts(), 1);
    // Without the lockstep wait (disabled) the same LowCmd goes out at once.
    let (robot, bridge) = run(&["bridge.lockstep.enabled=false"], 41, DT * 40 + DT, 40);
    assert_eq!(robot.cmds.last().map(|c| c.0), Some(DT * 40));
    assert_eq!(bridge.lockstep_timeouts(), 0);
}

#[test]
fn lowstate_silence_damps_and_damping_commands_keep_going_out() {
    // 50 states (0.25 s), then silence for a second.
    let end = DT * 50 + Duration::from_secs(1);
    let (robot, bridge) = run(&[], 50, end, u32::MAX);
    assert_eq!(bridge.bridge().mode(), Mode::Damping);
    assert_ne!(bridge.bridge().faults() & BridgeStatus::FAULT_STATE_STALE, 0);
    let last_state = DT * 49;
    let stale = Duration::from_secs_f64(0.05);
    // The status names the fault within a watchdog period (25 ms) of the timeout.
    let damped = robot
        .statuses
        .iter()
        .find(|(_, s)| s.faults & BridgeStatus::FAULT_STATE_STALE != 0)
        .expect("a status with the stale-state fault");
    assert!(
        damped.0 > last_state + stale && damped.0 <= last_state + stale + DT * 5,
        "{:?}",
        damped.0
    );
    // Damping commands (zero stiffness) keep coming through the silence, every <= 25 ms.
    let after: Vec<_> = robot.cmds.iter().filter(|(t, _, _)| *t > damped.0).collect();
    assert!(after.len() >= 30, "{} damping commands in ~0.9 s", after.len());
    assert!(after.iter().all(|(_, _, c)| c.motor_cmd.iter().all(|m| m.kp == 0.0)));
    for w in after.windows(2) {
        assert!(w[1].0 - w[0].0 <= Duration::from_millis(25), "gap {:?}", w[1].0 - w[0].0);
    }
}
