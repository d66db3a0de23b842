"""The MCAP recorder from outside: a sim run's recording opens in two independent readers (the
`mcap` + `mcap-ros2-support` packages and `rosbags`), in the layout `ros2 bag record -s mcap`
writes, with what the robot did in it; a recorder killed mid-run leaves a file that is readable
up to its last complete chunk, the run fails naming it, and `rpl-mcap recover` turns the file
into a complete, indexed one.
"""

import json
import subprocess
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Message
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from conftest import REPO, bin_dir, next_domain, recorder, running, wait_recorded
from test_launch import kill_mid_run, launch, read_csv


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("rec") / "stand"
    code, summary, out = launch(run_dir, "--profile", "falcon_sim", "--scenario", "falcon_stand")
    assert code == 0, out[-4000:]
    return run_dir, summary


def test_a_recording_is_a_ros2_bag_both_readers_decode(recorded):
    run_dir, summary = recorded
    assert summary["recording"] == "recording.mcap"
    path = run_dir / "recording.mcap"
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        s = reader.get_summary()
        assert {c.message_encoding for c in s.channels.values()} == {"cdr"}
        assert {x.encoding for x in s.schemas.values()} == {"ros2msg"}
        odom = next(x for x in s.schemas.values() if x.name == "nav_msgs/msg/Odometry").data.decode()
        assert f"{'=' * 80}\nMSG: std_msgs/Header\n" in odom, "dependencies as ros2 bag writes them"
        topics = {c.topic for c in s.channels.values()}
        assert {"/lowstate", "/lowcmd", "/rpl/state", "/rpl/action/lower", "/clock"} <= topics
        meta = {m.name: m.metadata for m in reader.iter_metadata()}["rpl_recorder"]
        assert meta["policy"] == "falcon_g1_29dof" and meta["scenario"] == "falcon_stand"
        assert meta["git_revision"] != ""
        counts, lowstate = {}, {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/lowstate":
                lowstate[decoded.tick] = [m.q for m in decoded.motor_state[:29]]
    with AnyReader([path]) as r:
        theirs = {c.topic: c.msgcount for c in r.connections}
        decoded = sum(1 for conn, _, raw in r.messages() if r.deserialize(raw, conn.msgtype) is not None)
    assert {k: v for k, v in theirs.items() if v} == counts, "both readers see the same messages"
    assert decoded == sum(counts.values())
    # What the robot did is in it: the recorded joint angles are the trajectory's.
    header, traj = read_csv(run_dir / "trajectory.csv")
    q0 = header.index("q_left_hip_pitch_joint")
    ticks = np.round(traj[:, 0] / 0.005).astype(int)
    for i, k in enumerate(ticks):
        assert np.allclose(np.float32(lowstate[k]), np.float32(traj[i, q0:q0 + 29]), atol=0), k
    # Nothing the sim, the bridge and the policy published is missing: one LowState, clock,
    # ground truth and robot state per tick, one target pair per control step. (A keep-last-1
    # writer used to lose ~1 % of them whenever RustDDS deferred a send: see ARCHITECTURE.)
    ticks_run = summary["last_tick"] + 1
    for topic in ("/lowstate", "/clock", "/rpl/sim/ground_truth", "/rpl/state"):
        assert counts[topic] == ticks_run, (topic, counts[topic], ticks_run)
    for topic in ("/rpl/action/lower", "/rpl/action/upper"):
        assert counts[topic] == summary["control_steps"], (topic, counts[topic], summary["control_steps"])
    recorder = next(n for n in summary["nodes"] if n["name"] == "recorder")
    assert recorder["counters"]["written"] == sum(counts.values())
    assert recorder["counters"]["dropped_queue_full"] == 0


def test_a_killed_recorder_leaves_a_readable_file_and_fails_the_run(tmp_path):
    run_dir = tmp_path / "kill-recorder"
    code, out, _ = kill_mid_run(run_dir, "recorder", 250, tmp_path / "stderr")
    assert code == 1, out
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["failure"] == "node recorder killed by signal 9 (SIGKILL)"
    # No summary section: read it as a stream, up to where it was cut.
    path = run_dir / "recording.mcap"
    stream, cut = {}, False
    decoder = DecoderFactory()
    schemas, channels = {}, {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                kind = type(record).__name__
                if kind == "Schema":
                    schemas[record.id] = record
                elif kind == "Channel":
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    assert decoder.decoder_for("cdr", schemas[channel.schema_id])(record.data) is not None
                    stream[channel.topic] = stream.get(channel.topic, 0) + 1
        except Exception:  # the cut-off last chunk
            cut = True
    # Chunks are closed at least every second: most of what came before the kill is there.
    assert stream.get("/lowstate", 0) > 400, f"{stream} readable (cut: {cut})"
    # `rpl-mcap recover` makes it a complete, indexed file with every one of those messages,
    # which the indexed readers open.
    fixed = tmp_path / "fixed.mcap"
    p = subprocess.run([str(bin_dir() / "rpl-mcap"), "recover", str(path), "-o", str(fixed)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert f"{sum(stream.values())} messages" in p.stdout, p.stdout
    with open(fixed, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        s = reader.get_summary()
        counts = {s.channels[c].topic: n for c, n in s.statistics.channel_message_counts.items() if n}
        assert counts == stream
        assert sum(1 for _ in reader.iter_decoded_messages()) == sum(stream.values())
        assert {m.name for m in reader.iter_metadata()} == {"rpl_recorder"}
    with AnyReader([fixed]) as r:
        assert {c.topic: c.msgcount for c in r.connections if c.msgcount} == stream
    info = subprocess.run([str(bin_dir() / "rpl-mcap"), "info", str(fixed)], capture_output=True, text=True)
    assert info.returncode == 0 and "/lowstate" in info.stdout, info.stderr
    info = subprocess.run([str(bin_dir() / "rpl-mcap"), "info", str(path)], capture_output=True, text=True)
    assert info.returncode == 1 and "rpl-mcap recover" in info.stderr, info.stderr


def _actions(path):
    """(topic, state_tick) -> (joint indices, q, kp, kd) of the policy targets in a recording."""
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, m in reader.iter_decoded_messages(topics=["/rpl/action/lower", "/rpl/action/upper"]):
            out[(channel.topic, m.state_tick)] = (bytes(m.joint_indices), list(m.q), list(m.kp), list(m.kd))
    return out


def test_replaying_state_and_commands_into_a_fresh_policy_gives_identical_targets(tmp_path):
    """Record a lockstep walk; replay its robot state, commands and clock into a fresh policy
    node with `rpl-mcap play`, in lockstep with it (each recorded target pair is awaited from the
    live policy before the next state goes out); the targets it computes are bit-identical to
    the recorded ones."""
    run_dir = tmp_path / "walk"
    code, summary, out = launch(run_dir, "--profile", "falcon_sim", "--scenario", "falcon_walk_fwd",
                                "--duration", "4")
    assert code == 0, out[-4000:]
    recorded = _actions(run_dir / "recording.mcap")
    assert len(recorded) == 2 * summary["control_steps"] > 300
    domain = str(next_domain())
    net = ["--domain-id", domain, "--network", "loopback"]
    with running(tmp_path, {
        "recorder": recorder(tmp_path, "replayed", [("/rpl/action/lower", "rpl_msgs/msg/JointTargets", None),
                                                    ("/rpl/action/upper", "rpl_msgs/msg/JointTargets", None)], net),
        "policy": ([bin_dir() / "rpl-policy", "--config", REPO / "config/policies/falcon_g1_29dof.yaml", *net,
                    "--use-sim-time", "--set", "node.command_timing=stamped",
                    "--set", "node.lockstep.wait_for_commands=true"], None),
    }):
        play = subprocess.run([str(bin_dir() / "rpl-mcap"), "play", str(run_dir / "recording.mcap"),
                               "--topic", "/rpl/state", "--topic", "/rpl/cmd/locomotion",
                               "--topic", "/rpl/cmd/upper_body", "--topic", "/clock",
                               "--await", "/rpl/action/lower", "--await", "/rpl/action/upper", "--rate", "0",
                               "--order", "publish",
                               "--wait-for-readers", "60", *net], capture_output=True, text=True, timeout=180)
        assert play.returncode == 0, play.stdout + play.stderr
        assert "(0 failed)" in play.stdout, play.stdout
        # The last targets reach the recorder.
        wait_recorded(tmp_path / "replayed.mcap", {t: sum(1 for k in recorded if k[0] == t)
                                                   for t in ("/rpl/action/lower", "/rpl/action/upper")})
    replayed = _actions(tmp_path / "replayed.mcap")
    assert set(replayed) == set(recorded), (len(replayed), len(recorded))
    differ = [k for k in recorded if replayed[k] != recorded[k]]
    assert not differ, f"{len(differ)} targets differ, first {differ[:3]}"


def test_export_gives_numpy_the_recorded_fields(recorded, tmp_path):
    run_dir, summary = recorded
    out = tmp_path / "episode.npz"
    p = subprocess.run([str(bin_dir() / "rpl-mcap"), "export", str(run_dir / "recording.mcap"),
                        "--topic", "/rpl/state", "--topic", "/lowstate", "--topic", "/rpl/action/lower", "-o", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    data = np.load(out)
    ticks = summary["last_tick"] + 1
    assert data["rpl/state/q"].shape == (ticks, 29)
    assert data["lowstate/motor_state.q"].shape == (ticks, 35)
    assert np.all(np.diff(data["rpl/state/log_time"].astype(np.int64)) >= 0)
    assert data["rpl/action/lower/q"].shape[0] == summary["control_steps"]
    # The same values an independent reader decodes.
    with open(run_dir / "recording.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        q = np.array([list(m.q) for _, _, _, m in reader.iter_decoded_messages(topics=["/rpl/state"])])
    assert np.array_equal(np.float32(data["rpl/state/q"]), np.float32(q))
    assert np.array_equal(data["rpl/state/tick"], np.arange(ticks))


def test_discover_records_every_topic_the_graph_publishes(tmp_path):
    """With `discover: true` and no topic list, the recorder finds the graph's topics by
    discovery and records them (each from the moment it was found); split every 2 s of sim time,
    the files are each a complete bag that both readers open and decode."""
    run_dir = tmp_path / "discover"
    code, summary, out = launch(run_dir, "--profile", "falcon_sim", "--scenario", "falcon_stand",
                                "--set", "recorder:recorder.discover=true", "--set", "recorder:recorder.topics=[]",
                                "--set", "recorder:recorder.split.max_duration=2")
    assert code == 0, out[-4000:]
    files = [run_dir / "recording.mcap", run_dir / "recording_1.mcap", run_dir / "recording_2.mcap"]
    assert sorted(run_dir.glob("*.mcap")) == sorted(files)
    counts = {}
    for path in files:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            assert {m.name for m in reader.iter_metadata()} == {"rpl_recorder"}
            mine = {}
            for _, channel, _, decoded in reader.iter_decoded_messages():
                assert decoded is not None
                mine[channel.topic] = mine.get(channel.topic, 0) + 1
        with AnyReader([path]) as r:
            assert {c.topic: c.msgcount for c in r.connections if c.msgcount} == mine, path
            assert sum(1 for c, _, raw in r.messages() if r.deserialize(raw, c.msgtype) is not None) == sum(mine.values())
        for k, v in mine.items():
            counts[k] = counts.get(k, 0) + v
    for topic in ("/lowstate", "/lowcmd", "/rpl/state", "/rpl/action/lower", "/rpl/cmd/locomotion", "/clock",
                  "/rpl/sim/ground_truth", "/rpl/bridge/status", "/rpl/health"):
        assert counts.get(topic, 0) > 0, (topic, counts)
    # The sim starts last; what it sent before the recorder found its writers is not there.
    assert counts["/lowstate"] >= 0.5 * (summary["last_tick"] + 1), counts
