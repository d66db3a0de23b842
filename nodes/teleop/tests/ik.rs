//! Arm IK on the FALCON G1 URDF: reachable targets are reached, unreachable ones give a finite
//! pose within limits, and bad targets are refused.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rpl_teleop::ik::{ARM_DOF, Chain, IkError, IkOptions};

fn chain(tip: &str) -> Chain {
    let urdf = rpl_runtime::paths::assets_dir().join("robots/g1_29dof_falcon/g1_29dof.urdf");
    Chain::from_urdf_file(&urdf, "torso_link", tip).expect("arm chain")
}

fn random_q(c: &Chain, rng: &mut impl Rng) -> [f64; ARM_DOF] {
    c.limits().map(|(lo, hi)| rng.random_range(lo..=hi))
}

#[test]
fn reachable_targets_are_reached_within_1cm_5deg() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for tip in ["left_wrist_yaw_link", "right_wrist_yaw_link"] {
        let c = chain(tip);
        let mut worst = (0.0f64, 0.0f64);
        for _ in 0..200 {
            // A target the arm can reach (FK of joints within limits), solved from the last
            // solution of a nearby pose (within 0.1 rad per joint: several frames of a fast hand
            // at 90 Hz), as the relay warm-starts at the stream rate, the posture pulling to zero.
            let truth = random_q(&c, &mut rng);
            let target = c.fk(&truth);
            let mut q = truth.map(|v| v + rng.random_range(-0.1..0.1));
            c.clamp(&mut q);
            let r = c
                .solve(
                    &target,
                    &mut q,
                    &[0.0; ARM_DOF],
                    &IkOptions { max_iters: 50, ..IkOptions::default() },
                )
                .expect("solve");
            let reached = c.fk(&q);
            let dp = (reached.translation.vector - target.translation.vector).norm();
            let dr = reached.rotation.angle_to(&target.rotation);
            assert!((dp - r.pos_err).abs() < 1e-9, "reported error is the real one");
            worst = (worst.0.max(dp), worst.1.max(dr));
            for ((lo, hi), v) in c.limits().iter().zip(q) {
                assert!(*lo <= v && v <= *hi, "solution within limits");
            }
        }
        assert!(worst.0 < 0.01 && worst.1 < 5f64.to_radians(), "{tip}: worst {worst:?}");
    }
}

#[test]
fn unreachable_targets_give_the_nearest_pose_within_limits() {
    let c = chain("left_wrist_yaw_link");
    let mut q = [0.0; ARM_DOF];
    // 2 m in front of the chest: the arm stretches toward it.
    let far = Isometry3::from_parts(Translation3::new(2.0, 0.2, 0.0), UnitQuaternion::identity());
    let r = c.solve(&far, &mut q, &[0.0; ARM_DOF], &IkOptions::default()).expect("solve");
    assert!(q.iter().all(|v| v.is_finite()));
    for ((lo, hi), v) in c.limits().iter().zip(q) {
        assert!(*lo <= v && v <= *hi);
    }
    assert!(r.pos_err > 1.0, "cannot reach 2 m: {r:?}");
    // Nearest: no better (in the solver's own weighted error) than the best of many random
    // poses within the limits.
    let w = IkOptions::default().rot_weight;
    let cost = |p: f64, a: f64| p * p + (w * a) * (w * a);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let best = (0..20_000)
        .map(|_| {
            let t = c.fk(&random_q(&c, &mut rng));
            let p = (t.translation.vector - far.translation.vector).norm();
            cost(p, t.rotation.angle_to(&far.rotation))
        })
        .fold(f64::INFINITY, f64::min);
    assert!(cost(r.pos_err, r.rot_err) <= best + 0.01, "{r:?} vs sampled best {best}");
    // A start with NaN joints is reset, not propagated.
    let mut q = [f64::NAN; ARM_DOF];
    c.solve(&far, &mut q, &[0.0; ARM_DOF], &IkOptions::default()).expect("solve");
    assert!(q.iter().all(|v| v.is_finite()));
}

#[test]
fn non_finite_targets_are_refused() {
    let c = chain("right_wrist_yaw_link");
    let mut q = [0.0; ARM_DOF];
    let bad = Isometry3::from_parts(
        Translation3::from(Vector3::new(f64::NAN, 0.0, 0.0)),
        UnitQuaternion::identity(),
    );
    assert!(matches!(
        c.solve(&bad, &mut q, &[0.0; ARM_DOF], &IkOptions::default()),
        Err(IkError::NonFinite)
    ));
    assert_eq!(q, [0.0; ARM_DOF], "a refused target leaves the joints alone");
}

#[test]
fn chains_that_are_not_arms_are_refused_by_name() {
    let urdf = rpl_runtime::paths::assets_dir().join("robots/g1_29dof_falcon/g1_29dof.urdf");
    let e =
        Chain::from_urdf_file(&urdf, "torso_link", "left_ankle_roll_link").expect_err("not an arm");
    assert!(e.to_string().contains("no joint chain"), "{e}");
    let e = Chain::from_urdf_file(&urdf, "pelvis", "left_wrist_yaw_link").expect_err("10 joints");
    assert!(e.to_string().contains("10 revolute joints"), "{e}");
}
