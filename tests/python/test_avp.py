"""The Apple Vision Pro path from outside: a fake headset (avp_peer.py, a gRPC server on
avp_stream's own generated messages) streams a scripted operator; rpl-teleop connects as the
client and its commands, read over DDS with `rpl topic echo`, follow the motion: enable by both
pinches, a pinch-drag walks and turns, the arms follow the hands, a lost hand's arm goes home, a
fist stops. Also: the relay connects to a headset that comes up later and reconnects after one
restarts, and the whole stack walks in the sim for 20 s driven by the fake headset."""

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import yaml
from mcap.reader import make_reader

from conftest import REPO, bin_dir, echo_to_file, next_domain, realtime_attempts, release_bin_dir, stop_echo
from test_launch import launch_cmd
from test_teleop import start_states

PEER = Path(__file__).with_name("avp_peer.py")
HOME = yaml.safe_load((REPO / "config/teleop/avp.yaml").read_text())["arms"]["default"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def peer(port, script, log):
    p = subprocess.Popen([sys.executable, str(PEER), "--port", str(port), "--script", script],
                         stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30
    while '"listening"' not in Path(log.name).read_text():
        assert p.poll() is None and time.monotonic() < deadline, Path(log.name).read_text()
        time.sleep(0.05)
    return p


def teleop(tmp_path, port, net):
    log = open(tmp_path / "teleop.log", "w+")
    return subprocess.Popen([str(bin_dir() / "rpl-teleop"), "--config", str(REPO / "config/teleop/avp.yaml"),
                             "--set", f"avp.address=http://127.0.0.1:{port}", *net],
                            stdout=log, stderr=subprocess.STDOUT, text=True)


def stamp(c):
    s = c["header"]["stamp"]
    return s["sec"] + s["nanosec"] * 1e-9


def test_the_relay_follows_a_scripted_headset(tmp_path):
    port = free_port()
    net = ["--network", "loopback", "--domain-id", str(next_domain())]
    head = peer(port, "interop", open(tmp_path / "peer.log", "w+"))
    relay = teleop(tmp_path, port, net)
    loco = echo_to_file("/rpl/cmd/locomotion", "rpl_msgs/msg/LocomotionCommand", net, tmp_path / "loco.jsonl")
    upper = echo_to_file("/rpl/cmd/upper_body", "rpl_msgs/msg/UpperBodyCommand", net, tmp_path / "upper.jsonl")
    try:
        pub = start_states(11.0, net, tmp_path / "teleop.log")  # then the operator starts
        head.stdin.write("go\n")
        head.stdin.flush()
        assert pub.wait(timeout=60) == 0, pub.stderr.read()
    finally:
        relay.send_signal(signal.SIGTERM)
        relay.wait(timeout=30)
        cmds, arms = stop_echo(loco), stop_echo(upper)
        head.kill()
        head.wait()
    log = (tmp_path / "teleop.log").read_text()
    assert "headset connected" in log, log[-2000:]
    phases = [json.loads(l)["phase"] for l in (tmp_path / "peer.log").read_text().splitlines() if '"phase"' in l]
    assert phases[:8] == ["enable", "open", "walk", "turn", "release", "right_lost", "fist", "idle"], phases

    # Locomotion: walk forward, then turn left, then stop in stance.
    walk = [i for i, c in enumerate(cmds) if c["mode"] == 1 and c["vx"] > 0.3]
    assert walk, "the drag walked the robot forward"
    turn = [i for i, c in enumerate(cmds) if c["mode"] == 1 and c["yaw_rate"] > 0.15]
    assert turn and turn[0] > walk[0], "then the sideways drag turned it left"
    assert all(abs(cmds[i]["yaw_rate"]) < 0.05 for i in walk if i < turn[0] - 10), "no turn before the turn"
    v = [(stamp(c), c["vx"]) for c in cmds]
    assert all(b - a <= 0.8 * (tb - ta) + 1e-4 for (ta, a), (tb, b) in zip(v, v[1:])), "acceleration limit"
    assert cmds[-1]["mode"] == 0 and cmds[-1]["vx"] == 0.0, "ends in stance at rest"

    # Arms: 14 targets for motors 15..28; the right arm follows the circling hand, goes home when
    # the hand is lost (while the left arm still tracks its raised hand).
    assert arms and all(a["joint_indices"] == list(range(15, 29)) for a in arms)
    right = [a["q"][7:] for a in arms]
    left = [a["q"][:7] for a in arms]
    off = lambda q, home: max(abs(x - h) for x, h in zip(q, home))
    moving = [i for i, q in enumerate(right) if off(q, HOME[7:]) > 0.05]
    assert moving, "the right arm followed the circling hand"
    spread = max(max(q[j] for q in right) - min(q[j] for q in right) for j in range(7))
    assert spread > 0.1, f"the circle moved the right arm: {spread}"
    assert max(off(q, HOME[:7]) for q in left) > 0.05, "the left arm followed the drag"
    home_again = [i for i, (l, r) in enumerate(zip(left, right))
                  if i > moving[-1] // 2 and off(r, HOME[7:]) < 1e-3 and off(l, HOME[:7]) > 0.02]
    assert home_again, "the lost hand's arm went home while the other still tracked"
    assert off(right[-1], HOME[7:]) < 1e-3 and off(left[-1], HOME[:7]) < 1e-3, "stopped: both home"
    assert all(abs(x) < 3.2 for q in right + left for x in q)


def test_the_relay_connects_late_and_reconnects(tmp_path):
    """The headset comes up after the relay, then restarts: the relay connects and reconnects."""
    port = free_port()
    net = ["--network", "loopback", "--domain-id", str(next_domain())]
    relay = teleop(tmp_path, port, net)
    try:
        time.sleep(1.5)  # the relay is retrying with backoff
        logs = []
        for k in range(2):
            log = open(tmp_path / f"peer{k}.log", "w+")
            logs.append(Path(log.name))
            head = peer(port, "interop", log)
            deadline = time.monotonic() + 20
            # Both ends: the headset saw the call, and the relay had its answer (killed between
            # the two, the headset would leave the relay's call unanswered).
            while ('"client"' not in logs[-1].read_text()
                   or (tmp_path / "teleop.log").read_text().count("headset connected") < k + 1):
                assert time.monotonic() < deadline, f"no connection to headset #{k}"
                time.sleep(0.1)
            head.kill()
            head.wait()
    finally:
        relay.send_signal(signal.SIGTERM)
        relay.wait(timeout=30)
    assert (tmp_path / "teleop.log").read_text().count("headset connected") >= 2


def test_the_fake_headset_walks_the_falcon_g1_in_the_sim_for_20_s(tmp_path):
    """Closed loop: falcon_sim_avp in real time, the fake headset enabling, walking forward and
    turning by gesture with the arms following the hands; no fall, and the run records the
    teleop topics."""
    def attempt(k):
        port = free_port()
        head = peer(port, "walk", open(tmp_path / f"peer-{k}.log", "w+"))
        run_dir = tmp_path / f"run-{k}"
        log = tmp_path / f"launch-{k}.log"
        cmd = launch_cmd(run_dir, "--profile", "falcon_sim_avp", "--realtime", "--duration", "24",
                         "--set", f"teleop:avp.address=http://127.0.0.1:{port}", bins=release_bin_dir())
        out = open(log, "w+")
        p = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + 120
            while "sim ready" not in log.read_text():
                assert p.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
                time.sleep(0.1)
            head.stdin.write("go\n")
            head.stdin.flush()
            code = p.wait(timeout=200)
        finally:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                p.wait(timeout=60)
            head.kill()
            head.wait()
        return code, json.loads((run_dir / "summary.json").read_text()), log.read_text(), run_dir

    code, summary, log, run_dir = realtime_attempts(attempt)
    assert code == 0, log[-3000:]
    assert summary["outcome"] == "completed" and not summary["fell"], summary
    motion = summary["motion"]
    assert motion["path"] > 4.0, f"walked by gesture: {motion}"
    assert motion["yaw_change"] > 1.0, f"turned left by gesture: {motion}"
    seen = {}
    with open(run_dir / "recording.mcap", "rb") as f:
        for _, channel, _ in make_reader(f).iter_messages(topics=["/rpl/cmd/locomotion", "/rpl/cmd/upper_body"]):
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
    # 50 Hz for ~22 s (the relay starts publishing the arms at the enable gesture).
    assert seen.get("/rpl/cmd/locomotion", 0) > 1000 and seen.get("/rpl/cmd/upper_body", 0) > 800, seen
