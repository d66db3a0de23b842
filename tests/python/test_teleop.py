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

from conftest import REPO, bin_dir, echo_to_file, next_domain, rpl_bin, stop_echo, wait_echoed

X, Y = 1 << 10, 1 << 11


def state(t, buttons=0, ly=0.0):
    sec = int(t)
    return json.dumps({
        "header": {"stamp": {"sec": sec, "nanosec": int(round((t - sec) * 1e9))}, "frame_id": ""},
        "tick": int(t * 500), "mode_machine": 5, "q": [0.0] * 29, "dq": [0.0] * 29, "tau_est": [0.0] * 29,
        "quaternion": [1.0, 0.0, 0.0, 0.0], "gyroscope": [0.0] * 3, "accelerometer": [0.0] * 3,
        "rpy": [0.0] * 3, "projected_gravity": [0.0, 0.0, -1.0],
        "remote": {"buttons": buttons, "lx": 0.0, "ly": ly, "rx": 0.0, "ry": 0.0}})


def walked_then_stopped(cmds):
    """Some command walked, and the last one is stance at rest."""
    return any(c["mode"] == 1 for c in cmds) and cmds[-1]["mode"] == 0 and cmds[-1]["vx"] == 0.0


def start(tmp_path, net, *extra, stdin=None, config="g1_remote.yaml"):
    """rpl-teleop with `config/teleop/<config>`, and an echo of its commands."""
    log = open(tmp_path / "teleop.log", "w+")
    teleop = subprocess.Popen([str(bin_dir() / "rpl-teleop"), *extra, "--config",
                               str(REPO / "config/teleop" / config), *net],
                              stdin=stdin, stdout=log, stderr=subprocess.STDOUT, text=True)
    echo = echo_to_file("/rpl/cmd/locomotion", "rpl_msgs/msg/LocomotionCommand", net, tmp_path / "loco.jsonl")
    return teleop, echo


def stop(teleop, echo):
    """Stops both; returns the commands the echo printed."""
    teleop.send_signal(signal.SIGTERM)
    teleop.wait(timeout=30)
    return stop_echo(echo)


