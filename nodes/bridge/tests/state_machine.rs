//! The bridge's state machine and every safety rule, with injected time. Each test would fail
//! without the rule it names.

use std::path::{Path, PathBuf};

use rpl_bridge::{
    BridgeFile,
    bridge::{Bridge, Mode, Reject},
    config::Limits,
};
use rpl_msgs::{
    rpl_msgs::{BridgeRequest, BridgeStatus, JointTargets, WirelessRemote},
    unitree_hg::{LowCmd, LowState},
};
use rpl_runtime::{config, paths};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn ms(x: i64) -> i64 {
    x * 1_000_000
}

fn file(overrides: &[&str]) -> BridgeFile {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    config::load(&repo().join("config/bridge/g1_29dof.yaml"), &o).expect("bridge config")
}

fn bridge(overrides: &[&str]) -> Bridge {
    let f = file(overrides);
    let urdf = paths::expand(&f.bridge.urdf, Some(&repo().join("config/bridge")));
    let limits = Limits::from_urdf(&f.bridge, &urdf).expect("limits");
    Bridge::new(f.bridge, limits, 0)
}

/// A valid LowState: joints at `q`, level pelvis, `mode_machine` 6.
fn lowstate(q: &[f32]) -> LowState {
    let mut s = LowState { mode_machine: 6, ..LowState::default() };
    s.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
    for (m, v) in s.motor_state.iter_mut().zip(q) {
        m.q = *v;
    }
    s.stamp_crc();
    s
}

fn crouched() -> Vec<f32> {
    (0..29).map(|i| 0.02 * i as f32 - 0.2).collect()
}

fn targets(joints: &[u8], q: &[f32], tick: u32) -> JointTargets {
    JointTargets {
        joint_indices: joints.to_vec(),
        q: q.to_vec(),
        kp: vec![50.0; joints.len()],
        kd: vec![1.5; joints.len()],
        state_tick: tick,
        ..JointTargets::default()
    }
}

/// Feeds a state and returns the LowCmd for it.
fn cycle(b: &mut Bridge, s: &LowState, now: i64) -> LowCmd {
    b.on_lowstate(s, now).expect("good state");
    *b.command(now)
}

/// Brings a bridge to active with the legs following `q` (default elsewhere).
fn active(b: &mut Bridge, s: &LowState, t0: i64) -> i64 {
    cycle(b, s, t0);
    b.on_request(BridgeRequest::REQUEST_START, "test", t0);
    let t = t0 + ms(3000);
    cycle(b, s, t);
    assert_eq!(b.mode(), Mode::Hold);
    b.on_targets(0, &targets(&[0, 1, 2], &[-0.15, 0.05, 0.01], 0), t).expect("targets");
    b.on_request(BridgeRequest::REQUEST_ACTIVATE, "test", t);
    cycle(b, s, t);
    assert_eq!(b.mode(), Mode::Active);
    t
}

#[test]
fn starts_in_zero_torque_and_echoes_mode_machine() {
    let mut b = bridge(&["bridge.mode_pr=1"]);
    assert_eq!(b.mode(), Mode::ZeroTorque);
    let c = cycle(&mut b, &lowstate(&crouched()), ms(1));
    assert!(c.crc_ok());
    assert_eq!(
        (c.mode_machine, c.mode_pr),
        (6, 1),
        "mode_machine from LowState, mode_pr from config"
    );
    assert!(
        c.motor_cmd[..29].iter().all(|m| m.mode == 1 && m.kp == 0.0 && m.kd == 0.0 && m.tau == 0.0)
    );
    assert!(c.motor_cmd[29..].iter().all(|m| m.mode == 0));
    assert_eq!(b.mode(), Mode::ZeroTorque, "no start without a request");
}

#[test]
fn ramp_starts_from_the_measured_pose_and_ends_in_hold() {
    let mut b = bridge(&[]);
    let s = lowstate(&crouched());
    b.on_request(BridgeRequest::REQUEST_START, "no state yet", 0);
    assert_eq!(b.mode(), Mode::ZeroTorque, "start needs a fresh robot state");
    cycle(&mut b, &s, ms(10));
    b.on_request(BridgeRequest::REQUEST_START, "test", ms(10));
    assert_eq!(b.mode(), Mode::Ramp);
    let first = cycle(&mut b, &s, ms(10));
    for (m, q) in first.motor_cmd.iter().zip(crouched()) {
        assert!((m.q - q).abs() < 1e-6, "no jump: the ramp starts at the measured pose");
        assert!(m.kp > 0.0);
    }
    let cfg = file(&[]).bridge;
    let half = cycle(&mut b, &s, ms(10 + 1500));
    for (i, m) in half.motor_cmd.iter().take(29).enumerate() {
        let want = (f64::from(crouched()[i]) + cfg.default_pose[i]) / 2.0;
        assert!((f64::from(m.q) - want).abs() < 1e-5, "motor {i}: half way at half the ramp time");
    }
    let done = cycle(&mut b, &s, ms(10 + 3000));
    assert_eq!(b.mode(), Mode::Hold);
    for (i, m) in done.motor_cmd.iter().take(29).enumerate() {
        assert!((f64::from(m.q) - cfg.default_pose[i]).abs() < 1e-6);
        assert_eq!(f64::from(m.kp), cfg.hold_kp[i]);
    }
}

