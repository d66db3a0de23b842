//! The whole FALCON graph in one process: deterministic to the bit, and built from the very
//! profile the launcher runs. (That it equals the multi-process DDS run byte for byte is
//! tests/python/test_launch.py's `test_the_in_process_graph_gives_the_dds_runs_bytes`.)

use std::path::{Path, PathBuf};

use rpl_graph::{GraphOptions, InProcess, InProcessError};
use rpl_runtime::bus::GraphEnd;
use rpl_scenario::course::Verdict;

fn config(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(rel)
}

fn opts(scenario: &str, duration: f64) -> GraphOptions {
    GraphOptions {
        scenario: Some(config(&format!("scenarios/{scenario}.yaml"))),
        duration: Some(duration),
        ..GraphOptions::default()
    }
}

#[test]
fn the_same_profile_twice_in_one_process_gives_the_same_bits() {
    let profile = config("launch/falcon_sim.yaml");
    let run = |o: &GraphOptions| {
        let mut g = InProcess::build(&profile, o).expect("graph");
        g.run(None).expect("run")
    };
    let a = run(&opts("falcon_walk_fwd", 3.0));
    let b = run(&opts("falcon_walk_fwd", 3.0));
    assert_eq!(a.end, GraphEnd::Done("sim".into()));
    assert!((a.sim_time - 3.0).abs() < 1e-9, "{}", a.sim_time);
    // It walked, did not fall, and nobody waited out a lockstep timeout.
    assert!(a.observed.motion.fwd > 0.8 && !a.observed.fell, "{:?}", a.observed.motion);
    assert_eq!((a.sim.timeouts, a.bridge_timeouts), (0, 0));
    // One row per control step (50 Hz) and the last state.
    assert_eq!(a.trajectory.len(), 1 + 150 + 1);
    assert_eq!(a.trajectory, b.trajectory);
    // A different scenario gives a different run (the comparison can fail).
    let c = run(&opts("falcon_walk_bwd", 3.0));
    assert_ne!(a.trajectory[1..], c.trajectory[1..]);
}

