//! RPL's released policies as the shipped configs describe them (config/policies/rpl_*.yaml),
//! run on the stand-in models of the same interface (fixtures/make_rpl.py): the model inputs
//! laid out as the contract's §3.3 says, index by index; the depth push every 5 steps; the stand
//! gate; the height scan's offset and clip; and the node's stale-perception stop.

mod common;

use std::path::{Path, PathBuf};

use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{
        BridgeRequest, BridgeStatus, DepthObservation, HeightScan, LocomotionCommand, RobotState,
    },
    std_msgs::Header,
};
use rpl_policy::{Policy, PolicyFile, node::PolicyNode, obs::StepInput};
use rpl_runtime::config;

const TEACHERS: [&str; 4] = ["stairs_up", "stairs_down", "slopes", "stepping_stones_columns"];
const DEFAULT: [f32; 29] = {
    let mut d = [0.0; 29];
    (d[0], d[3], d[4], d[6], d[9], d[10]) = (-0.1, 0.3, -0.2, -0.1, 0.3, -0.2);
    d
};

fn config_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/policies").join(name)
}

fn file(name: &str, model: &Path) -> PolicyFile {
    let set = format!("policy.model={}", model.display());
    config::load(&config_path(name), &[set]).expect("config")
}

fn load(name: &str, model: &Path) -> Policy {
    let f = file(name, model);
    rpl_policy::build(&f.policy, None).expect("policy")
}

fn state(k: usize) -> RobotState {
    let mut s = RobotState {
        tick: 4 * k as u32,
        quaternion: [0.99, 0.05, -0.08, 0.02],
        gyroscope: [0.4, -0.2, 0.1 + k as f32],
        ..RobotState::default()
    };
    for (m, d) in DEFAULT.iter().enumerate() {
        s.q[m] = d + 0.01 * m as f32 + 0.001 * k as f32;
        s.dq[m] = 0.5 - 0.03 * m as f32;
    }
    s.projected_gravity = rpl_msgs::convert::projected_gravity(s.quaternion);
    s
}

fn walk(vx: f32) -> LocomotionCommand {
    LocomotionCommand {
        mode: LocomotionCommand::MODE_WALK,
        vx,
        vy: -0.1,
        yaw_rate: 0.3,
        base_height: 0.75,
        waist_yaw: 0.05,
        waist_roll: 0.0,
        waist_pitch: -0.1,
        ..LocomotionCommand::default()
    }
}

fn depth(seed: f32, stamp: f64) -> DepthObservation {
    DepthObservation {
        header: Header::new(Time::from_secs_f64(stamp), ""),
        camera_names: vec!["front".into(), "back".into()],
        dfsv_scales: vec![1.0, 1.0],
        height: 27,
        width: 48,
        near: 0.1,
        far: 2.0,
        data: (0..2592).map(|i| ((i as f32 * 0.37 + seed).sin() * 0.5).clamp(-0.5, 0.5)).collect(),
        ..DepthObservation::default()
    }
}

#[test]
fn the_shipped_rpl_configs_are_valid() {
    for name in std::iter::once("rpl_student.yaml".to_string())
        .chain(TEACHERS.iter().map(|t| format!("rpl_teacher_{t}.yaml")))
    {
        let f: PolicyFile = config::load(&config_path(&name), &[]).expect(&name);
        assert!(f.policy.model.starts_with("{models}/"), "{name}: weights come from RPL_MODELS");
        let (groups, per_input) = f.policy.resolve_groups();
        let names: Vec<&str> = groups.iter().map(|g| g.name.as_str()).collect();
        assert!(names.contains(&"actor_obs"), "{name}: {names:?}");
        assert_eq!(per_input.len(), 2);
    }
}

