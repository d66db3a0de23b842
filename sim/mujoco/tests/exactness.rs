//! The sim reproduces the shared reference rollouts of the original deploy loop.
//!
//! Given the reference's own inputs (its f64 targets and the SPEC gains, 4 physics steps per
//! control step), every case is reproduced to the precision of the reference CSV (9 significant
//! digits). Through the robot's interface the targets and gains are f32; an open-loop replay of a
//! walking gait is chaotic, so that rounding alone (the Python reference loop with its inputs
//! rounded to f32 does the same) makes the walking replays diverge. The stance replays stay within
//! 1e-3 through LowCmd.

mod common;

use common::{
    FALCON_CASES, Reference, falcon_gains, falcon_reference, pd_command, pd_targets, sim_config,
};
use rpl_sim::{Sim, World};

const SUBSTEPS: usize = 4;

/// Worst pelvis-position and joint-angle errors against the reference, checking the state
/// before each control step, with `step` advancing one control step.
fn replay(
    r: &Reference,
    world: impl Fn() -> (Vec<f64>, [f64; 3]),
    mut step: impl FnMut(usize),
) -> (f64, f64) {
    let (mut worst_pos, mut worst_q) = (0.0f64, 0.0f64);
    for k in 0..r.base.len() {
        let (q, pos) = world();
        for (p, p_ref) in pos.iter().zip(&r.base[k]) {
            worst_pos = worst_pos.max((p - p_ref).abs());
        }
        for (q, q_ref) in q.iter().zip(&r.joints[k]) {
            worst_q = worst_q.max((q - q_ref).abs());
        }
        step(k);
    }
    (worst_pos, worst_q)
}

#[test]
fn every_falcon_reference_is_reproduced_from_its_own_inputs() {
    let (cfg, model) = sim_config("falcon_g1_29dof.yaml", &[]);
    let (kp, kd) = falcon_gains();
    for case in FALCON_CASES {
        let r = falcon_reference(case);
        let world = std::cell::RefCell::new(World::new(&cfg.sim, &model).expect("world"));
        let (pos, q) = replay(
            &r,
            || {
                let w = world.borrow();
                (w.joint_positions(), w.base_state().position)
            },
            |k| {
                let t = pd_targets(&r.q_target[k], &kp, &kd);
                for _ in 0..SUBSTEPS {
                    world.borrow_mut().step_targets(&t);
                }
            },
        );
        println!(
            "{case}: {} control steps, max |dpos| {pos:.1e} m, max |dq| {q:.1e} rad",
            r.base.len()
        );
        assert!(pos < 1e-6 && q < 1e-6, "{case}: pelvis off by {pos} m, joints by {q} rad");
    }
}

#[test]
fn stance_references_are_reproduced_through_lowcmd() {
    let (cfg, model) = sim_config("falcon_g1_29dof.yaml", &[]);
    let (kp, kd) = falcon_gains();
    let sim = std::cell::RefCell::new(Sim::new(cfg.sim, &model).expect("sim"));
    for case in ["ref_falcon_stand", "ref_dec_loco_stand"] {
        let r = falcon_reference(case);
        sim.borrow_mut().start_episode(0);
        let (pos, q) = replay(
            &r,
            || {
                let s = sim.borrow();
                (s.world().joint_positions(), s.world().base_state().position)
            },
            |k| {
                let mut s = sim.borrow_mut();
                s.offer(&pd_command(&r.q_target[k], &kp, &kd)).expect("good command");
                for _ in 0..SUBSTEPS {
                    s.advance();
                }
            },
        );
        println!("{case} via LowCmd: max |dpos| {pos:.1e} m, max |dq| {q:.1e} rad");
        assert!(pos < 1e-3 && q < 1e-3, "{case}: pelvis off by {pos} m, joints by {q} rad");
    }
}
