//! The policy node's core with a real policy: when it acts, what it publishes, stale and bad
//! inputs, the decay of a silent command.

use std::path::{Path, PathBuf};

use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{LocomotionCommand, RobotState, UpperBodyCommand},
    std_msgs::Header,
};
use rpl_policy::node::PolicyNode;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn node(name: &str) -> PolicyNode {
    let (file, policy) =
        rpl_policy::load(&repo().join("config/policies").join(name), &[]).expect("policy");
    PolicyNode::new(policy, file.node.expect("node section"))
}

fn t(s: f64) -> Time {
    Time::from_secs_f64(s)
}

/// A standing robot state at `tick`, stamped `stamp`.
fn state(tick: u32, stamp: f64) -> RobotState {
    let mut s = RobotState { header: Header::new(t(stamp), ""), tick, ..RobotState::default() };
    s.quaternion = [1.0, 0.0, 0.0, 0.0];
    s.projected_gravity = [0.0, 0.0, -1.0];
    (s.q[0], s.q[3], s.q[4], s.q[6], s.q[9], s.q[10]) = (-0.1, 0.3, -0.2, -0.1, 0.3, -0.2);
    s
}

#[test]
fn acts_every_decimation_ticks_and_splits_outputs_by_topic() {
    let mut n = node("falcon_g1_29dof.yaml");
    for tick in 0..12 {
        let out = n.on_state(&state(tick, 1.0), t(1.0)).expect("step");
        match out {
            Some(msgs) => {
                assert_eq!(tick % 4, 0, "acts only on every 4th tick");
                assert_eq!(msgs.len(), 2);
                assert_eq!(msgs[0].joint_indices, (0..15).collect::<Vec<u8>>());
                assert_eq!(msgs[1].joint_indices, (15..29).collect::<Vec<u8>>());
                for m in msgs {
                    assert_eq!((m.state_tick, m.state_stamp), (tick, t(1.0)));
                    assert_eq!(m.source, "falcon_g1_29dof");
                    assert_eq!(
                        (m.q.len(), m.kp.len(), m.kd.len()),
                        (m.joint_indices.len(), m.joint_indices.len(), m.joint_indices.len())
                    );
                    assert!(m.q.iter().all(|q| q.is_finite()));
                }
                assert_eq!(msgs[0].kp[3], 200.0, "the policy's gains travel with the targets");
            }
            None => assert_ne!(tick % 4, 0),
        }
    }
    assert_eq!(n.counts().steps, 3);
}

#[test]
fn unitree_first_acts_at_tick_10() {
    let mut n = node("unitree_g1_12dof_lstm.yaml");
    let acted: Vec<u32> =
        (0..41).filter(|&k| n.on_state(&state(k, 0.0), t(0.0)).expect("ok").is_some()).collect();
    assert_eq!(acted, [10, 20, 30, 40]);
}

#[test]
fn stale_states_produce_nothing() {
    let mut n = node("falcon_g1_29dof.yaml");
    assert!(n.on_state(&state(0, 1.0), t(1.5)).expect("ok").is_none(), "0.5 s old");
    assert_eq!(n.counts().stale_states, 1);
    assert!(n.on_state(&state(4, 1.0), t(1.05)).expect("ok").is_some());
}

#[test]
fn non_finite_states_and_commands_are_refused() {
    let mut n = node("falcon_g1_29dof.yaml");
    let mut s = state(0, 1.0);
    s.dq[5] = f32::NAN;
    assert!(n.on_state(&s, t(1.0)).is_err());
    assert_eq!(n.counts().refused, 1);
    let bad = LocomotionCommand { vx: f32::INFINITY, ..LocomotionCommand::default() };
    assert!(n.on_locomotion(&bad, t(1.0)).is_err());
    let bad = UpperBodyCommand {
        joint_indices: vec![15, 16],
        q: vec![0.1],
        ..UpperBodyCommand::default()
    };
    assert!(n.on_upper_body(&bad).is_err());
    let bad =
        UpperBodyCommand { joint_indices: vec![40], q: vec![0.1], ..UpperBodyCommand::default() };
    assert!(n.on_upper_body(&bad).is_err());
    assert_eq!(n.counts().bad_commands, 3);
    // The good path still works afterwards.
    assert!(n.on_state(&state(4, 1.0), t(1.0)).expect("ok").is_some());
}