#[test]
fn the_student_sees_its_inputs_where_the_contract_puts_them() {
    let Some(model) = common::rpl_fixture(common::RPL_STUDENT) else { return };
    let mut p = load("rpl_student.yaml", &model);
    let upper = DEFAULT;
    let cmd = walk(0.4);
    let mut previous_action = vec![0.0f32; 29];
    for k in 0..11 {
        let s = state(k);
        // A new depth observation every step: only every 5th is pushed.
        let d = depth(k as f32, k as f64 * 0.02);
        let input = StepInput { depth: Some(&d), ..StepInput::new(&s, &cmd, &upper) };
        p.step(&input).expect("step");
        let lower = p.last_input(0).expect("lower").to_vec();
        let up = p.last_input(1).expect("upper").to_vec();
        assert_eq!(lower.len(), 5761);
        assert_eq!(&lower[..575], &up[..], "actor_obs_upper_body = actor_obs_lower_body[0:575]");
        // The newest actor frame (k = 4 of 5) at [460, 575), terms in sorted order.
        let f = &lower[460..575];
        assert_eq!(&f[0..29], &previous_action[..], "actions: the last clipped output");
        for i in 0..3 {
            assert_eq!(f[29 + i], (f64::from(s.gyroscope[i]) * 0.25) as f32, "base_ang_vel");
        }
        assert_eq!(f[32], 0.3, "command_ang_vel");
        assert_eq!(f[33], 1.5, "command_base_height x 2");
        assert_eq!((f[34], f[35]), (0.4, -0.1), "command_lin_vel");
        assert_eq!(f[36], 1.0, "command_stand: walking");
        assert_eq!(&f[37..40], &[0.05, 0.0, -0.1], "waist yaw, roll, pitch");
        for m in 0..29 {
            let rel = (f64::from(s.q[m]) - p.spec().default_pos[m]) as f32;
            assert_eq!(f[40 + m], rel, "dof_pos {m} relative to the stand pose");
            assert_eq!(f[69 + m], (f64::from(s.dq[m]) * 0.05) as f32, "dof_vel {m}");
        }
        let [w, x, y, z] = s.quaternion.map(f64::from);
        let g = [
            2.0 * w * y - 2.0 * x * z,
            -2.0 * w * x - 2.0 * y * z,
            -(2.0 * w * w - 1.0) - 2.0 * z * z,
        ];
        assert_eq!(&f[98..101], &g.map(|v| v as f32), "projected gravity from the quaternion");
        assert!(f[101..115].iter().all(|v| *v == 0.0), "ref_upper_dof_pos: the stand arms");
        // The older frames shift by one each step, zeros before the start.
        if k == 0 {
            assert!(lower[..460].iter().all(|v| *v == 0.0), "zero-filled history");
        }
        // Depth: [older | newer], each [front 27x48 | back 27x48]; pushed at steps 0, 5, 10.
        let pushed = |j: usize| depth(j as f32, 0.0).data;
        let (older, newer) = match k {
            0..=4 => (None, pushed(0)),
            5..=9 => (Some(pushed(0)), pushed(5)),
            _ => (Some(pushed(5)), pushed(10)),
        };
        let px = |f: usize, cam: usize, r: usize, c: usize| {
            lower[575 + 2592 * f + 1296 * cam + 48 * r + c]
        };
        for (cam, r, c) in [(0, 0, 0), (0, 13, 20), (1, 26, 47), (1, 3, 7)] {
            let i = 1296 * cam + 48 * r + c;
            assert_eq!(
                px(1, cam, r, c),
                newer[i],
                "step {k}: newer frame, camera {cam} ({r}, {c})"
            );
            assert_eq!(
                px(0, cam, r, c),
                older.as_ref().map_or(0.0, |o| o[i]),
                "step {k}: older frame"
            );
        }
        assert_eq!(&lower[5759..5761], &[0.4, -0.1], "command_lin_vel_obs: DFSV's input");
        previous_action = p.action().to_vec();
        assert!(previous_action.iter().all(|a| a.is_finite() && a.abs() <= 100.0));
    }
    // Targets: 0.25 clip(a) + stand pose for every joint, not clipped to the joint limits.
    let t = p.targets();
    assert_eq!(t.len(), 29);
    for (i, tg) in t.iter().enumerate() {
        let want = 0.25 * f64::from(p.action()[i]) + p.spec().default_pos[i];
        assert!((tg.q - want).abs() < 1e-6, "target {i}: {} vs {want}", tg.q);
    }
    assert_eq!((t[3].kp, t[3].kd, t[12].kp, t[20].kd), (150.0, 4.0, 200.0, 1.0), "released gains");
}

