//! The sim's world beyond the flat reference scene: determinism with randomization and terrain,
//! bad commands never reaching the physics, terrain collisions, IMU fields, the 12-DoF model.

mod common;

use common::{falcon_gains, pd_command, sim_config};
use proptest::prelude::*;
use rpl_msgs::unitree_hg::{LowCmd, LowState};
use rpl_sim::Sim;

const DEFAULT_POSE: [f64; 29] = {
    let mut q = [0.0; 29];
    q[0] = -0.1;
    q[3] = 0.3;
    q[4] = -0.2;
    q[6] = -0.1;
    q[9] = 0.3;
    q[10] = -0.2;
    q
};

fn hold_pose() -> LowCmd {
    let (kp, kd) = falcon_gains();
    pd_command(&DEFAULT_POSE, &kp, &kd)
}

fn falcon(overrides: &[&str]) -> Sim {
    let (cfg, model) = sim_config("falcon_g1_29dof.yaml", overrides);
    Sim::new(cfg.sim, &model).expect("sim")
}

fn run(sim: &mut Sim, steps: usize, cmd: &LowCmd) -> Vec<LowState> {
    sim.offer(cmd).expect("good command");
    (0..steps)
        .map(|_| {
            sim.advance();
            *sim.lowstate()
        })
        .collect()
}

const RANDOMIZED: &[&str] = &[
    "sim.randomization={enabled: true, seed: 7, friction: [0.5, 1.25], link_mass_scale: [0.9, 1.2], \
     base_mass_add: [-1, 3], base_com_offset: [[-0.025, 0.025], [-0.05, 0.05], [-0.05, 0.05]], \
     control_delay: [0.0, 0.02], hand_force_z: [0, 20]}",
    "sim.terrain={family: stairs_up, level: 0.6, seed: 3}",
];

#[test]
fn same_seed_gives_bit_identical_lowstate_streams() {
    let cmd = hold_pose();
    let mut a = falcon(RANDOMIZED);
    let mut b = falcon(RANDOMIZED);
    for episode in 0..3 {
        a.start_episode(episode);
        b.start_episode(episode);
        assert_eq!(a.world().sample(), b.world().sample());
        let (sa, sb) = (run(&mut a, 150, &cmd), run(&mut b, 150, &cmd));
        assert!(sa == sb, "episode {episode}: streams differ");
    }
    // Different episodes draw different robots, and the draw changes the motion.
    a.start_episode(0);
    let first = run(&mut a, 150, &cmd);
    a.start_episode(1);
    assert_ne!(first, run(&mut a, 150, &cmd));
    let mut nominal = falcon(&["sim.terrain={family: stairs_up, level: 0.6, seed: 3}"]);
    assert_ne!(first, run(&mut nominal, 150, &cmd), "randomization must change the dynamics");
}

#[test]
fn randomization_draws_stay_in_the_paper_ranges() {
    let mut s = falcon(RANDOMIZED);
    for ep in 0..20 {
        s.start_episode(ep);
        let d = s.world().sample();
        let f = d.friction.expect("friction");
        assert!((0.5..1.25).contains(&f));
        assert!(d.link_mass_scale.as_ref().expect("mass").iter().all(|k| (0.9..1.2).contains(k)));
        assert!((-1.0..3.0).contains(&d.base_mass_add));
        assert!(d.base_com_offset[0].abs() <= 0.025 && d.base_com_offset[2].abs() <= 0.05);
        assert!(d.delay_steps <= 4, "20 ms at 5 ms steps");
        assert!((0.0..20.0).contains(&d.hand_force_z));
    }
}

#[test]
fn control_delay_postpones_commands() {
    let cmd = hold_pose();
    let mut delayed =
        falcon(&["sim.randomization={enabled: true, seed: 1, control_delay: [0.015, 0.015]}"]);
    assert_eq!(delayed.world().sample().delay_steps, 3);
    let states = run(&mut delayed, 5, &cmd);
    // Motors get no torque until the command is due, three steps after it arrived.
    for s in &states[..2] {
        assert!(s.motor_state[3].tau_est == 0.0, "tick {}", s.tick);
    }
    assert!(states[3].motor_state[3].tau_est != 0.0);
}

