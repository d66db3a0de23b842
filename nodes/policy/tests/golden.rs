//! Golden tests against the shared reference runs of the original deploy logic.
//!
//! The robot state at each control step comes from the sim replaying the reference's own targets
//! in f64 (which reproduces the reference trajectories to the CSV's precision, see rpl-sim's
//! exactness test), converted through LowState -> RobotState exactly as the stack sees it. From
//! it, every step's observation must equal the logged one (max abs diff < 1e-5) and the action
//! the logged one (< 1e-4).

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
    let (_, p) = rpl_policy::load(&repo().join("config/policies").join(name), &[]).expect("policy");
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
    let mut r = [0.0f32; 29];
    if case.ends_with("arms_stand") {
        let phi = std::f64::consts::TAU * 0.5 * t;
        let c = (1.0 - phi.cos()) / 2.0;
        r[15] = (0.5 * phi.sin()) as f32;
        r[22] = (-0.5 * phi.sin()) as f32;
        r[16] = (0.3 * c) as f32;
        r[23] = (-0.3 * c) as f32;
        r[18] = (0.8 * c) as f32;
        r[25] = (0.8 * c) as f32;
    }
    r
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
    let dir = paths::assets_dir().join("reference/falcon");
    for (case, cfg) in FALCON {
        let file = dir.join(format!("{case}_io.npz"));
        let (oshape, obs) = npz(&file, "obs");
        let (ashape, act) = npz(&file, "action");
        let (_, q_target) = npz(&file, "q_target");
        let (steps, n_obs, n_act) = (oshape[0] as usize, oshape[1] as usize, ashape[1] as usize);
        let mut p = policy(cfg);
        let mut w = world("falcon_g1_29dof.yaml");
        let kp = p.spec().kp.clone();
        let kd = p.spec().kd.clone();
        let cmd = command(case);
        let (mut worst_obs, mut worst_act, mut worst_target) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..steps {
            let state = state_of(&mut w);
            let upper = arms(case, k as f64 * 0.02);
            let input =
                rpl_policy::obs::StepInput { state: &state, command: &cmd, upper_ref: &upper };
            let targets = p.step(&input, None).expect("step").to_vec();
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
            "{case}: {steps} steps, max |obs| {worst_obs:.1e}, max |action| {worst_act:.1e}, max |target| {worst_target:.1e}"
        );
        assert!(worst_obs < 1e-5, "{case}: observation off by {worst_obs}");
        assert!(worst_act < 1e-4, "{case}: action off by {worst_act}");
        assert!(worst_target < 1e-4, "{case}: target off by {worst_target}");
    }
}