#[test]
fn active_follows_targets_and_holds_the_rest() {
    let mut b = bridge(&[]);
    let s = lowstate(&[0.0; 29]);
    let t = active(&mut b, &s, 0);
    let c = *b.command(t);
    assert!(
        (c.motor_cmd[0].q + 0.15).abs() < 1e-6
            && c.motor_cmd[0].kp == 50.0
            && c.motor_cmd[0].kd == 1.5
    );
    let cfg = file(&[]).bridge;
    assert_eq!(
        f64::from(c.motor_cmd[20].kp),
        cfg.hold_kp[20],
        "motors without targets hold the default pose"
    );
    assert!((f64::from(c.motor_cmd[3].q) - cfg.default_pose[3]).abs() < 1e-6);
    // Targets from a second topic merge in.
    b.on_targets(1, &targets(&[16], &[0.3], 0), t).expect("upper");
    let c = *b.command(t);
    assert!((c.motor_cmd[16].q - 0.3).abs() < 1e-6 && (c.motor_cmd[0].q + 0.15).abs() < 1e-6);
}

#[test]
fn activate_needs_fresh_targets() {
    let mut b = bridge(&[]);
    let s = lowstate(&[0.0; 29]);
    cycle(&mut b, &s, 0);
    b.on_request(BridgeRequest::REQUEST_START, "t", 0);
    cycle(&mut b, &s, ms(3000));
    b.on_request(BridgeRequest::REQUEST_ACTIVATE, "t", ms(3000));
    cycle(&mut b, &s, ms(3010));
    assert_eq!(b.mode(), Mode::Hold, "no targets: stays in hold");
    b.on_targets(0, &targets(&[0], &[0.1], 0), ms(3020)).expect("targets");
    cycle(&mut b, &s, ms(3020));
    assert_eq!(b.mode(), Mode::Active, "the pending activation happens once targets arrive");
}

#[test]
fn stale_targets_hold_then_damp() {
    let mut b = bridge(&[]);
    let s = lowstate(&[0.0; 29]);
    let t = active(&mut b, &s, 0);
    let wd = file(&[]).bridge.watchdog;
    // Within the target timeout: normal.
    let c = cycle(&mut b, &s, t + ms(50));
    assert_eq!((b.mode(), b.faults()), (Mode::Active, 0));
    let q = c.motor_cmd[0].q;
    // Past it: the last targets are held, the fault is flagged.
    let c = cycle(&mut b, &s, t + ms(100));
    assert_eq!(b.mode(), Mode::Active);
    assert_ne!(b.faults() & BridgeStatus::FAULT_TARGETS_STALE, 0);
    assert_eq!(c.motor_cmd[0].q, q);
    // Past timeout + hold time: damping.
    let after = ((wd.target_timeout + wd.hold_time) * 1000.0) as i64 + 1;
    let c = cycle(&mut b, &s, t + ms(after));
    assert_eq!(b.mode(), Mode::Damping);
    let cfg = file(&[]).bridge;
    for (i, m) in c.motor_cmd.iter().take(29).enumerate() {
        assert_eq!((m.kp, f64::from(m.kd)), (0.0, cfg.damping_kd[i]));
    }
}

#[test]
fn stale_state_damps() {
    let mut b = bridge(&[]);
    let s = lowstate(&[0.0; 29]);
    let t = active(&mut b, &s, 0);
    b.on_targets(0, &targets(&[0], &[0.0], 0), t + ms(40)).expect("targets");
    b.update(t + ms(40));
    assert_eq!(b.mode(), Mode::Active, "state 40 ms old is still fresh");
    b.update(t + ms(60));
    assert_eq!(b.mode(), Mode::Damping);
    assert_ne!(b.faults() & BridgeStatus::FAULT_STATE_STALE, 0);
}