#[test]
fn a_stance_command_has_no_velocity_for_the_student() {
    let Some(model) = common::rpl_fixture(common::RPL_STUDENT) else { return };
    let mut p = load("rpl_student.yaml", &model);
    let s = state(0);
    let cmd = LocomotionCommand { mode: LocomotionCommand::MODE_STANCE, ..walk(0.7) };
    let d = depth(0.0, 0.0);
    p.step(&StepInput { depth: Some(&d), ..StepInput::new(&s, &cmd, &DEFAULT) }).expect("step");
    let lower = p.last_input(0).expect("lower");
    assert_eq!(&lower[460 + 32..460 + 37], &[0.0, 1.5, 0.0, 0.0, 0.0], "gated by stand");
    assert_eq!(&lower[5759..5761], &[0.0, 0.0], "so DFSV sees zero velocity");
}

#[test]
fn the_student_reads_zeros_before_the_first_depth_and_refuses_a_wrong_one() {
    let Some(model) = common::rpl_fixture(common::RPL_STUDENT) else { return };
    let mut p = load("rpl_student.yaml", &model);
    let s = state(0);
    let cmd = walk(0.5);
    p.step(&StepInput::new(&s, &cmd, &DEFAULT)).expect("no depth yet: zeros, as released");
    assert!(p.last_input(0).expect("lower")[575..5759].iter().all(|v| *v == 0.0));
    let mut swapped = depth(1.0, 0.0);
    swapped.camera_names.reverse();
    let e = p.step(&StepInput { depth: Some(&swapped), ..StepInput::new(&s, &cmd, &DEFAULT) });
    assert!(e.is_err_and(|e| e.to_string().contains("[\"back\", \"front\"]")), "camera order");
    let mut nan = depth(1.0, 0.0);
    nan.data[7] = f32::NAN;
    let e = p.step(&StepInput { depth: Some(&nan), ..StepInput::new(&s, &cmd, &DEFAULT) });
    assert!(e.is_err_and(|e| e.to_string().contains("data[7]")));
}

/// A scan at pelvis height `pz` with the terrain height of each point.
fn scan(pz: f64, terrain: impl Fn(usize, usize) -> f64) -> HeightScan {
    let x: Vec<f32> = (0..16).map(|i| (-0.8 + 1.6 * i as f64 / 15.0) as f32).collect();
    let y: Vec<f32> = (0..10).map(|i| (-0.5 + i as f64 / 9.0) as f32).collect();
    let terrain_z = (0..160).map(|i| terrain(i / 10, i % 10)).collect();
    HeightScan { x, y, pelvis_z: pz, terrain_z, ..HeightScan::default() }
}

#[test]
fn a_teacher_reads_the_height_scan_offset_and_clipped() {
    let Some(model) = common::rpl_fixture(common::RPL_TEACHER) else { return };
    for t in TEACHERS {
        let mut p = load(&format!("rpl_teacher_{t}.yaml"), &model);
        let pz = 0.7913;
        let h = scan(pz, |ix, iy| match (ix, iy) {
            (0, 0) => f64::NEG_INFINITY,
            (15, 9) => pz - 0.05,
            _ => 0.013 * (ix as f64 - iy as f64),
        });
        let s = state(0);
        let cmd = walk(0.5);
        p.step(&StepInput { height_scan: Some(&h), ..StepInput::new(&s, &cmd, &DEFAULT) })
            .expect("step");
        let lower = p.last_input(0).expect("lower");
        assert_eq!(lower.len(), 735);
        assert_eq!(lower[575], 0.5, "no terrain under the point reads +0.5");
        assert_eq!(lower[575 + 159], -0.5, "0.05 - 0.7 clips to -0.5");
        let (ix, iy) = (7, 2);
        // The released order: pelvis_z - 0.7 - terrain_z, in f64, rounded once.
        let want = ((pz - 0.7 - h.terrain_z[10 * ix + iy]).clamp(-0.5, 0.5)) as f32;
        assert_eq!(lower[575 + 10 * ix + iy].to_bits(), want.to_bits(), "x-major: 10 ix + iy");
        assert_eq!(&lower[..575], p.last_input(1).expect("upper"), "{t}");
        let mut bad = h.clone();
        bad.terrain_z[4] = f64::NAN;
        let e =
            p.step(&StepInput { height_scan: Some(&bad), ..StepInput::new(&s, &cmd, &DEFAULT) });
        assert!(e.is_err_and(|e| e.to_string().contains("terrain_z[4]")), "NaN refused");
    }
}

