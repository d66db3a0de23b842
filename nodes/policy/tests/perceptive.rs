//! A perceptive policy (the transformer student fixture): depth and DFSV inputs come from the
//! DepthObservation; missing, mis-sized or non-finite depth produces no targets.

use std::path::Path;

use rpl_msgs::rpl_msgs::{DepthObservation, LocomotionCommand, RobotState};
use rpl_policy::{Policy, PolicyError, obs::StepInput};

fn policy() -> Policy {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/policies/student_depth_example.yaml");
    rpl_policy::load(&path, &[]).expect("student").1
}

fn depth(scales: [f32; 2]) -> DepthObservation {
    DepthObservation {
        camera_names: vec!["front".into(), "rear".into()],
        dfsv_scales: scales.to_vec(),
        height: 27,
        width: 48,
        near: 0.2,
        far: 3.0,
        data: (0..2 * 27 * 48).map(|i| (i % 97) as f32 / 97.0).collect(),
        ..DepthObservation::default()
    }
}

fn step(p: &mut Policy, d: Option<&DepthObservation>) -> Result<Vec<f64>, PolicyError> {
    let s = RobotState { projected_gravity: [0.0, 0.0, -1.0], ..RobotState::default() };
    let cmd =
        LocomotionCommand { mode: 1, vx: 0.5, base_height: 0.75, ..LocomotionCommand::default() };
    let u = [0.0f32; 29];
    let input = StepInput { depth: d, ..StepInput::new(&s, &cmd, &u) };
    p.step(&input).map(|t| t.iter().map(|t| t.q).collect())
}

#[test]
fn depth_and_dfsv_feed_the_model() {
    let mut a = policy();
    let q_front = step(&mut a, Some(&depth([1.0, 0.0]))).expect("step");
    assert_eq!(q_front.len(), 29);
    assert!(q_front.iter().all(|q| q.is_finite()));
    let mut b = policy();
    let q_rear = step(&mut b, Some(&depth([0.0, 1.0]))).expect("step");
    assert_ne!(q_front, q_rear, "the DFSV scales must change what the model sees");
}

#[test]
fn missing_or_bad_depth_produces_no_targets() {
    let mut p = policy();
    assert!(matches!(step(&mut p, None), Err(PolicyError::MissingInput(n)) if n == "depth"));
    let mut short = depth([1.0, 1.0]);
    short.data.truncate(100);
    assert!(matches!(step(&mut p, Some(&short)), Err(PolicyError::BadInput(_))));
    let mut nan = depth([1.0, 1.0]);
    nan.data[5] = f32::NAN;
    assert!(matches!(step(&mut p, Some(&nan)), Err(PolicyError::NonFinite(_))));
    assert!(step(&mut p, Some(&depth([1.0, 1.0]))).is_ok());
}
