//! Test helpers: the project's sim configs, the shared reference rollouts, FALCON's gains.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use rpl_msgs::unitree_hg::{LowCmd, MotorCmd};
use rpl_runtime::{config, paths};
use rpl_sim::node::SimNodeConfig;

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A config file of `config/sim`, with `overrides` (`key=value`).
pub fn sim_config(name: &str, overrides: &[&str]) -> (SimNodeConfig, PathBuf) {
    let path = repo().join("config/sim").join(name);
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let cfg: SimNodeConfig = config::load(&path, &o).expect("sim config");
    let model = paths::expand(&cfg.sim.model, path.parent());
    (cfg, model)
}

/// FALCON's PD gains (policies/falcon_g1_29dof/SPEC.md), motor order.
pub fn falcon_gains() -> (Vec<f64>, Vec<f64>) {
    let leg_kp = [100.0, 100.0, 100.0, 200.0, 20.0, 20.0];
    let leg_kd = [2.5, 2.5, 2.5, 5.0, 0.2, 0.1];
    let arm_kp = [90.0, 60.0, 20.0, 60.0, 4.0, 4.0, 4.0];
    let arm_kd = [2.0, 1.0, 0.4, 1.0, 0.2, 0.2, 0.2];
    let kp = [&leg_kp[..], &leg_kp, &[300.0; 3], &arm_kp, &arm_kp].concat();
    let kd = [&leg_kd[..], &leg_kd, &[5.0; 3], &arm_kd, &arm_kd].concat();
    (kp, kd)
}

/// A LowCmd holding `q` on the first motors with `kp`/`kd` (rounded to the wire's f32), CRC
/// stamped.
pub fn pd_command(q: &[f64], kp: &[f64], kd: &[f64]) -> LowCmd {
    let mut c = LowCmd { mode_machine: 5, ..LowCmd::default() };
    for (i, m) in c.motor_cmd.iter_mut().take(q.len()).enumerate() {
        let (q, kp, kd) = (q[i] as f32, kp[i] as f32, kd[i] as f32);
        *m = MotorCmd { mode: 1, q, dq: 0.0, tau: 0.0, kp, kd, reserve: 0 };
    }
    c.stamp_crc();
    c
}

/// The same targets in the sim's own f64 precision.
pub fn pd_targets(q: &[f64], kp: &[f64], kd: &[f64]) -> Vec<rpl_sim::PdTarget> {
    (0..q.len())
        .map(|i| rpl_sim::PdTarget {
            enabled: true,
            q: q[i],
            dq: 0.0,
            tau: 0.0,
            kp: kp[i],
            kd: kd[i],
        })
        .collect()
}

/// One reference case: per control step the logged state row and the commanded targets.
pub struct Reference {
    pub name: String,
    /// base x, y, z per row.
    pub base: Vec<[f64; 3]>,
    /// 29 joint angles per row.
    pub joints: Vec<Vec<f64>>,
    /// 29 targets per control step.
    pub q_target: Vec<Vec<f64>>,
}

pub const FALCON_CASES: [&str; 7] = [
    "ref_falcon_stand",
    "ref_falcon_walk_fwd",
    "ref_falcon_walk_bwd",
    "ref_falcon_arms_stand",
    "ref_dec_loco_stand",
    "ref_dec_loco_walk_fwd",
    "ref_dec_loco_walk_bwd",
];

pub fn falcon_reference(name: &str) -> Reference {
    let dir = paths::assets_dir().join("reference/falcon");
    let csv = std::fs::read_to_string(dir.join(format!("{name}.csv"))).expect("reference csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(&header[..4], &["t", "base_x", "base_y", "base_z"]);
    let (mut base, mut joints) = (Vec::new(), Vec::new());
    for l in lines.filter(|l| !l.trim().is_empty()) {
        let v: Vec<f64> = l.split(',').map(|x| x.parse().expect("number")).collect();
        base.push([v[1], v[2], v[3]]);
        joints.push(v[8..8 + 29].to_vec());
    }
    let mut npz = npyz::npz::NpzArchive::open(dir.join(format!("{name}_io.npz"))).expect("npz");
    let arr = npz.by_name("q_target").expect("read").expect("q_target");
    assert_eq!(arr.shape(), &[base.len() as u64, 29]);
    let flat: Vec<f64> = arr.into_vec().expect("f64");
    let q_target = flat.chunks(29).map(<[f64]>::to_vec).collect();
    Reference { name: name.to_string(), base, joints, q_target }
}