def start_states(seconds, net, log):
    """Publishes `seconds` of 100 Hz robot states (from t = 1 s) in the background and waits
    until the relay logging to `log` has its first one; returns the publisher."""
    lines = [state(1.0 + 0.01 * k) for k in range(int(seconds * 100))]
    pub = subprocess.Popen([str(rpl_bin()), "topic", "pub", "/rpl/state", "rpl_msgs/msg/RobotState", "-",
                            "--rate", "100", "--count", str(len(lines)), "--wait-readers", "1", *net],
                           stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    pub.stdin.write("\n".join(lines) + "\n")
    pub.stdin.close()
    deadline = time.monotonic() + 30
    while "first robot state" not in log.read_text():
        assert pub.poll() is None, f"the state publisher exited: {pub.stderr.read()}"
        assert time.monotonic() < deadline, "no states reached the relay"
        time.sleep(0.05)
    return pub


def publish_states(lines, net):
    pub = subprocess.run([str(rpl_bin()), "topic", "pub", "/rpl/state", "rpl_msgs/msg/RobotState", "-",
                          "--rate", "100", "--count", str(len(lines)), "--wait-readers", "1", *net],
                         input="\n".join(lines) + "\n", capture_output=True, text=True, timeout=60)
    assert pub.returncode == 0, pub.stderr


def test_the_remote_walks_the_command_and_a_stalled_remote_stops_it(tmp_path):
    domain = str(next_domain())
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
        # The stall: teleop eases down on its own clock.
        wait_echoed(echo, walked_then_stopped)
    finally:
        cmds = stop(teleop, echo)
    stamped = [(c["header"]["stamp"]["sec"] + c["header"]["stamp"]["nanosec"] * 1e-9, c) for c in cmds]
    before = [c for s, c in stamped if 1.0 <= s < 1.5]
    assert before and all(c["mode"] == 0 and c["vx"] == 0.0 for c in before), "nothing before enable and walk"
    walking = [(s, c) for s, c in stamped if 1.7 <= s <= 3.99]
    assert walking and all(c["mode"] == 1 for _, c in walking)
    # The acceleration limit (0.8 m/s^2) over each pair of commands received, by their stamps: a
    # command the echo missed must not read as a jump.
    assert all(b["vx"] - a["vx"] <= 0.8 * (tb - ta) + 1e-4 for (ta, a), (tb, b) in zip(walking, walking[1:])), \
        "acceleration limit"
    vx = [c["vx"] for _, c in walking]
    assert abs(vx[-1] - 0.8) < 1e-3, f"reaches the full-stick speed: {vx[-1]}"
    assert cmds[-1]["mode"] == 0 and cmds[-1]["vx"] == 0.0, "a stalled remote ends in stance at rest"


def test_keys_on_stdin_drive_the_command_and_closing_stdin_stops_it(tmp_path):
    """`rpl-teleop --keyboard` (the sim's terminal source): x, y and four w's walk at full
    forward speed on the robot's state time; closing stdin is a stalled input: stance at rest."""
    domain = str(next_domain())
    net = ["--network", "loopback", "--domain-id", domain]
    teleop, echo = start(tmp_path, net, "--keyboard", stdin=subprocess.PIPE)
    try:
        teleop.stdin.write("xywwww")
        teleop.stdin.flush()
        publish_states([state(1.0 + 0.01 * k) for k in range(300)], net)  # the remote itself idle
        teleop.stdin.close()
        wait_echoed(echo, walked_then_stopped)
    finally:
        cmds = stop(teleop, echo)
    walking = [c for c in cmds if c["mode"] == 1]
    assert walking, "the keys enabled teleop and walk"
    assert max(c["vx"] for c in walking) == pytest.approx(0.8, abs=1e-3), "four w's: full stick"
    assert cmds[-1]["mode"] == 0 and cmds[-1]["vx"] == 0.0, "closed stdin: stance at rest"


def test_a_gamepad_walks_the_command_and_its_e_stop_reaches_the_bridge_topic(tmp_path):
    """`config/teleop/gamepad.yaml` with its device a FIFO standing in for /dev/input/event*:
    evdev records written to it (dead-man LB held, X enable, Y walk, left stick up) walk the
    command at full speed; unplugging (closing the FIFO) mid-walk stops the robot in stance; once
    plugged in again, B asks the bridge for an e-stop."""
    import os
    import struct
    domain = str(next_domain())
    net = ["--network", "loopback", "--domain-id", domain]
    fifo = tmp_path / "event-joystick"
    os.mkfifo(fifo)
    teleop, echo = start(tmp_path, net, "--set", f"gamepad.device={fifo}", "--set", "gamepad.reopen=0.1",
                         config="gamepad.yaml")
    requests = echo_to_file("/rpl/bridge/request", "rpl_msgs/msg/BridgeRequest", net, tmp_path / "req.jsonl")

    def ev(kind, code, value):
        return struct.pack("@qqHHi", 0, 0, kind, code, value)  # struct input_event, 64-bit

    try:
        dev = open(fifo, "wb", buffering=0)  # the pad is plugged in
        pub = start_states(6.0, net, tmp_path / "teleop.log")
        dev.write(ev(1, 310, 1) + ev(3, 1, -32768) + ev(1, 307, 1) + ev(0, 0, 0))
        time.sleep(0.1)
        dev.write(ev(1, 307, 0) + ev(1, 308, 1) + ev(0, 0, 0))
        time.sleep(1.5)
        dev.close()  # unplugged while walking
        time.sleep(1.5)
        dev = open(fifo, "wb", buffering=0)  # plugged in again
        time.sleep(0.2)
        dev.write(ev(1, 305, 1) + ev(0, 0, 0))  # B: e-stop
        time.sleep(0.3)
        dev.close()
        assert pub.wait(timeout=60) == 0, pub.stderr.read()
    finally:
        cmds = stop(teleop, echo)
        reqs = stop_echo(requests)
    assert "gamepad connected" in (tmp_path / "teleop.log").read_text()
    walking = [i for i, c in enumerate(cmds) if c["mode"] == 1]
    assert walking and max(cmds[i]["vx"] for i in walking) == pytest.approx(0.8, abs=1e-3), "full stick forward"
    stamp = lambda m: m["header"]["stamp"]["sec"] + m["header"]["stamp"]["nanosec"] * 1e-9
    assert reqs and all(r["request"] == 4 and "Gamepad" in r["reason"] for r in reqs), reqs
    t_estop = stamp(reqs[0])
    after_unplug = [c for c in cmds[walking[-1] + 1:] if stamp(c) < t_estop]
    assert after_unplug and after_unplug[-1]["mode"] == 0 and after_unplug[-1]["vx"] == 0.0, \
        "unplugged: stance at rest before the e-stop"
    assert stamp(reqs[-1]) - t_estop <= 0.5 + 1e-6, "the e-stop is repeated for 0.5 s"