#[test]
fn damping_is_left_only_by_an_explicit_request() {
    let mut b = bridge(&["bridge.auto_activate=true", "bridge.auto_start=true"]);
    let s = lowstate(&crouched());
    cycle(&mut b, &s, 0);
    b.on_request(BridgeRequest::REQUEST_DAMP, "t", 0);
    for k in 1..20 {
        b.on_targets(0, &targets(&[0], &[0.1], 0), ms(k * 20)).expect("targets");
        cycle(&mut b, &s, ms(k * 20));
        assert_eq!(b.mode(), Mode::Damping, "fresh inputs and auto modes do not leave damping");
    }
    b.on_request(BridgeRequest::REQUEST_START, "restart", ms(400));
    assert_eq!(b.mode(), Mode::Ramp);
    let c = cycle(&mut b, &s, ms(400));
    assert!(
        (c.motor_cmd[5].q - crouched()[5]).abs() < 1e-6,
        "the new ramp starts where the robot is"
    );
}

#[test]
fn tilt_beyond_the_limit_damps() {
    let mut b = bridge(&["bridge.tilt_limit=0.5"]);
    let s = lowstate(&[0.0; 29]);
    let t = active(&mut b, &s, 0);
    let mut tilted = lowstate(&[0.0; 29]);
    let a: f32 = 0.6; // rad about x
    tilted.imu_state.quaternion = [(a / 2.0).cos(), (a / 2.0).sin(), 0.0, 0.0];
    tilted.stamp_crc();
    b.on_lowstate(&tilted, t + ms(5)).expect("valid");
    assert_eq!(b.mode(), Mode::Damping);
    assert_ne!(b.faults() & BridgeStatus::FAULT_TILT, 0);
}

#[test]
fn targets_are_clipped_to_the_urdf_and_config_limits() {
    let mut b = bridge(&[]);
    let s = lowstate(&[0.0; 29]);
    let t = active(&mut b, &s, 0);
    // Knee (motor 3) URDF range is about [-0.087, 2.88]: a target of -0.5 is clipped.
    b.on_targets(0, &targets(&[3], &[-0.5], 0), t).expect("targets");
    let c = *b.command(t);
    assert!((c.motor_cmd[3].q + 0.087267).abs() < 1e-4, "knee target {}", c.motor_cmd[3].q);
    let lower: Vec<String> =
        (0..29).map(|i| if i == 3 { "0.1".to_string() } else { "-9".to_string() }).collect();
    let mut tight = bridge(&[&format!("bridge.limits.lower=[{}]", lower.join(","))]);
    let t = active(&mut tight, &s, 0);
    tight.on_targets(0, &targets(&[3], &[0.0], 0), t).expect("targets");
    assert!((tight.command(t).motor_cmd[3].q - 0.1).abs() < 1e-6, "config tightens the URDF");
}

#[test]
fn target_changes_are_rate_limited() {
    let mut b = bridge(&["bridge.max_target_step=0.1", "bridge.torque_error_margin=100"]);
    let s = lowstate(&[0.0; 29]);
    let t = active(&mut b, &s, 0);
    let before = b.command(t).motor_cmd[0].q;
    b.on_targets(0, &targets(&[0], &[1.0], 0), t).expect("targets");
    let mut q = before;
    for k in 1..=5 {
        let c = *b.command(t + k);
        assert!(
            (c.motor_cmd[0].q - q - 0.1).abs() < 1e-6,
            "step {k}: {} after {q}",
            c.motor_cmd[0].q
        );
        q = c.motor_cmd[0].q;
    }
}

#[test]
fn kp_times_error_stays_within_the_torque_limit() {
    let mut b = bridge(&["bridge.max_target_step=10"]);
    let s = lowstate(&[0.0; 29]);
    let t = active(&mut b, &s, 0);
    // Shoulder pitch (motor 15): torque limit 25 N m; kp 50 -> error at most 0.5 rad.
    b.on_targets(0, &targets(&[15], &[2.0], 0), t).expect("targets");
    let c = *b.command(t);
    assert!((c.motor_cmd[15].q - 0.5).abs() < 1e-5, "shoulder target {}", c.motor_cmd[15].q);
}

#[test]
fn malformed_or_non_finite_targets_are_refused_and_counted() {
    let mut b = bridge(&[]);
    let s = lowstate(&[0.0; 29]);
    let t = active(&mut b, &s, 0);
    let good = b.command(t).motor_cmd;
    let mut nan = targets(&[0, 1], &[0.1, f32::NAN], 0);
    assert!(matches!(b.on_targets(0, &nan, t), Err(Reject::NonFinite(_))));
    nan.q[1] = 0.1;
    nan.kd[0] = f32::INFINITY;
    assert!(matches!(b.on_targets(0, &nan, t), Err(Reject::NonFinite(_))));
    assert!(matches!(b.on_targets(0, &targets(&[0, 1], &[0.1], 0), t), Err(Reject::Malformed(_))));
    assert!(matches!(b.on_targets(0, &targets(&[40], &[0.1], 0), t), Err(Reject::Malformed(_))));
    let mut neg = targets(&[0], &[0.1], 0);
    neg.kp[0] = -5.0;
    assert!(matches!(b.on_targets(0, &neg, t), Err(Reject::Malformed(_))));
    assert_eq!(b.counts().targets_rejected, 5);
    let c = b.command(t).motor_cmd;
    assert_eq!(c, good, "refused targets change nothing");
    assert!(c.iter().all(|m| m.q.is_finite() && m.kp.is_finite() && m.kd.is_finite()));
}