fn node(name: &str, model: &Path) -> PolicyNode {
    let f = file(name, model);
    let node_cfg = f.node.clone().expect("node section");
    PolicyNode::new(rpl_policy::build(&f.policy, None).expect("policy"), node_cfg)
}

fn at(t: f64) -> Time {
    Time::from_secs_f64(t)
}

#[test]
fn stale_depth_withholds_the_targets_and_damps_an_active_bridge() {
    let Some(model) = common::rpl_fixture(common::RPL_STUDENT) else { return };
    let mut n = node("rpl_student.yaml", &model);
    n.on_locomotion(&walk(0.5), at(0.0)).expect("command");
    let state_at = |n: &mut PolicyNode, k: usize| {
        let t = k as f64 * 0.02;
        let s = RobotState { header: Header::new(at(t), ""), ..state(k) };
        n.on_state(&s, at(t)).expect("state").is_some()
    };
    // Before any depth: zeros, targets published until perception_timeout.stop (0.5 s) passes.
    assert!(state_at(&mut n, 0));
    assert!(state_at(&mut n, 25), "0.5 s after the first state: not yet stale");
    assert!(!state_at(&mut n, 26), "0.52 s without depth: stale");
    assert_eq!(n.take_bridge_request(), None, "the bridge is not applying targets: no damping");
    n.on_depth(depth(0.0, 0.52));
    assert!(state_at(&mut n, 27), "fresh depth: targets again");
    let active = BridgeStatus { state: BridgeStatus::STATE_ACTIVE, ..BridgeStatus::default() };
    n.on_bridge_status(&active);
    for k in 28..=51 {
        assert!(state_at(&mut n, k), "step {k}: depth at most 0.5 s old");
    }
    assert!(!state_at(&mut n, 52), "1.04 s: the depth stopped 0.52 s ago");
    let r = n.take_bridge_request().expect("damping requested");
    assert_eq!(r.request, BridgeRequest::REQUEST_DAMP);
    assert!(r.reason.contains("perception stale"), "{}", r.reason);
    assert!(!state_at(&mut n, 53));
    assert_eq!(n.take_bridge_request(), None, "repeated at most every 0.5 s");
    for k in 54..=78 {
        state_at(&mut n, k);
    }
    assert!(n.take_bridge_request().is_some(), "and repeated while it lasts");
    let c = n.counts();
    assert_eq!(c.damping_requests, 2);
    assert_eq!(c.stale_perception, 1 + 27, "every withheld step is counted");
    assert_eq!(c.steps, 55, "the network ran on every acting state (a warm history)");
}

#[test]
fn in_lockstep_a_state_waits_for_the_last_capture_it_should_see() {
    let Some(model) = common::rpl_fixture(common::RPL_STUDENT) else { return };
    let f = file("rpl_student.yaml", &model);
    let mut cfg = f.node.clone().expect("node");
    cfg.lockstep.perception = Some(rpl_policy::node::PerceptionWait { period: 0.1, latency: 0.0 });
    let mut n = PolicyNode::new(rpl_policy::build(&f.policy, None).expect("policy"), cfg);
    assert!(!n.perception_covers(0), "tick 0 (t = 0) needs the capture of t = 0");
    n.on_depth(depth(0.0, 0.0));
    assert!(n.perception_covers(0));
    assert!(n.perception_covers(19), "t = 0.095 s still sees the capture of 0");
    assert!(!n.perception_covers(20), "t = 0.1 s needs the capture of 0.1");
    n.on_depth(depth(1.0, 0.1));
    assert!(n.perception_covers(20) && n.perception_covers(39) && !n.perception_covers(40));
}

