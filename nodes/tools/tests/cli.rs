//! The `rpl` binary end to end: config errors, DDS and shared-memory topics between processes,
//! heartbeats, sim time. Each test uses its own DDS domain or shared-memory prefix.

use std::{
    io::Write,
    process::{Child, Command, Output, Stdio},
    time::Duration,
};

const RPL: &str = env!("CARGO_BIN_EXE_rpl");

fn rpl(args: &[&str]) -> Command {
    let mut c = Command::new(RPL);
    c.args(args).env_remove("ROS_DOMAIN_ID").env("RUST_LOG", "warn,rustdds=off,ros2_client=off");
    c
}

fn spawn(args: &[&str]) -> Child {
    rpl(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn rpl")
}

fn finish(child: Child) -> Output {
    child.wait_with_output().expect("wait rpl")
}

/// Stops a node the way a launcher does (SIGTERM), so it leaves DDS and shared memory cleanly;
/// kills it only if it does not exit.
fn terminate(mut child: Child) -> Output {
    let _ = Command::new("kill").arg("-TERM").arg(child.id().to_string()).status();
    for _ in 0..100 {
        if child.try_wait().ok().flatten().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    if child.try_wait().ok().flatten().is_none() {
        let _ = child.kill();
    }
    finish(child)
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn config_error_names_the_file_and_the_key() {
    let dir = std::env::temp_dir().join(format!("rpl-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("bad.yaml");
    std::fs::File::create(&path)
        .and_then(|mut f| {
            f.write_all(b"runtime:\n  dds:\n    network: loopback\n  heartbeat_perid: 2\n")
        })
        .expect("write");
    let out = rpl(&["topic", "echo", "/x", "std_msgs/msg/String", "--config"])
        .arg(&path)
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains(&format!("{}: key `runtime.heartbeat_perid`", path.display())), "{err}");
    assert!(err.contains("unknown field"), "{err}");

    let out =
        rpl(&["topic", "echo", "/x", "std_msgs/msg/String", "--set", "runtime.dds.domain_id=999"])
            .output()
            .expect("run");
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("key `runtime.dds.domain_id`: must be 0..=232, got 999"), "{err}");
}

#[test]
fn unknown_type_is_a_clear_error() {
    let out = rpl(&["msg", "show", "unitree_hg/msg/LowCmdd"]).output().expect("run");
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("unknown message type `unitree_hg/msg/LowCmdd`"));
}

fn round_trip(extra: &[&str], topic: &str) {
    let mut echo_args =
        vec!["topic", "echo", topic, "std_msgs/msg/String", "--count", "3", "--timeout", "20"];
    echo_args.extend_from_slice(extra);
    let echo = spawn(&echo_args);
    std::thread::sleep(Duration::from_millis(300));
    let mut pub_args = vec![
        "topic",
        "pub",
        topic,
        "std_msgs/msg/String",
        r#"{"data":"hello"}"#,
        "--count",
        "100",
        "--rate",
        "20",
    ];
    pub_args.extend_from_slice(extra);
    let publisher = spawn(&pub_args);
    let out = finish(echo);
    let pub_out = terminate(publisher);
    assert!(pub_out.status.success(), "publisher on SIGTERM: {}", text(&pub_out.stderr));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let lines: Vec<String> = text(&out.stdout).lines().map(String::from).collect();
    assert_eq!(lines, vec![r#"{"data":"hello"}"#; 3]);
}

#[test]
fn dds_topic_between_two_processes() {
    round_trip(&["--network", "loopback", "--domain-id", "61"], "/rpl_test/dds");
}

#[test]
fn shared_memory_topic_between_two_processes() {
    let topic = format!("/rpl_test/shm{}", std::process::id());
    let topics = format!("runtime.shm.topics=[{topic}]");
    // Both ends put the topic on shared memory (the next test shows such a publisher is not on
    // DDS at all).
    let extra =
        ["--network", "loopback", "--domain-id", "62", "--set", &topics, "--set", SHM_PREFIX];
    round_trip(&extra, &topic);
}

const SHM_PREFIX: &str = "runtime.shm.prefix=rpltest_";

#[test]
fn shared_memory_and_dds_do_not_mix() {
    // A publisher on shared memory is not seen by a DDS subscriber of the same topic.
    let topic = format!("/rpl_test/mix{}", std::process::id());
    let topics = format!("runtime.shm.topics=[{topic}]");
    let net = ["--network", "loopback", "--domain-id", "63"];
    let mut echo_args = vec!["topic", "echo", &topic, "std_msgs/msg/String", "--count", "1"];
    echo_args.extend(["--timeout", "3"]);
    echo_args.extend(net);
    let echo = spawn(&echo_args);
    let mut pub_args = vec!["topic", "pub", &topic, "std_msgs/msg/String", r#"{"data":"x"}"#];
    pub_args.extend(["--count", "100", "--rate", "20", "--set", &topics, "--set", SHM_PREFIX]);
    pub_args.extend(net);
    let publisher = spawn(&pub_args);
    let out = finish(echo);
    terminate(publisher);
    assert_eq!(out.status.code(), Some(2), "the DDS reader must time out: {}", text(&out.stderr));
    assert!(text(&out.stdout).is_empty());
}

#[test]
fn nodes_publish_heartbeats_stamped_with_sim_time() {
    let net = ["--network", "loopback", "--domain-id", "64"];
    // A node on sim time (the echo tool, listening to an unused topic) ...
    let sim_node = spawn(&[
        "topic",
        "echo",
        "/rpl_test/none",
        "std_msgs/msg/String",
        "--use-sim-time",
        "--set",
        "runtime.heartbeat_period=0.2",
        net[0],
        net[1],
        net[2],
        net[3],
    ]);
    // ... a /clock source at sim time 42 s ...
    let clock = spawn(&[
        "topic",
        "pub",
        "/clock",
        "rosgraph_msgs/msg/Clock",
        r#"{"clock":{"sec":42,"nanosec":5}}"#,
        "--count",
        "0",
        "--rate",
        "50",
        net[0],
        net[1],
        net[2],
        net[3],
    ]);
    // ... and a reader of the heartbeats.
    let health = rpl(&[
        "topic",
        "echo",
        "/rpl/health",
        "rpl_msgs/msg/NodeHealth",
        "--qos",
        "command",
        "--count",
        "30",
        "--timeout",
        "20",
        net[0],
        net[1],
        net[2],
        net[3],
    ])
    .output()
    .expect("run");
    let sim_pid = sim_node.id().to_string();
    terminate(sim_node);
    terminate(clock);
    assert!(health.status.success(), "{}", text(&health.stderr));
    let beats: Vec<serde_json::Value> =
        text(&health.stdout).lines().map(|l| serde_json::from_str(l).expect("json")).collect();
    let mine: Vec<_> = beats
        .iter()
        .filter(|b| b["node"].as_str().is_some_and(|n| n.ends_with(&sim_pid)))
        .collect();
    assert!(mine.len() >= 3, "heartbeats of the sim-time node: {beats:?}");
    // Sequence numbers increase, and once /clock arrived the stamp is sim time.
    let seqs: Vec<u64> = mine.iter().map(|b| b["seq"].as_u64().expect("seq")).collect();
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "{seqs:?}");
    let last = mine.last().expect("last");
    assert_eq!(last["header"]["stamp"]["sec"], 42, "{last}");
    assert!(last["counter_names"].as_array().expect("names").iter().any(|n| n == "received"));
}
