//! Golden tests against the shared reference runs of the original deploy logic.
//!
//! The robot state at each control step comes from the sim replaying the reference's own targets
//! in f64 (which reproduces the reference trajectories to the CSV's precision, see rpl-sim's
//! exactness test), converted through LowState -> RobotState exactly as the stack sees it. From
//! it, every step's observation must equal the logged one (max abs diff < 1e-5) and the action
//! the logged one (< 1e-4).

mod reference;

use std::path::{Path, PathBuf};

use rpl_msgs::{
    convert::robot_state,
    rpl_msgs::{LocomotionCommand, RobotState},
    std_msgs::Header,
};
use rpl_policy::Policy;
use rpl_runtime::{config, paths};
use rpl_sim::{PdTarget, World, node::SimNodeConfig};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn policy(name: &str) -> Policy {
    policy_on(name, "tract")
}

/// The policy of config `name` on `engine` (tract or native).
fn policy_on(name: &str, engine: &str) -> Policy {
    let path = repo().join("config/policies").join(name);
    let (_, p) = rpl_policy::load(&path, &[format!("policy.engine={engine}")]).expect("policy");
    p
}

fn world(sim_config: &str) -> World {
    let path = repo().join("config/sim").join(sim_config);
    let cfg: SimNodeConfig = config::load(&path, &[]).expect("sim config");
    World::new(&cfg.sim, &paths::expand(&cfg.sim.model, path.parent())).expect("world")
}

fn state_of(w: &mut World) -> RobotState {
    let mut ls = rpl_msgs::unitree_hg::LowState::default();
    w.fill_lowstate(&mut ls, 5);
    robot_state(&ls, Header::default())
}

fn npz(path: &Path, key: &str) -> (Vec<u64>, Vec<f64>) {
    let mut a = npyz::npz::NpzArchive::open(path).expect("npz");
    let f = a.by_name(key).expect("read").unwrap_or_else(|| panic!("{key} missing"));
    let shape = f.shape().to_vec();
    let v: Vec<f64> = match f.dtype() {
        npyz::DType::Plain(t) if t.size_field() == 4 => {
            f.into_vec::<f32>().expect("f32").into_iter().map(f64::from).collect()
        }
        _ => f.into_vec::<f64>().expect("f64"),
    };
    (shape, v)
}

/// The upper-body reference of a FALCON case at control time `t` (reference/README.md).
fn arms(case: &str, t: f64) -> [f32; 29] {
    if case.ends_with("arms_stand") { reference::falcon_arms(t) } else { [0.0; 29] }
}

fn command(case: &str) -> LocomotionCommand {
    let (mode, vx) = if case.ends_with("walk_fwd") {
        (1, 0.5)
    } else if case.ends_with("walk_bwd") {
        (1, -0.4)
    } else {
        (0, 0.0)
    };
    LocomotionCommand { mode, vx, base_height: 0.75, ..LocomotionCommand::default() }
}

const FALCON: [(&str, &str); 7] = [
    ("ref_falcon_stand", "falcon_g1_29dof.yaml"),
    ("ref_falcon_walk_fwd", "falcon_g1_29dof.yaml"),
    ("ref_falcon_walk_bwd", "falcon_g1_29dof.yaml"),
    ("ref_falcon_arms_stand", "falcon_g1_29dof.yaml"),
    ("ref_dec_loco_stand", "falcon_dec_loco_g1_29dof.yaml"),
    ("ref_dec_loco_walk_fwd", "falcon_dec_loco_g1_29dof.yaml"),
    ("ref_dec_loco_walk_bwd", "falcon_dec_loco_g1_29dof.yaml"),
];

#[test]
fn falcon_observations_and_actions_match_the_reference_at_every_step() {
    falcon_golden("tract");
}

#[test]
fn falcon_on_the_native_engine_matches_the_reference_at_every_step() {
    falcon_golden("native");
}

