//! A model that does not fit its spec is refused at load, naming what does not fit.

use std::path::{Path, PathBuf};

use rpl_policy::{PolicyFile, spec::InputSpec};
use rpl_runtime::config::{self, Validate};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn file(name: &str) -> (PolicyFile, PathBuf) {
    let p = repo().join("config/policies").join(name);
    (config::load(&p, &[]).expect("config"), p)
}

fn load_error(f: &PolicyFile, p: &Path) -> String {
    match rpl_policy::build(&f.policy, p.parent()) {
        Ok(_) => panic!("must be refused"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn every_shipped_policy_config_loads() {
    for name in
        ["falcon_g1_29dof.yaml", "falcon_dec_loco_g1_29dof.yaml", "unitree_g1_12dof_lstm.yaml"]
    {
        let (f, p) = file(name);
        rpl_policy::build(&f.policy, p.parent()).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

#[test]
fn wrong_input_name_is_named() {
    let (mut f, p) = file("falcon_g1_29dof.yaml");
    if let InputSpec::Observation { name, .. } = &mut f.policy.inputs[0] {
        *name = "obs".into();
    }
    let e = load_error(&f, &p);
    assert!(e.contains("no input `obs`") && e.contains("actor_obs"), "{e}");
}

#[test]
fn wrong_input_shape_is_named() {
    let (mut f, p) = file("unitree_g1_12dof_lstm.yaml");
    if let InputSpec::Recurrent { shape, .. } = &mut f.policy.inputs[1] {
        *shape = vec![1, 1, 32];
    }
    let e = load_error(&f, &p);
    assert!(e.contains("input `h_in` has shape [1, 1, 64], the policy expects [1, 1, 32]"), "{e}");
}

#[test]
fn unfed_model_input_is_named() {
    let (mut f, p) = file("unitree_g1_12dof_lstm.yaml");
    f.policy.inputs.truncate(2);
    let e = load_error(&f, &p);
    assert!(e.contains("model input `c_in` is not fed"), "{e}");
}

#[test]
fn wrong_output_name_or_action_size_is_named() {
    let (mut f, p) = file("falcon_g1_29dof.yaml");
    f.policy.action.output = "actions".into();
    let e = load_error(&f, &p);
    assert!(e.contains("no output `actions`"), "{e}");
    let (mut f, p) = file("falcon_dec_loco_g1_29dof.yaml");
    f.policy.action.joints.push(15);
    f.policy.action.passthrough = None;
    let e = load_error(&f, &p);
    assert!(e.contains("has 15 values but action.joints lists 16"), "{e}");
}

#[test]
fn spec_errors_name_the_key() {
    let (mut f, _) = file("falcon_g1_29dof.yaml");
    if let InputSpec::Observation { terms, .. } = &mut f.policy.inputs[0] {
        terms.pop();
    }
    let e = f.validate().expect_err("frame too short");
    assert_eq!(e.key, "policy.inputs[0].shape");
    assert!(
        e.message.contains("holds 575 values but the terms x history make 505"),
        "{}",
        e.message
    );
    let (mut f, _) = file("falcon_g1_29dof.yaml");
    f.policy.kp[3] = -1.0;
    assert_eq!(f.validate().expect_err("negative gain").key, "policy.kp[3]");
    let (mut f, _) = file("falcon_g1_29dof.yaml");
    f.policy.action.joints[2] = 40;
    assert_eq!(f.validate().expect_err("bad motor").key, "policy.action.joints[2]");
}

#[test]
fn unknown_keys_in_a_policy_file_are_named() {
    let path = repo().join("config/policies/falcon_g1_29dof.yaml");
    let e = config::load::<PolicyFile>(&path, &["policy.timing.decimations=4".into()])
        .expect_err("unknown");
    assert!(e.to_string().contains("key `policy.timing.decimations`: unknown field"), "{e}");
}
