//! The teleop's arm kinematics (rpl-teleop, from the URDF) checked with an independent forward
//! kinematics: MuJoCo's own body poses on the FALCON G1 model for the same joints.

use nalgebra::Isometry3;
use rand::{Rng, SeedableRng};
use rpl_runtime::paths;
use rpl_sim::{World, bodies};
use rpl_teleop::arms::ARM_MOTORS;
use rpl_teleop::ik::{ARM_DOF, Chain, IkOptions};

mod common;

const TIPS: [&str; 2] = ["left_wrist_yaw_link", "right_wrist_yaw_link"];

struct Fixture {
    world: World,
    chains: [Chain; 2],
    /// MuJoCo body ids of the torso and each wrist.
    torso: usize,
    wrists: [usize; 2],
}

fn fixture() -> Fixture {
    let (cfg, model) = common::sim_config("falcon_g1_29dof.yaml", &[]);
    let world = World::new(&cfg.sim, &model).expect("world");
    let (meshes, ids) = bodies::visual_meshes(&world, 1).expect("bodies");
    let id = |name: &str| ids[meshes.iter().position(|m| m.name == name).expect(name)];
    let urdf = paths::assets_dir().join("robots/g1_29dof_falcon/g1_29dof.urdf");
    let chains = TIPS.map(|t| Chain::from_urdf_file(&urdf, "torso_link", t).expect("chain"));
    Fixture { torso: id("torso_link"), wrists: TIPS.map(id), world, chains }
}

impl Fixture {
    /// MuJoCo's wrist pose in the torso frame with arm `side` at `q` (other joints at zero).
    fn mujoco_wrist(&mut self, side: usize, q: &[f64; ARM_DOF]) -> Isometry3<f64> {
        let mut all = vec![0.0; self.world.motor_count()];
        let first = usize::from(ARM_MOTORS[side]);
        all[first..first + ARM_DOF].copy_from_slice(q);
        self.world.pose_joints(&all);
        let mut poses = [Isometry3::identity(); 2];
        self.world.body_poses(&[self.torso, self.wrists[side]], &mut poses);
        poses[0].inverse() * poses[1]
    }
}

fn errors(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation))
}

#[test]
fn urdf_forward_kinematics_matches_mujoco() {
    let mut f = fixture();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for (side, tip) in TIPS.iter().enumerate() {
        for _ in 0..100 {
            let q = f.chains[side].limits().map(|(lo, hi)| rng.random_range(lo..=hi));
            let (dp, dr) = errors(&f.chains[side].fk(&q), &f.mujoco_wrist(side, &q));
            assert!(dp < 1e-4 && dr < 1e-3, "{tip}: {dp} m, {dr} rad at {q:?}");
        }
    }
}

#[test]
fn ik_solutions_reach_a_moving_target_in_mujoco() {
    // The relay solves a hand moving at the stream rate, each solve starting from the last: a
    // reachable target (the URDF pose of joints within limits) wandering through the workspace.
    let mut f = fixture();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut worst = (0.0f64, 0.0f64);
    for side in 0..2 {
        let limits = f.chains[side].limits();
        let mut truth = [0.0; ARM_DOF];
        let mut q = truth;
        for _ in 0..300 {
            for (t, (lo, hi)) in truth.iter_mut().zip(limits) {
                *t = (*t + rng.random_range(-0.05f64..0.05)).clamp(lo, hi);
            }
            let target = f.chains[side].fk(&truth);
            f.chains[side]
                .solve(&target, &mut q, &[0.0; ARM_DOF], &IkOptions::default())
                .expect("solve");
            let (dp, dr) = errors(&f.mujoco_wrist(side, &q), &target);
            worst = (worst.0.max(dp), worst.1.max(dr));
        }
    }
    assert!(worst.0 < 0.01 && worst.1 < 5f64.to_radians(), "worst {worst:?}");
}
