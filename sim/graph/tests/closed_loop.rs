//! The policies closed-loop with the sim library (no DDS): the robot state goes through LowState
//! and RobotState, the targets through LowCmd, exactly the interfaces the nodes use. The shared
//! reference cases must be reproduced: no fall, pelvis xy within 2 cm of the reference at the end.

mod reference;

use std::path::{Path, PathBuf};

use rpl_msgs::{
    convert::robot_state,
    rpl_msgs::LocomotionCommand,
    std_msgs::Header,
    unitree_hg::{LowCmd, MotorCmd},
};
use rpl_policy::{Policy, action::Target, obs::StepInput};
use rpl_runtime::{config, paths};
use rpl_sim::{Sim, node::SimNodeConfig};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn sim(name: &str) -> Sim {
    let path = repo().join("config/sim").join(name);
    let cfg: SimNodeConfig = config::load(&path, &[]).expect("sim config");
    let model = paths::expand(&cfg.sim.model, path.parent());
    Sim::new(cfg.sim, &model).expect("sim")
}

fn policy(name: &str) -> Policy {
    rpl_policy::load(&repo().join("config/policies").join(name), &[]).expect("policy").1
}

/// Writes policy targets into a LowCmd (the other motors keep what they had).
fn command(cmd: &mut LowCmd, targets: &[Target]) {
    for t in targets {
        cmd.motor_cmd[t.motor] = MotorCmd {
            mode: 1,
            q: t.q as f32,
            dq: 0.0,
            tau: 0.0,
            kp: t.kp as f32,
            kd: t.kd as f32,
            reserve: 0,
        };
    }
    cmd.stamp_crc();
}

struct Outcome {
    /// Pelvis (x, y, z) at each control step.
    pelvis: Vec<[f64; 3]>,
    fell: bool,
}

/// Runs `policy` on `sim` for `steps` control steps; `upper` gives the arm reference at time t.
fn run(
    sim: &mut Sim,
    policy: &mut Policy,
    cmd: &LocomotionCommand,
    steps: usize,
    first_tick: u64,
    hold: LowCmd,
    upper: impl Fn(f64) -> [f32; 29],
) -> Outcome {
    let decimation = u64::from(policy.spec().timing.decimation);
    let mut lowcmd = hold;
    sim.offer(&lowcmd).expect("hold");
    let mut out = Outcome { pelvis: Vec::new(), fell: false };
    let mut k = 0;
    while k < steps {
        let tick = u64::from(sim.lowstate().tick);
        if tick >= first_tick && (tick - first_tick).is_multiple_of(decimation) {
            let b = sim.world().base_state();
            out.pelvis.push(b.position);
            let tilt = 2.0 * (b.orientation[1].powi(2) + b.orientation[2].powi(2)).sqrt().asin();
            out.fell |= b.position[2] < 0.4 || tilt > 1.0;
            let state = robot_state(sim.lowstate(), Header::default());
            let u = upper(k as f64 * policy.spec().timing.control_dt);
            let input = StepInput::new(&state, cmd, &u);
            let targets = policy.step(&input).expect("policy step");
            command(&mut lowcmd, targets);
            sim.offer(&lowcmd).expect("good command");
            k += 1;
        }
        sim.advance();
    }
    out
}

fn reference_csv(path: &Path, x_col: usize) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(path).expect("csv");
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().expect("number")).collect();
            [v[x_col], v[x_col + 1], v[x_col + 2]]
        })
        .collect()
}

fn check(name: &str, got: &Outcome, reference: &[[f64; 3]]) {
    let n = reference.len().min(got.pelvis.len());
    let (a, b) = (got.pelvis[n - 1], reference[n - 1]);
    let dxy = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let travelled = (b[0].powi(2) + b[1].powi(2)).sqrt();
    println!(
        "{name}: {n} control steps, end pelvis {a:?} vs reference {b:?}: |dxy| {dxy:.4} m (reference travelled {travelled:.2} m)"
    );
    assert!(!got.fell, "{name}: fell");
    assert!(dxy < 0.02, "{name}: pelvis {dxy} m from the reference at the end");
}

#[test]
fn falcon_cases_reproduce_the_reference_closed_loop() {
    let dir = paths::assets_dir().join("reference/falcon");
    for (case, mode, vx, arms, steps) in [
        ("ref_falcon_stand", 0u8, 0.0f32, false, 250),
        ("ref_falcon_walk_fwd", 1, 0.5, false, 500),
        ("ref_falcon_walk_bwd", 1, -0.4, false, 500),
        ("ref_falcon_arms_stand", 0, 0.0, true, 500),
    ] {
        let mut s = sim("falcon_g1_29dof.yaml");
        let mut p = policy("falcon_g1_29dof.yaml");
        let cmd = LocomotionCommand { mode, vx, base_height: 0.75, ..LocomotionCommand::default() };
        let mut idle = LowCmd::default();
        idle.stamp_crc();
        let out = run(&mut s, &mut p, &cmd, steps, 0, idle, |t| {
            if arms { reference::falcon_arms(t) } else { [0.0; 29] }
        });
        check(case, &out, &reference_csv(&dir.join(format!("{case}.csv")), 1));
    }
}

#[test]
fn unitree_cases_reproduce_the_reference_closed_loop() {
    let dir = paths::assets_dir().join("reference/unitree_g1_12dof");
    for (file, vx) in [("ref_traj_vx0.5_onnx.csv", 0.5f32), ("ref_traj_vx0.0_onnx.csv", 0.0)] {
        let mut s = sim("unitree_g1_12dof.yaml");
        let mut p = policy("unitree_g1_12dof_lstm.yaml");
        let spec = p.spec().clone();
        // Until its first step the deploy loop holds the default pose with the policy's gains.
        let hold: Vec<Target> = (0..12)
            .map(|m| Target { motor: m, q: spec.default_pos[m], kp: spec.kp[m], kd: spec.kd[m] })
            .collect();
        let mut lowcmd = LowCmd::default();
        command(&mut lowcmd, &hold);
        let cmd = LocomotionCommand { mode: 1, vx, ..LocomotionCommand::default() };
        let reference = reference_csv(&dir.join(file), 2);
        // The trajectory CSV has a row at t = 0 and then one per control step.
        let out = run(
            &mut s,
            &mut p,
            &cmd,
            reference.len() - 1,
            u64::from(spec.timing.first_tick),
            lowcmd,
            |_| [0.0; 29],
        );
        check(file, &out, &reference[1..]);
    }
}