fn falcon_golden(engine: &str) {
    let dir = paths::assets_dir().join("reference/falcon");
    for (case, cfg) in FALCON {
        let file = dir.join(format!("{case}_io.npz"));
        let (oshape, obs) = npz(&file, "obs");
        let (ashape, act) = npz(&file, "action");
        let (_, q_target) = npz(&file, "q_target");
        let (steps, n_obs, n_act) = (oshape[0] as usize, oshape[1] as usize, ashape[1] as usize);
        let mut p = policy_on(cfg, engine);
        let mut w = world("falcon_g1_29dof.yaml");
        let kp = p.spec().kp.clone();
        let kd = p.spec().kd.clone();
        let cmd = command(case);
        let (mut worst_obs, mut worst_act, mut worst_target) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..steps {
            let state = state_of(&mut w);
            let upper = arms(case, k as f64 * 0.02);
            let input = rpl_policy::obs::StepInput::new(&state, &cmd, &upper);
            let targets = p.step(&input).expect("step").to_vec();
            let o = p.last_observation(0).expect("observation");
            assert_eq!(o.len(), n_obs);
            for (a, b) in o.iter().zip(&obs[k * n_obs..(k + 1) * n_obs]) {
                worst_obs = worst_obs.max((f64::from(*a) - b).abs());
            }
            for (a, b) in p.action().iter().zip(&act[k * n_act..(k + 1) * n_act]) {
                worst_act = worst_act.max((f64::from(*a) - b).abs());
            }
            for t in &targets {
                worst_target = worst_target.max((t.q - q_target[k * 29 + t.motor]).abs());
            }
            // Advance along the reference itself (its f64 targets).
            let pd: Vec<PdTarget> = (0..29)
                .map(|j| PdTarget {
                    enabled: true,
                    q: q_target[k * 29 + j],
                    dq: 0.0,
                    tau: 0.0,
                    kp: kp[j],
                    kd: kd[j],
                })
                .collect();
            for _ in 0..4 {
                w.step_targets(&pd);
            }
        }
        println!(
            "{engine} {case}: {steps} steps, max |obs| {worst_obs:.1e}, max |action| {worst_act:.1e}, max |target| {worst_target:.1e}"
        );
        assert!(worst_obs < 1e-5, "{case}: observation off by {worst_obs}");
        assert!(worst_act < 1e-4, "{case}: action off by {worst_act}");
        assert!(worst_target < 1e-4, "{case}: target off by {worst_target}");
    }
}

fn csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).expect("csv");
    let mut lines = text.lines();
    let header = lines.next().expect("header").split(',').map(str::to_string).collect();
    let rows = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|x| x.parse().expect("number")).collect())
        .collect();
    (header, rows)
}