#[test]
fn a_silent_command_decays_to_stance_at_zero_velocity() {
    let mut n = node("falcon_g1_29dof.yaml");
    let walk = LocomotionCommand {
        mode: 1,
        vx: 0.6,
        yaw_rate: 0.4,
        base_height: 0.75,
        ..LocomotionCommand::default()
    };
    n.on_locomotion(&walk, t(10.0)).expect("good");
    let (c, decayed) = n.effective_command(t(10.4));
    assert!(!decayed && c.vx == 0.6 && c.mode == 1);
    // 0.5 s timeout, then 1 s linear decay: half way at 11.0 s.
    let (c, decayed) = n.effective_command(t(11.0));
    assert!(decayed && (c.vx - 0.3).abs() < 1e-6 && (c.yaw_rate - 0.2).abs() < 1e-6 && c.mode == 1);
    let (c, _) = n.effective_command(t(11.6));
    assert_eq!((c.mode, c.vx, c.yaw_rate), (0, 0.0, 0.0));
    // A fresh command takes over again.
    n.on_locomotion(&walk, t(12.0)).expect("good");
    assert_eq!(n.effective_command(t(12.1)).0.vx, 0.6);
}

#[test]
fn upper_body_targets_reach_the_residual_arms() {
    let mut n = node("falcon_g1_29dof.yaml");
    let a = n.on_state(&state(0, 0.0), t(0.0)).expect("ok").expect("acts")[1].q.clone();
    let mut m = node("falcon_g1_29dof.yaml");
    let cmd =
        UpperBodyCommand { joint_indices: vec![18], q: vec![0.8], ..UpperBodyCommand::default() };
    m.on_upper_body(&cmd).expect("good");
    let b = m.on_state(&state(0, 0.0), t(0.0)).expect("ok").expect("acts")[1].q.clone();
    // Elbow (motor 18, index 3 of the upper group): target moves by the reference (residual).
    assert!(((b[3] - a[3]) - 0.8).abs() < 0.05, "elbow target {} vs {}", b[3], a[3]);
}

#[test]
fn a_tick_going_back_starts_a_new_episode() {
    let mut n = node("falcon_g1_29dof.yaml");
    let first = n.on_state(&state(0, 0.0), t(0.0)).expect("ok").expect("acts")[0].q.clone();
    n.on_state(&state(4, 0.0), t(0.0)).expect("ok");
    let again = n.on_state(&state(0, 0.0), t(0.0)).expect("ok").expect("acts")[0].q.clone();
    assert_eq!(first, again, "history and last action were reset");
}

#[test]
fn stamped_commands_apply_from_their_time_on_the_state_tick() {
    let (file, policy) = rpl_policy::load(
        &repo().join("config/policies/falcon_g1_29dof.yaml"),
        &["node.command_timing=stamped".into()],
    )
    .expect("policy");
    let mut n = PolicyNode::new(policy, file.node.expect("node"));
    let at = |s: f64, vx: f32| LocomotionCommand {
        header: Header::new(t(s), ""),
        mode: 1,
        vx,
        base_height: 0.75,
        ..LocomotionCommand::default()
    };
    // Published ahead: for t = 0.02 s (tick 4) and t = 0.04 s (tick 8).
    n.on_locomotion(&at(0.02, 0.3), t(0.0)).expect("good");
    n.on_locomotion(&at(0.04, 0.6), t(0.0)).expect("good");
    n.on_locomotion(&at(0.04, 0.6), t(0.0)).expect("a duplicate is harmless");
    assert!(n.commands_cover(8) && !n.commands_cover(12));
    // Tick 0: nothing due yet, the default command.
    n.on_state(&state(0, 0.0), t(0.0)).expect("ok");
    assert_eq!(n.effective_command(n.state_time(0)).0.vx, 0.0);
    // Tick 4 gets the command stamped 0.02 s, tick 8 the one stamped 0.04 s.
    n.on_state(&state(4, 0.0), t(0.0)).expect("ok");
    assert_eq!(n.effective_command(n.state_time(4)).0.vx, 0.3);
    n.on_state(&state(8, 0.0), t(0.0)).expect("ok");
    assert_eq!(n.effective_command(n.state_time(8)).0.vx, 0.6);
    // Silence is measured in state time: 0.5 s + 1 s decay after the last stamp.
    let (c, decayed) = n.effective_command(Time::from_secs_f64(1.04));
    assert!(decayed && (c.vx - 0.3).abs() < 1e-6);
}
