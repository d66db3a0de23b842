//! The native engine against tract on the same models and inputs: every shipped model it
//! supports, the transformer student, and an operator-coverage fixture; and what it refuses.

use std::path::{Path, PathBuf};

use rpl_policy::{
    PolicyError,
    engine::{Engine, EngineKind},
};
use rpl_runtime::paths;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures").join(name)
}

fn shared(name: &str) -> PathBuf {
    paths::assets_dir().join("policies").join(name).join("policy.onnx")
}

/// Seeded inputs in [-scale, scale) for every model input.
fn inputs(engine: &Engine, seed: u64, scale: f32) -> Vec<Vec<f32>> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    engine
        .inputs()
        .iter()
        .map(|(_, shape)| {
            (0..shape.iter().product::<usize>())
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    ((x >> 40) as f32 / (1u64 << 23) as f32 - 1.0) * scale
                })
                .collect()
        })
        .collect()
}

fn bound(kind: EngineKind, model: &Path) -> (Engine, Vec<Vec<f32>>) {
    let mut e = Engine::load_on(kind, model, &[]).expect("load");
    let ins: Vec<String> = e.inputs().iter().map(|(n, _)| n.clone()).collect();
    let refs: Vec<&str> = ins.iter().map(String::as_str).collect();
    let outs = e.outputs().to_vec();
    let buffers = e.bind(&refs, &outs).expect("bind");
    (e, buffers)
}

#[test]
fn native_and_tract_agree_on_every_supported_model() {
    for (model, scale) in [
        (shared("falcon_g1_29dof"), 3.0),
        (shared("falcon_dec_loco_g1_29dof"), 3.0),
        (fixture("student_depth.onnx"), 1.0),
        (fixture("ops_coverage.onnx"), 2.0),
    ] {
        let (mut tract, mut t_out) = bound(EngineKind::Tract, &model);
        let (mut native, mut n_out) = bound(EngineKind::Native, &model);
        assert_eq!(native.kind(), EngineKind::Native);
        assert_eq!(native.inputs(), tract.inputs());
        let mut worst = 0.0f32;
        for seed in 1..=8 {
            let x = inputs(&tract, seed, scale);
            let slices: Vec<&[f32]> = x.iter().map(Vec::as_slice).collect();
            tract.run(&slices, &mut t_out).expect("tract");
            native.run(&slices, &mut n_out).expect("native");
            for (a, b) in t_out.iter().flatten().zip(n_out.iter().flatten()) {
                assert!(b.is_finite());
                worst = worst.max((a - b).abs() / a.abs().max(1.0));
            }
            // Inputs must matter: a different draw gives different outputs.
            let before = n_out.clone();
            let y = inputs(&tract, seed + 100, scale);
            let slices: Vec<&[f32]> = y.iter().map(Vec::as_slice).collect();
            native.run(&slices, &mut n_out).expect("native");
            assert_ne!(before, n_out, "{}: outputs do not depend on inputs", model.display());
        }
        println!("{}: max relative difference {worst:.1e}", model.display());
        assert!(worst < 1e-4, "{}: native and tract differ by {worst}", model.display());
    }
}

#[test]
fn native_runs_are_repeatable() {
    let model = fixture("student_depth.onnx");
    let (mut a, mut out_a) = bound(EngineKind::Native, &model);
    let (mut b, mut out_b) = bound(EngineKind::Native, &model);
    let x = inputs(&a, 3, 1.0);
    let slices: Vec<&[f32]> = x.iter().map(Vec::as_slice).collect();
    a.run(&slices, &mut out_a).expect("run");
    let first = out_a.clone();
    // Another input in between must leave no trace in the next result.
    let other = inputs(&a, 4, 1.0);
    let o: Vec<&[f32]> = other.iter().map(Vec::as_slice).collect();
    a.run(&o, &mut out_a).expect("run");
    a.run(&slices, &mut out_a).expect("run");
    b.run(&slices, &mut out_b).expect("run");
    assert_eq!(first, out_a);
    assert_eq!(first, out_b);
}

fn refusal(model: &Path, shapes: &[(&str, &[usize])]) -> String {
    match Engine::load_on(EngineKind::Native, model, shapes) {
        Err(PolicyError::Model(m)) => m,
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("{} loaded", model.display()),
    }
}

#[test]
fn unsupported_operators_are_refused_naming_the_operator_and_node() {
    let m = refusal(&shared("unitree_g1_12dof_lstm"), &[]);
    assert!(m.contains("`LSTM`") && m.contains("/memory/LSTM"), "{m}");
    assert!(m.contains("engine: tract"), "{m}");
    // tract still runs it.
    assert!(Engine::load_on(EngineKind::Tract, &shared("unitree_g1_12dof_lstm"), &[]).is_ok());
}

#[test]
fn a_model_whose_inputs_do_not_fit_is_refused_naming_the_input() {
    let m = refusal(&shared("falcon_g1_29dof"), &[("actor_obs", &[1, 574])]);
    assert!(m.contains("actor_obs") && m.contains("574"), "{m}");
    let mut e = Engine::load_on(EngineKind::Native, &shared("falcon_g1_29dof"), &[]).expect("load");
    let err = e.bind(&["obs"], &["action".into()]).expect_err("bind must fail");
    assert!(err.to_string().contains("`obs`"), "{err}");
    let outs = e.outputs().to_vec();
    let mut buf = e.bind(&["actor_obs"], &outs).expect("bind");
    let short = vec![0.0f32; 10];
    assert!(
        matches!(e.run(&[&short], &mut buf), Err(PolicyError::BadInput(m)) if m.contains("actor_obs"))
    );
}