fn mangle(mut c: LowCmd, field: usize, motor: usize, value: f32, fix_crc: bool) -> LowCmd {
    let m = &mut c.motor_cmd[motor % 35];
    match field % 6 {
        0 => m.q = value,
        1 => m.dq = value,
        2 => m.tau = value,
        3 => m.kp = value,
        4 => m.kd = value,
        _ => m.mode = value.to_bits() as u8,
    }
    if fix_crc {
        c.stamp_crc();
    }
    c
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    /// Frames with a bad CRC or a non-finite field never change what the physics does.
    #[test]
    fn bad_frames_never_reach_the_physics(
        bad in proptest::collection::vec((any::<usize>(), any::<usize>(), prop_oneof![
            Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY), any::<f32>()
        ], any::<bool>(), any::<u32>()), 1..8)
    ) {
        let good = hold_pose();
        let mut clean = falcon(&[]);
        let mut attacked = falcon(&[]);
        clean.offer(&good).expect("good");
        attacked.offer(&good).expect("good");
        for (i, (field, motor, value, fix_crc, crc)) in bad.into_iter().enumerate() {
            let mut frame = mangle(good, field, motor, value, fix_crc);
            let harmful = frame.crc_ok() && field % 6 < 5 && !value.is_finite();
            if !fix_crc && frame.crc_ok() {
                frame.crc = crc ^ 1 ^ frame.crc.rotate_left(1); // make the CRC wrong
                if frame.crc_ok() { frame.crc ^= 1; }
            }
            let accepted = attacked.offer(&frame).is_ok();
            prop_assert!(!(accepted && harmful), "a non-finite frame was accepted");
            if accepted {
                // A valid finite frame is a real command: give the clean run the same one.
                clean.offer(&frame).expect("same frame");
            }
            for _ in 0..(i % 3 + 1) {
                clean.advance();
                attacked.advance();
            }
            prop_assert_eq!(clean.lowstate(), attacked.lowstate());
            prop_assert!(attacked.lowstate().check_finite(35).is_ok());
        }
    }
}

#[test]
fn terrain_replaces_the_floor_and_is_collided_with() {
    // On the stepping-stones tile the start platform holds the robot up ...
    let cmd = hold_pose();
    let mut on_platform = falcon(&["sim.terrain={family: stepping_stones, level: 0.5}"]);
    // (The PD hold without a policy keeps the robot up for a fraction of a second.)
    run(&mut on_platform, 60, &cmd);
    let z = on_platform.world().base_state().position[2];
    assert!(z > 0.6, "standing on the platform: pelvis z {z}");
    // ... but started over the pit, between four stones, it drops below the scene's own floor
    // (z = 0) and is caught by the pit floor at z = -1.
    let mut over_pit = falcon(&[
        "sim.terrain={family: stepping_stones, level: 1.0}",
        "sim.initial.base_pos=[1.425, 0.475, 0.7842021823953048]",
    ]);
    over_pit.offer(&cmd).expect("good");
    let mut lowest = f64::INFINITY;
    for _ in 0..300 {
        over_pit.advance();
        lowest = lowest.min(over_pit.world().base_state().position[2]);
    }
    assert!(
        lowest < -0.2,
        "the floor plane must be disabled under a terrain: lowest pelvis z {lowest}"
    );
    assert!(lowest > -1.0, "the pit floor at -1 m must stop it: lowest pelvis z {lowest}");
}

#[test]
fn robot_spawns_on_the_terrain_surface() {
    let cmd = hold_pose();
    for spec in
        ["{family: stairs_down, level: 1.0}", "{family: slope_up, level: 0.5}", "{family: course}"]
    {
        let mut s = falcon(&[&format!("sim.terrain={spec}")]);
        let ground = s.world().terrain().expect("terrain").spawn[2];
        run(&mut s, 100, &cmd);
        let z = s.world().base_state().position[2] - ground;
        assert!((0.6..0.85).contains(&z), "{spec}: pelvis {z} m above the ground");
    }
}

#[test]
fn accelerometer_reads_specific_force() {
    let cmd = hold_pose();
    // In free fall (dropped from 3 m) the accelerometer reads about zero ...
    let mut falling = falcon(&["sim.initial.base_pos=[0.0, 0.0, 3.0]"]);
    let a = run(&mut falling, 20, &cmd).last().expect("state").imu_state.accelerometer;
    let norm = |a: [f32; 3]| a.iter().map(|x| x * x).sum::<f32>().sqrt();
    assert!(norm(a) < 0.2, "free fall: {a:?}");
    // ... and at rest (fallen over and still, after 6 s) it reads g against gravity.
    let mut resting = falcon(&[]);
    let s = *run(&mut resting, 1200, &cmd).last().expect("state");
    let a = s.imu_state.accelerometer;
    assert!((norm(a) - 9.81).abs() < 0.3, "at rest: {a:?}");
    // Pointing up: the body-frame reading rotated to the world frame is +z.
    let q = s.imu_state.quaternion.map(f64::from);
    let up = rpl_sim::imu::rotate(q, a.map(f64::from));
    assert!(up[2] > 9.5, "world-frame specific force {up:?}");
}