#[test]
fn a_profile_with_a_node_that_does_not_run_in_process_is_refused_naming_it() {
    let dir = std::env::temp_dir().join(format!("rpl-graph-refuse-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let profile = dir.join("p.yaml");
    let sim = config("sim/falcon_g1_29dof.yaml");
    let driver = config("depth/front_rear.yaml");
    std::fs::write(
        &profile,
        format!(
            "launch:\n  name: t\n  policy: none\n  target: sim\n  monitor: {{physics_dt: 0.005, \
             decimation: 4, joints: 29, format: falcon, targets: [/rpl/action/lower]}}\n  nodes:\n\
             \x20   - {{name: cams, bin: rpl-depth-driver, config: {}, health: /rpl/d}}\n\
             \x20   - {{name: sim, bin: rpl-sim, config: {}, health: /rpl/sim, role: sim}}\n",
            driver.display(),
            sim.display()
        ),
    )
    .expect("profile");
    let o = GraphOptions { duration: Some(1.0), ..GraphOptions::default() };
    let e = InProcess::build(&profile, &o).err().expect("refused");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(matches!(e, InProcessError::NotInProcess { ref node, .. } if node == "cams"), "{e}");
    assert!(e.to_string().contains("rpl-depth-driver"), "{e}");
}

#[test]
fn a_bad_override_names_the_node_and_the_key() {
    let mut o = opts("falcon_walk_fwd", 1.0);
    o.sets.push(("bridge".into(), "bridge.no_such_key=1".into()));
    let e = InProcess::build(&config("launch/falcon_sim.yaml"), &o).err().expect("refused");
    let text = e.to_string();
    assert!(text.contains("bridge") && text.contains("no_such_key"), "{text}");
}

#[test]
fn a_recorded_run_replayed_to_the_policy_alone_gives_its_outputs_bit_for_bit() {
    let profile = config("launch/falcon_sim.yaml");
    let dir = std::env::temp_dir().join(format!("rpl-graph-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let mcap = dir.join("run.mcap");
    let o = opts("falcon_walk_fwd", 3.0);
    let mut g = InProcess::build(&profile, &o).expect("graph");
    g.record(&mcap).expect("record");
    g.run(None).expect("run");
    // What the profile's recorder node (config/recorder/sim.yaml) lists, and only that: the
    // bus carried more (the graph's own heartbeat topics, the sim's depth-free extras).
    let file: rpl_recorder::RecorderFile =
        rpl_runtime::config::load(&config("recorder/sim.yaml"), &[]).expect("recorder config");
    let ros = |t: &str| rpl_runtime::dds::ros_topic(t);
    let listed: std::collections::BTreeSet<String> =
        file.recorder.topics.iter().map(|t| ros(&t.topic)).collect();
    let bytes = std::fs::read(&mcap).expect("mcap");
    let items = rpl_recorder::play::plan(&bytes, &Default::default()).expect("a whole file");
    let recorded: std::collections::BTreeSet<String> =
        items.iter().map(|i| ros(&i.topic)).collect();
    assert!(recorded.is_subset(&listed), "{recorded:?} vs {listed:?}");
    assert!(recorded.contains(&ros("rt/lowcmd")), "{recorded:?}");
    let on_bus: std::collections::BTreeSet<String> =
        g.bus().topics().iter().map(|t| ros(&t.0)).collect();
    assert!(on_bus.difference(&listed).next().is_some(), "nothing to leave out: {on_bus:?}");
    let r = rpl_graph::replay(&profile, &o, "policy", &mcap).expect("replay");
    // Every state, command and clock of the run went in; 150 steps of targets on two topics.
    assert!(r.inputs > 1000, "{} inputs", r.inputs);
    assert_eq!(r.recorded.len(), 300);
    assert!(r.outputs == r.recorded, "replayed outputs differ from the recording");
    // Replayed into another policy setting, the outputs differ (the comparison can fail).
    let mut other = o.clone();
    other.sets.push(("policy".into(), "policy.action.scale=0.2".into()));
    let r2 = rpl_graph::replay(&profile, &other, "policy", &mcap).expect("replay");
    assert_eq!(r2.outputs.len(), r.outputs.len());
    assert!(r2.outputs != r.recorded);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_decimation_that_drifted_from_the_profile_is_named() {
    let profile = config("launch/falcon_sim.yaml");
    let g = InProcess::build(&profile, &opts("falcon_walk_fwd", 1.0)).expect("graph");
    assert_eq!(g.disagreements(), Vec::<String>::new());
    let mut o = opts("falcon_walk_fwd", 1.0);
    o.sets.push(("policy".into(), "policy.timing.decimation=5".into()));
    let d = InProcess::build(&profile, &o).expect("graph").disagreements();
    assert!(
        d.iter().any(|l| l.contains("policy.timing.decimation vs monitor.decimation")),
        "{d:?}"
    );
    assert!(d.iter().any(|l| l.contains("bridge.lockstep.decimation")), "{d:?}");
}

/// A course on the flat floor, short enough for a debug build: 1 m forward, then back.
const FLAT_COURSE: &str = "\
scenario:
  name: flat_course
  period: 0.02
  course:
    terrain: {family: flat}
    speed: 0.5
    start_delay: 1.0
    pause: 1.0
    check_period: 0.2
    fall_height: 0.45
    heading: {line_y: 0.0}
    legs:
      - {direction: forward, stop_x: 1.0, success_x: 0.9, time_limit: 5.0}
      - {direction: backward, stop_x: 0.3, success_x: 0.5, time_limit: 5.0}
";

#[test]
fn a_course_verdict_ends_the_in_process_run() {
    let dir = std::env::temp_dir().join(format!("rpl-graph-course-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let scenario = dir.join("flat_course.yaml");
    std::fs::write(&scenario, FLAT_COURSE).expect("scenario");
    let o = GraphOptions { scenario: Some(scenario), ..GraphOptions::default() };
    let mut g = InProcess::build(&config("launch/falcon_sim.yaml"), &o).expect("graph");
    let run = g.run(None).expect("run");
    let course = run.course.clone().expect("a course outcome");
    // FALCON walks 1 m forward and back on the flat floor: PASS, both legs, and the run ends
    // at the verdict, before the course's longest 12.2 s.
    assert!(matches!(course.verdict, Verdict::Pass(_)), "{course:?}");
    assert_eq!(course.legs_passed, 2);
    assert_eq!(run.end, GraphEnd::Done("supervisor".into()));
    assert!(run.sim_time > 4.0 && run.sim_time < 12.0, "{}", run.sim_time);
    assert!(!run.observed.fell);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_bridge_going_to_damping_fails_the_run_as_the_launcher_judges_it() {
    // A tilt limit the walking robot exceeds at once: the bridge damps by itself; the run
    // fails there (naming the bridge's reason), wound down to the bridge damping, and goes no
    // further than the next step.
    let mut o = opts("falcon_walk_fwd", 3.0);
    o.sets.push(("bridge".into(), "bridge.tilt_limit=0.02".into()));
    let mut g = InProcess::build(&config("launch/falcon_sim.yaml"), &o).expect("graph");
    let run = g.run(None).expect("run");
    assert_eq!(run.end, GraphEnd::Done("supervisor".into()));
    let failure = run.failure.clone().expect("a failure");
    assert!(failure.starts_with("the bridge went to damping: "), "{failure}");
    assert!(failure.contains("tilt"), "{failure}");
    assert!(run.safe_state.as_deref().is_some_and(|s| s.starts_with("bridge damping (")));
    let bridge = run.bridge.clone().expect("the bridge's status");
    assert_eq!(bridge.state, "DAMPING");
    assert!(run.sim_time < 3.0, "{}", run.sim_time);
    // Without it, the same run goes to the end.
    let run = InProcess::build(&config("launch/falcon_sim.yaml"), &opts("falcon_walk_fwd", 3.0))
        .expect("graph")
        .run(None)
        .expect("run");
    assert_eq!((run.end, run.failure), (GraphEnd::Done("sim".into()), None));
}
