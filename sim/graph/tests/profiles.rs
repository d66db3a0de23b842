//! Every launch profile (config/launch/*.yaml) builds as one graph: each node from its own
//! command line, every subscription of the type its publishers write (the bus refuses a
//! mismatch, naming both types), and every topic some node reads has a writer in the graph or is
//! one the profile's world provides (the robot's LowState and cameras, the launcher's requests);
//! and the nodes agree on the run-wide values (physics period, decimation, first tick).

#[path = "../../../nodes/policy/tests/common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};

use rpl_graph::{GraphOptions, InProcess};
use rpl_launch::profile::{Profile, Target};

fn config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// Topics a graph reads that come from outside it, by target.
fn external(target: Target, topic: &str) -> bool {
    // rpl-launch asks the bridge for damping (on a failure, at the end of a robot run); its
    // judge reads a course scenario's verdict when there is one.
    let launcher = topic == "/rpl/bridge/request" || topic == "/rpl/scenario/status";
    match target {
        Target::Sim => launcher,
        // The G1 itself, and the ZED ROS 2 wrapper's depth.
        Target::Robot => launcher || topic == "rt/lowstate" || topic.contains("/zed_node/"),
    }
}

#[test]
fn every_profile_builds_its_nodes_agree_and_every_read_topic_has_a_writer() {
    let Some(student) = common::rpl_fixture(common::RPL_STUDENT) else { return };
    let Some(teacher) = common::rpl_fixture(common::RPL_TEACHER) else { return };
    let mut paths: Vec<PathBuf> = std::fs::read_dir(config().join("launch"))
        .expect("config/launch")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .collect();
    paths.sort();
    assert!(paths.len() >= 10, "{paths:?}");
    let mut problems = Vec::new();
    for path in &paths {
        let profile = Profile::load(path).expect("profile");
        // holosoma's models come from its wheel (launch_scripts/setup.sh: rpl_setup_holosoma).
        let holosoma = rpl_runtime::paths::holosoma_dir();
        if profile.nodes.iter().any(|n| n.config.contains("holosoma"))
            && !holosoma.join("fastsac_g1_29dof.onnx").is_file()
        {
            eprintln!("skipped {}: no holosoma models in {}", path.display(), holosoma.display());
            continue;
        }
        // RPL's released weights are not here: their stand-ins of the same interface.
        // A robot run's commands come from the scenario the user gives (or teleop).
        let scenario =
            profile.scenario.is_none().then(|| config().join("scenarios/falcon_stand.yaml"));
        let mut o = GraphOptions { scenario, duration: Some(1.0), ..GraphOptions::default() };
        for n in profile.nodes.iter().filter(|n| n.bin == "rpl-policy") {
            let model = match n.config.as_str() {
                c if c.contains("rpl_student") => &student,
                c if c.contains("rpl_teacher") => &teacher,
                _ => continue,
            };
            o.sets.push((n.name.clone(), format!("policy.model={}", model.display())));
        }
        let g = match InProcess::build(path, &o) {
            Ok(g) => g,
            Err(e) => {
                problems.push(format!("{}: {e}", path.display()));
                continue;
            }
        };
        for d in g.disagreements() {
            problems.push(format!("{}: {d}", path.display()));
        }
        for (topic, ty) in g.unwritten_topics() {
            if !external(profile.target, &topic) {
                problems.push(format!(
                    "{}: {topic} ({ty}) is read but nobody writes it",
                    path.display()
                ));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