#[test]
fn lowstate_fields_come_from_the_physics() {
    let cmd = hold_pose();
    let mut s = falcon(&[]);
    run(&mut s, 40, &cmd);
    let ls = *s.lowstate();
    assert!(ls.crc_ok());
    assert_eq!((ls.mode_machine, ls.tick), (5, 40));
    let b = s.world().base_state();
    assert_eq!(ls.imu_state.quaternion, b.orientation.map(|x| x as f32));
    assert_eq!(ls.imu_state.gyroscope, b.angular_velocity.map(|x| x as f32));
    let rpy = rpl_sim::imu::rpy(b.orientation);
    assert_eq!(ls.imu_state.rpy, rpy.map(|x| x as f32));
    let q29 = s.world().joint_positions();
    for (i, m) in ls.motor_state.iter().enumerate() {
        if i < 29 {
            assert_eq!(m.q, q29[i] as f32);
            assert_eq!(m.mode, 1);
        } else {
            assert_eq!((m.q, m.tau_est, m.mode), (0.0, 0.0, 0), "unused motor slot {i}");
        }
    }
    // tau_est is the torque the motor law applied, within the motor's limit.
    for (m, (lo, hi)) in ls.motor_state.iter().zip(s.world().torque_limits()) {
        assert!(f64::from(m.tau_est) >= lo - 1e-3 && f64::from(m.tau_est) <= hi + 1e-3);
    }
}

#[test]
fn unitree_12dof_model_runs_with_its_own_motor_map() {
    let (cfg, model) = sim_config("unitree_g1_12dof.yaml", &[]);
    let mut s = Sim::new(cfg.sim, &model).expect("sim");
    assert_eq!(s.world().motor_count(), 12);
    let kp = [100.0, 100.0, 100.0, 150.0, 40.0, 40.0, 100.0, 100.0, 100.0, 150.0, 40.0, 40.0];
    let kd = [2.0, 2.0, 2.0, 4.0, 2.0, 2.0, 2.0, 2.0, 2.0, 4.0, 2.0, 2.0];
    let cmd = pd_command(&DEFAULT_POSE[..12], &kp, &kd);
    let states = run(&mut s, 500, &cmd);
    let last = states.last().expect("states");
    assert!(last.motor_state[12..].iter().all(|m| m.q == 0.0 && m.mode == 0));
    assert!((last.motor_state[3].q - 0.3).abs() < 0.1, "knee near its target");
    assert!(s.world().base_state().position[2] > 0.6, "standing");
}

#[test]
fn a_foot_on_a_platforms_border_is_a_foot_edge_contact_and_one_on_its_middle_is_not() {
    let cmd = hold_pose();
    // The stepping-stones tile's start platform (a 2 m square at the centre): the robot held
    // in its pose at the centre touches no edge ...
    let mut middle = falcon(&["sim.terrain={family: stepping_stones, level: 0.5}"]);
    run(&mut middle, 60, &cmd);
    assert_eq!(middle.world().edge_contacts(), (0, 0));
    // ... started with its feet (0.12 m either side of the pelvis) on the platform's left
    // border (y = +1), the left foot lands on the edge: one touchdown, on it for a while.
    let mut border = falcon(&[
        "sim.terrain={family: stepping_stones, level: 0.5}",
        "sim.initial.base_pos=[0.0, 0.88, 0.7842021823953048]",
    ]);
    run(&mut border, 60, &cmd);
    let (touchdowns, steps) = border.world().edge_contacts();
    assert!(touchdowns >= 1 && steps > 10, "{touchdowns} touchdowns, {steps} steps");
    // A margin that is not a distance, and a foot the model does not have, name their keys.
    let path = common::repo().join("config/sim/falcon_g1_29dof.yaml");
    let e = rpl_runtime::config::load::<rpl_sim::node::SimNodeConfig>(
        &path,
        &["sim.edge_margin=-0.01".to_string()],
    )
    .expect_err("a negative margin")
    .to_string();
    assert!(e.contains("edge_margin"), "{e}");
    let (cfg, model) =
        sim_config("falcon_g1_29dof.yaml", &["sim.feet=[left_ankle_roll_link, left_toe_link]"]);
    let e = Sim::new(cfg.sim, &model).err().expect("no such body").to_string();
    assert!(e.contains("feet[1]") && e.contains("left_toe_link"), "{e}");
}
