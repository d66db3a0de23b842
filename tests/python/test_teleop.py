"""The teleop relay from outside, on DDS: robot states carrying a scripted G1 wireless remote
(enable, walk, left stick forward, then the remote goes silent) published with `rpl topic pub`;
rpl-teleop's locomotion commands, read with `rpl topic echo`, follow: nothing before enable and
walk, speed ramping under the acceleration limit toward the configured maximum, and a stop in
stance once the input stalls."""

import json
import signal
import subprocess
import time

import pytest

from conftest import REPO, bin_dir, rpl_bin
from test_launch import _domains

X, Y = 1 << 10, 1 << 11


def state(t, buttons=0, ly=0.0):
    sec = int(t)
    return json.dumps({
        "header": {"stamp": {"sec": sec, "nanosec": int(round((t - sec) * 1e9))}, "frame_id": ""},
        "tick": int(t * 500), "mode_machine": 5, "q": [0.0] * 29, "dq": [0.0] * 29, "tau_est": [0.0] * 29,
        "quaternion": [1.0, 0.0, 0.0, 0.0], "gyroscope": [0.0] * 3, "accelerometer": [0.0] * 3,
        "rpy": [0.0] * 3, "projected_gravity": [0.0, 0.0, -1.0],
        "remote": {"buttons": buttons, "lx": 0.0, "ly": ly, "rx": 0.0, "ry": 0.0}})


def start(tmp_path, net, *extra, stdin=None):
    """rpl-teleop with the remote config, and an echo of its commands."""
    log = open(tmp_path / "teleop.log", "w+")
    teleop = subprocess.Popen([str(bin_dir() / "rpl-teleop"), *extra, "--config",
                               str(REPO / "config/teleop/g1_remote.yaml"), *net],
                              stdin=stdin, stdout=log, stderr=subprocess.STDOUT, text=True)
    echo = subprocess.Popen([str(rpl_bin()), "topic", "echo", "/rpl/cmd/locomotion",
                             "rpl_msgs/msg/LocomotionCommand", "--qos", "command", *net],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    return teleop, echo


def stop(teleop, echo):
    """Stops both; returns the commands the echo printed."""
    teleop.send_signal(signal.SIGTERM)
    teleop.wait(timeout=30)
    echo.send_signal(signal.SIGTERM)
    out, _ = echo.communicate(timeout=30)
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def publish_states(lines, net):
    pub = subprocess.run([str(rpl_bin()), "topic", "pub", "/rpl/state", "rpl_msgs/msg/RobotState", "-",
                          "--rate", "100", "--count", str(len(lines)), "--wait-readers", "1", *net],
                         input="\n".join(lines) + "\n", capture_output=True, text=True, timeout=60)
    assert pub.returncode == 0, pub.stderr


def test_the_remote_walks_the_command_and_a_stalled_remote_stops_it(tmp_path):
    domain = str(next(_domains))
    net = ["--network", "loopback", "--domain-id", domain]
    teleop, echo = start(tmp_path, net)
    try:
        # 100 Hz states: idle 0.5 s with the stick forward (not enabled), X (enable), Y (walk),
        # then 2 s of full forward stick, then nothing (the remote stalls).
        lines = []
        t = 1.0
        for k in range(300):
            buttons = X if 50 <= k < 55 else Y if 60 <= k < 65 else 0
            lines.append(state(t, buttons, ly=1.0))
            t += 0.01
        publish_states(lines, net)
        time.sleep(2.0)  # the stall: teleop eases down on its own clock
    finally:
        cmds = stop(teleop, echo)
    stamped = [(c["header"]["stamp"]["sec"] + c["header"]["stamp"]["nanosec"] * 1e-9, c) for c in cmds]
    before = [c for s, c in stamped if 1.0 <= s < 1.5]
    assert before and all(c["mode"] == 0 and c["vx"] == 0.0 for c in before), "nothing before enable and walk"
    walking = [(s, c) for s, c in stamped if 1.7 <= s <= 3.99]
    assert walking and all(c["mode"] == 1 for _, c in walking)
    vx = [c["vx"] for _, c in walking]
    assert all(b - a <= 0.8 * 0.02 + 1e-4 for a, b in zip(vx, vx[1:])), "acceleration limit"
    assert abs(vx[-1] - 0.8) < 1e-3, f"reaches the full-stick speed: {vx[-1]}"
    assert cmds[-1]["mode"] == 0 and cmds[-1]["vx"] == 0.0, "a stalled remote ends in stance at rest"


def test_keys_on_stdin_drive_the_command_and_closing_stdin_stops_it(tmp_path):
    """`rpl-teleop --keyboard` (the sim's terminal source): x, y and four w's walk at full
    forward speed on the robot's state time; closing stdin is a stalled input: stance at rest."""
    domain = str(next(_domains))
    net = ["--network", "loopback", "--domain-id", domain]
    teleop, echo = start(tmp_path, net, "--keyboard", stdin=subprocess.PIPE)
    try:
        teleop.stdin.write("xywwww")
        teleop.stdin.flush()
        publish_states([state(1.0 + 0.01 * k) for k in range(300)], net)  # the remote itself idle
        teleop.stdin.close()
        time.sleep(2.0)
    finally:
        cmds = stop(teleop, echo)
    walking = [c for c in cmds if c["mode"] == 1]
    assert walking, "the keys enabled teleop and walk"
    assert max(c["vx"] for c in walking) == pytest.approx(0.8, abs=1e-3), "four w's: full stick"
    assert cmds[-1]["mode"] == 0 and cmds[-1]["vx"] == 0.0, "closed stdin: stance at rest"