#[test]
fn the_upper_body_node_computes_the_arms_as_the_whole_model_does() {
    let Some(model) = common::rpl_fixture(common::RPL_STUDENT) else { return };
    let mut whole = load("rpl_student.yaml", &model);
    let mut upper = load("rpl_student_upper.yaml", &model);
    assert_eq!(
        upper.spec().inputs.len(),
        1,
        "no depth input: the engine plans the upper head only"
    );
    let cmd = walk(0.5);
    for k in 0..12 {
        let s = state(k);
        let d = depth(k as f32, k as f64 * 0.02);
        whole
            .step(&StepInput { depth: Some(&d), ..StepInput::new(&s, &cmd, &DEFAULT) })
            .expect("whole");
        upper.step(&StepInput::new(&s, &cmd, &DEFAULT)).expect("upper");
        assert_eq!(upper.last_input(0), whole.last_input(1), "step {k}: the same actor_obs");
        assert_eq!(upper.action(), &whole.action()[15..29], "step {k}: the same arm actions");
        let (t_upper, t_whole) = (upper.targets(), whole.targets());
        assert_eq!(t_upper.len(), 14);
        assert_eq!(t_upper, &t_whole[15..29], "step {k}: the same arm targets");
        // The locomotion node's PolicyOutput: its legs' and waist's actions.
        let motors: Vec<u8> = (0..15).collect();
        upper.set_peer_action(&motors, &whole.action()[..15]).expect("peer action");
    }
    assert!(
        upper.set_peer_action(&[3], &[f32::NAN]).is_err(),
        "a non-finite peer action is refused"
    );
    assert!(upper.set_peer_action(&[30], &[0.0]).is_err(), "and a motor out of range");
}

#[test]
fn the_upper_body_node_observes_the_peers_previous_step_even_when_its_current_one_came_first() {
    let Some(model) = common::rpl_fixture(common::RPL_STUDENT) else { return };
    let mut n = node("rpl_student_upper.yaml", &model);
    let out = |tick: u32, v: f32| rpl_msgs::rpl_msgs::PolicyOutput {
        state_tick: tick,
        joint_indices: (0..15).collect(),
        action: vec![v; 15],
        ..Default::default()
    };
    let at_tick = |n: &mut PolicyNode, k: usize| {
        let t = k as f64 * 0.02;
        let s = RobotState { header: Header::new(at(t), ""), ..state(k) };
        n.on_state(&s, at(t)).expect("state");
        // The newest frame's `actions` term, legs' part.
        n.policy().last_input(0).expect("input")[460..475].to_vec()
    };
    n.on_peer_action(out(0, 1.0)).expect("peer");
    assert_eq!(at_tick(&mut n, 0), vec![0.0; 15], "tick 0: nothing before it");
    n.on_peer_action(out(4, 2.0)).expect("peer");
    assert_eq!(at_tick(&mut n, 1), vec![1.0; 15], "tick 4 sees the output of tick 0 only");
    n.on_peer_action(out(8, 3.0)).expect("peer");
    n.on_peer_action(out(12, 4.0)).expect("peer");
    assert_eq!(at_tick(&mut n, 3), vec![3.0; 15], "tick 12: the latest before it (tick 8)");
    let bad = rpl_msgs::rpl_msgs::PolicyOutput { action: vec![f32::NAN; 15], ..out(16, 0.0) };
    assert!(n.on_peer_action(bad).is_err());
    assert_eq!(n.counts().bad_peer_actions, 1);
}