/// The unitree LSTM, step by step over the whole 20 s runs:
/// - its observation from the state in the log: the log records the deploy loop's observation,
///   which holds the robot state the loop read (angular velocity, gravity, joint positions and
///   velocities, previous action); rebuilding the observation from that state must give the
///   logged one, which checks term order, scales, offsets, command scaling and the gait phase;
/// - its observation from the sim's own state while the sim replays the logged actions: the log
///   keeps actions to 8 significant digits, so the replay drifts from the logged run after a
///   few seconds (open-loop walking amplifies the 1e-8 rounding); it must match for the first
///   2.5 s;
/// - its action from the logged observation, with the LSTM state carried over the whole run.
///
/// (Closed through its own last action and LSTM state the network amplifies input rounding, so
/// the closed loop is checked separately, by the trajectory.)
#[test]
fn unitree_lstm_observations_and_actions_match_the_reference_at_every_step() {
    let dir = paths::assets_dir().join("reference/unitree_g1_12dof");
    for (file, vx) in [
        ("ref_policy_io_vx0.5_torchscript.csv", 0.5f32),
        ("ref_policy_io_vx0.0_torchscript.csv", 0.0),
    ] {
        let (header, rows) = csv(&dir.join(file));
        let obs0 = header.iter().position(|h| h == "obs0").expect("obs0");
        let act0 = header.iter().position(|h| h == "act0").expect("act0");
        let mut from_log = policy("unitree_g1_12dof_lstm.yaml");
        let mut from_sim = policy("unitree_g1_12dof_lstm.yaml");
        let mut model = policy("unitree_g1_12dof_lstm.yaml");
        let mut w = world("unitree_g1_12dof.yaml");
        let spec = from_log.spec().clone();
        let cmd = LocomotionCommand { mode: 1, vx, ..LocomotionCommand::default() };
        let upper = [0.0f32; 29];
        let pd = |q: &[f64]| -> Vec<PdTarget> {
            (0..12)
                .map(|j| PdTarget {
                    enabled: true,
                    q: q[j],
                    dq: 0.0,
                    tau: 0.0,
                    kp: spec.kp[j],
                    kd: spec.kd[j],
                })
                .collect()
        };
        let diff = |o: &[f32], logged: &[f64]| -> f64 {
            o.iter().zip(logged).map(|(a, b)| (f64::from(*a) - b).abs()).fold(0.0, f64::max)
        };
        // The deploy loop holds the default pose until its first step, at physics step 10.
        let mut targets = pd(&spec.default_pos[..12]);
        let mut previous = [0.0f32; 12];
        let (mut worst_log, mut worst_sim, mut worst_act) = (0.0f64, 0.0f64, 0.0f64);
        for (k, row) in rows.iter().enumerate() {
            let logged = &row[obs0..obs0 + 47];
            // 1. The state as logged.
            let mut s = RobotState::default();
            for i in 0..3 {
                s.gyroscope[i] = (logged[i] / 0.25) as f32;
                s.projected_gravity[i] = logged[3 + i] as f32;
            }
            for j in 0..12 {
                s.q[j] = (logged[9 + j] + spec.default_pos[j]) as f32;
                s.dq[j] = (logged[21 + j] / 0.05) as f32;
                previous[j] = logged[33 + j] as f32;
            }
            from_log.set_last_action(&previous).expect("last action");
            let input = rpl_policy::obs::StepInput::new(&s, &cmd, &upper);
            from_log.step(&input).expect("step");
            worst_log = worst_log.max(diff(from_log.last_observation(0).expect("obs"), logged));
            // 2. The sim's state along the logged actions.
            while w.steps() < row[0] as u64 {
                w.step_targets(&targets);
            }
            let state = state_of(&mut w);
            from_sim.set_last_action(&previous).expect("last action");
            let input = rpl_policy::obs::StepInput::new(&state, &cmd, &upper);
            from_sim.step(&input).expect("step");
            if k < 125 {
                worst_sim = worst_sim.max(diff(from_sim.last_observation(0).expect("obs"), logged));
            }
            // 3. The action from the logged observation.
            let logged_obs: Vec<f32> = logged.iter().map(|&x| x as f32).collect();
            let a = model.infer_observations(&[&logged_obs]).expect("inference");
            worst_act = worst_act.max(diff(a, &row[act0..act0 + 12]));
            let q: Vec<f64> = (0..12).map(|j| 0.25 * row[act0 + j] + spec.default_pos[j]).collect();
            targets = pd(&q);
        }
        println!(
            "{file}: {} steps, max |obs| from the logged state {worst_log:.1e}, from the sim (2.5 s) {worst_sim:.1e}, max |action| {worst_act:.1e}",
            rows.len()
        );
        assert!(rows.len() > 900, "{file}: only {} steps", rows.len());
        assert!(worst_log < 1e-5, "{file}: observation from the logged state off by {worst_log}");
        assert!(worst_sim < 1e-5, "{file}: observation from the sim off by {worst_sim}");
        assert!(worst_act < 1e-4, "{file}: action off by {worst_act}");
    }
}