#[test]
fn corrupt_lowstate_is_ignored_and_counted() {
    let mut b = bridge(&[]);
    let s = lowstate(&crouched());
    cycle(&mut b, &s, 0);
    let mut bad = lowstate(&[1.0; 29]);
    bad.crc ^= 1;
    assert_eq!(b.on_lowstate(&bad, ms(1)), Err(Reject::Crc));
    let mut nan = lowstate(&[0.0; 29]);
    nan.motor_state[4].dq = f32::NAN;
    nan.stamp_crc();
    assert!(matches!(b.on_lowstate(&nan, ms(2)), Err(Reject::NonFinite(_))));
    assert_eq!((b.counts().lowstate_rejected_crc, b.counts().lowstate_rejected_non_finite), (1, 1));
    let rs = b.robot_state(Default::default()).expect("state");
    assert!((rs.q[0] - crouched()[0]).abs() < 1e-6, "the last good state is kept");
}

#[test]
fn e_stop_and_remote_buttons() {
    let mut b = bridge(&[]);
    let mut s = lowstate(&[0.0; 29]);
    cycle(&mut b, &s, 0);
    let press = |s: &mut LowState, buttons: u16| {
        s.wireless_remote = WirelessRemote { buttons, ..WirelessRemote::default() }.to_raw();
        s.stamp_crc();
    };
    press(&mut s, WirelessRemote::BUTTON_START);
    cycle(&mut b, &s, ms(1));
    assert_eq!(b.mode(), Mode::Ramp, "start on the remote starts the ramp");
    cycle(&mut b, &s, ms(2));
    assert_eq!(b.transitions().len(), 1, "holding the button does not repeat it");
    press(&mut s, 0);
    cycle(&mut b, &s, ms(3));
    press(&mut s, WirelessRemote::BUTTON_SELECT);
    cycle(&mut b, &s, ms(4));
    assert_eq!(b.mode(), Mode::Damping, "select damps");
    press(&mut s, WirelessRemote::BUTTON_L2);
    cycle(&mut b, &s, ms(5));
    press(&mut s, WirelessRemote::BUTTON_L2 | WirelessRemote::BUTTON_B);
    cycle(&mut b, &s, ms(6));
    assert_ne!(b.faults() & BridgeStatus::FAULT_ESTOP, 0, "L2 + B is the e-stop");
    b.on_request(BridgeRequest::REQUEST_ESTOP, "topic", ms(7));
    assert_eq!(b.mode(), Mode::Damping);
}

#[test]
fn lockstep_waits_for_every_awaited_topic_on_control_ticks() {
    let b0 = bridge(&[
        "bridge.lockstep={enabled: true, decimation: 4, first_tick: 0, wait_for: [/rpl/action/lower, /rpl/action/upper], timeout: 1.0}",
    ]);
    let mut b = b0;
    assert!(b.ready_for(5), "not a control tick");
    assert!(!b.ready_for(8));
    b.on_targets(0, &targets(&[0], &[0.0], 8), 0).expect("lower");
    assert!(!b.ready_for(8), "upper still missing");
    b.on_targets(1, &targets(&[20], &[0.0], 4), 0).expect("stale upper");
    assert!(!b.ready_for(8), "targets of an older tick do not count");
    b.on_targets(1, &targets(&[20], &[0.0], 8), 0).expect("upper");
    assert!(b.ready_for(8));
}

#[test]
fn every_transition_is_recorded_with_its_reason() {
    let mut b = bridge(&[]);
    let s = lowstate(&[0.0; 29]);
    active(&mut b, &s, 0);
    b.on_request(BridgeRequest::REQUEST_DAMP, "operator", ms(4000));
    let seen: Vec<(Mode, Mode)> = b.transitions().iter().map(|t| (t.from, t.to)).collect();
    assert_eq!(
        seen,
        [
            (Mode::ZeroTorque, Mode::Ramp),
            (Mode::Ramp, Mode::Hold),
            (Mode::Hold, Mode::Active),
            (Mode::Active, Mode::Damping)
        ]
    );
    assert!(b.transitions()[3].reason.contains("operator"));
    let st = b.status(ms(4500), Default::default());
    assert_eq!(st.state, BridgeStatus::STATE_DAMPING);
    assert!((st.time_in_state - 0.5).abs() < 1e-9);
}
