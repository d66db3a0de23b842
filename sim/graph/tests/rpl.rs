//! RPL's profiles in one process, on the stand-ins of the released student and teacher (same
//! interface and architecture, random weights): the paper's two policy nodes give the one
//! node's trajectory bit for bit; the teacher steps on its tick's height scan; a course run
//! ends at its verdict, FAIL with the fall's reason. (The same runs over DDS, through the
//! launcher's summary, and the released weights when present: tests/python/test_rpl.py.)

#[path = "../../../nodes/policy/tests/common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};

use rpl_graph::{GraphOptions, InProcess};
use rpl_runtime::bus::GraphEnd;
use rpl_scenario::course::Verdict;

fn config(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(rel)
}

/// 1 s of stance, then walking at 0.5 m/s turning slowly.
const STAND_WALK: &str = "\
scenario:
  name: rpl_stand_walk
  segments:
    - {duration: 1.0, gait: stance}
    - {duration: 6.0, gait: walk, vx: 0.5, yaw_rate: 0.2}
";

fn scenario_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rpl-graph-rpl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("scenario");
    path
}

/// Random weights make the robot fall: the bridge's tilt check stays out of the way.
fn sets(nodes: &[(&str, &Path)]) -> Vec<(String, String)> {
    let mut s: Vec<(String, String)> = nodes
        .iter()
        .map(|(n, m)| (n.to_string(), format!("policy.model={}", m.display())))
        .collect();
    s.push(("bridge".into(), "bridge.tilt_limit=100.0".into()));
    s
}

#[test]
fn the_two_policy_nodes_walk_exactly_as_one() {
    let Some(student) = common::rpl_fixture(common::RPL_STUDENT) else { return };
    let scenario = scenario_file("stand_walk.yaml", STAND_WALK);
    let run = |profile: &str, nodes: &[(&str, &Path)]| {
        let o = GraphOptions {
            scenario: Some(scenario.clone()),
            duration: Some(2.0),
            sets: sets(nodes),
            ..GraphOptions::default()
        };
        let mut g =
            InProcess::build(&config(&format!("launch/{profile}.yaml")), &o).expect("graph");
        let r = g.run(None).expect("run");
        assert_eq!(r.end, GraphEnd::Done("sim".into()), "{profile}");
        assert_eq!(
            (r.sim.timeouts, r.bridge_timeouts),
            (0, 0),
            "{profile}: no lockstep wait ran out"
        );
        r
    };
    let one = run("rpl_sim_course", &[("policy", &student)]).trajectory;
    let split = run("rpl_sim_course_split", &[("policy", &student), ("upper", &student)]);
    // The upper-body node stepped on every control tick, never waiting out its peer.
    let upper = |c| split.counter("/rpl/rpl_student_upper", c);
    assert!(upper("steps") >= Some(100), "{:?}", split.health.get("/rpl/rpl_student_upper"));
    assert_eq!(upper("peer_waits_timed_out"), Some(0));
    let two = split.trajectory;
    assert_eq!(one.len(), 1 + 100 + 1, "tick 0, every control tick of 2 s, the last state");
    assert_eq!(one, two);
}

#[test]
fn the_teacher_steps_on_the_height_scan_and_the_course_fails_on_its_fall() {
    let Some(teacher) = common::rpl_fixture(common::RPL_TEACHER) else { return };
    let o = GraphOptions { sets: sets(&[("policy", &teacher)]), ..GraphOptions::default() };
    let mut g = InProcess::build(&config("launch/rpl_sim_course_teacher.yaml"), &o).expect("graph");
    let r = g.run(None).expect("run");
    // Random weights fall: the course's own check says so, and the run ends there, long before
    // the course's time limits.
    let c = r.course.clone().expect("a course outcome");
    let Verdict::Fail(reason) = &c.verdict else { panic!("{c:?}") };
    assert!(reason.starts_with("fell at ") && reason.contains("over the surface"), "{reason}");
    assert_eq!((&r.end, c.legs_passed), (&GraphEnd::Done("supervisor".into()), 0));
    assert!(r.sim_time < 20.0, "{}", r.sim_time);
    assert_eq!((r.sim.timeouts, r.bridge_timeouts), (0, 0));
    // Every step waited for its tick's height scan, and had it.
    let c = |n| r.counter("/rpl/rpl_teacher_stairs_up", n).unwrap_or(u64::MAX);
    let steps = c("steps");
    assert!(steps > 10 && c("perception_messages") >= steps, "{steps} steps");
    assert_eq!((c("perception_waits_timed_out"), c("stale_perception")), (0, 0));
}
