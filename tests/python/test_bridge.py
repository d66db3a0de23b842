"""The PD bridge from outside.

- Interop: a Python peer with Unitree's own IDL types and CRC (unitree_sdk2py) plays the robot:
  it publishes LowState and checks every LowCmd the bridge sends (CRC, mode_machine echoed,
  motor modes, gains, finite values), through zero torque and the start-up ramp requested with
  the wireless remote.
- Fault injection against the sim (real time, the whole robot-side graph: sim, bridge, policy):
  NaN targets never reach rt/lowcmd, corrupt LowState frames are ignored and counted, stopping the
  policy mid-walk gives damping within the watchdog limit with no target jump, and a killed and
  restarted bridge re-acquires the robot state and starts again from zero torque.
- Stopped and continued (SIGSTOP/SIGCONT, as a debugger or Ctrl-Z does), which ends RustDDS's
  event loop, the bridge exits with an error naming the lost DDS thread instead of running on
  deaf and mute.
"""

import json
import math
import os
import signal
import struct
import subprocess
import threading
import time

import pytest

from conftest import REPO, bin_dir, next_domain, release_bin_dir, wait_until
from cyclone_peer import (
    CRC, FAULT_TARGETS_STALE, STATE_ACTIVE, STATE_DAMPING, BridgeStatus_,
    DataReader, DataWriter, DomainParticipant, Header_, IMUState_, JointTargets_, LocomotionCommand_, LowCmd_,
    LowState_, MotorState_, Time_, Topic,
)
from cyclonedds.qos import Policy, Qos

BRIDGE_CFG = REPO / "config" / "bridge" / "g1_29dof.yaml"
SIM_CFG = REPO / "config" / "sim" / "falcon_g1_29dof.yaml"
POLICY_CFG = REPO / "config" / "policies" / "falcon_g1_29dof.yaml"
HOLD_KP = [100, 100, 100, 200, 20, 20] * 2 + [300] * 3 + [90, 60, 20, 60, 4, 4, 4] * 2


def matched(writer, timeout=15):
    """Waits until the writer sees a reader, then lets the reader's side of the match settle
    (a best-effort reader drops what arrives before it knows the writer)."""
    end = time.monotonic() + timeout
    while not writer.get_matched_subscriptions():
        assert time.monotonic() < end, "no reader matched"
        time.sleep(0.02)
    time.sleep(0.5)


def take_until(reader, got, n, timeout=5.0):
    """Takes from `reader` into `got` until it holds `n` samples or `timeout` s pass."""
    end = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < end:
        got += reader.take(512)
        time.sleep(0.01)


def start(name, *args, log=None, bins=None):
    return subprocess.Popen([str((bins or bin_dir()) / name), *args], stdout=subprocess.DEVNULL,
                            stderr=log or subprocess.DEVNULL)


def stop(p, sig=signal.SIGTERM):
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def lowstate(q, mode_machine=7, buttons=0):
    remote = [0] * 40
    remote[2:4] = list(struct.pack("<H", buttons))
    s = LowState_(
        version=[0, 0], mode_pr=0, mode_machine=mode_machine, tick=0,
        imu_state=IMUState_(quaternion=[1.0, 0.0, 0.0, 0.0], gyroscope=[0.0] * 3, accelerometer=[0.0, 0.0, 9.81],
                            rpy=[0.0] * 3, temperature=0),
        motor_state=[MotorState_(mode=1, q=float(q[i]) if i < 29 else 0.0, dq=0.0, ddq=0.0, tau_est=0.0,
                                 temperature=[0, 0], vol=0.0, sensor=[0, 0], motorstate=0, reserve=[0] * 4)
                     for i in range(35)],
        wireless_remote=remote, reserve=[0] * 4, crc=0)
    s.crc = CRC().Crc(s)
    return s


def check_lowcmd(c, mode_machine):
    assert c.crc == CRC().Crc(c), "Unitree's CRC must accept every LowCmd"
    assert c.mode_machine == mode_machine, "mode_machine is echoed from LowState"
    assert all(m.mode == 1 for m in c.motor_cmd[:29]) and all(m.mode == 0 for m in c.motor_cmd[29:])
    vals = [v for m in c.motor_cmd for v in (m.q, m.dq, m.tau, m.kp, m.kd)]
    assert all(math.isfinite(v) for v in vals)
    assert all(m.dq == 0.0 and m.tau == 0.0 for m in c.motor_cmd)


def test_bridge_against_a_unitree_sdk_robot_peer():
    domain = next_domain()
    bridge = start("rpl-bridge", "--config", str(BRIDGE_CFG), "--network", "loopback", "--domain-id", str(domain),
                   "--set", "bridge.ramp_time=0.5")
    try:
        dp = DomainParticipant(domain)
        w = DataWriter(dp, Topic(dp, "rt/lowstate", LowState_))
        r = DataReader(dp, Topic(dp, "rt/lowcmd", LowCmd_), qos=Qos(Policy.History.KeepLast(512)))
        end = time.monotonic() + 15
        while not (w.get_matched_subscriptions() and r.get_matched_publications()) and time.monotonic() < end:
            time.sleep(0.02)
        q0 = [0.05 * (i % 5) - 0.1 for i in range(29)]
        # Zero torque until asked.
        got = []
        for k in range(100):
            w.write(lowstate(q0))
            time.sleep(0.005)
            got += r.take(64)
        take_until(r, got, 100)
        assert len(got) >= 80, f"one LowCmd per LowState: {len(got)} for 100"
        for c in got:
            check_lowcmd(c, 7)
            assert all(m.kp == 0.0 and m.kd == 0.0 for m in c.motor_cmd[:29]), "zero torque"
        # Start on the remote: the ramp begins at the measured pose with the hold gains.
        ramp = []
        for k in range(200):
            w.write(lowstate(q0, buttons=4 if k >= 2 else 0))  # bit 2 = start
            time.sleep(0.005)
            ramp += r.take(64)
        take_until(r, ramp, 200)
        gained = [c for c in ramp if c.motor_cmd[3].kp > 0]
        assert gained, "the start button starts the ramp"
        for c in ramp:
            check_lowcmd(c, 7)
        first = gained[0]
        assert all(abs(first.motor_cmd[i].q - q0[i]) < 0.05 for i in range(29)), "no jump at the ramp start"
        assert [m.kp for m in first.motor_cmd[:29]] == [float(k) for k in HOLD_KP]
        # The ramp moves toward the default pose (knee 0.3).
        assert gained[-1].motor_cmd[3].q > first.motor_cmd[3].q
    finally:
        stop(bridge)


class Recorder(threading.Thread):
    """Collects LowCmd and BridgeStatus from a participant in the background."""

    def __init__(self, dp):
        super().__init__(daemon=True)
        self.cmds = DataReader(dp, Topic(dp, "rt/lowcmd", LowCmd_), qos=Qos(Policy.History.KeepLast(2048)))
        self.status = DataReader(dp, Topic(dp, "rt/rpl/bridge/status", BridgeStatus_),
                                 qos=Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(256)))
        self.lowcmd, self.states = [], []
        self.lock = threading.Lock()
        self.running = True

    def run(self):
        while self.running:
            cmds = self.cmds.take(2048)
            sts = self.status.take(256)
            now = time.monotonic()
            with self.lock:
                self.lowcmd += [(now, c) for c in cmds]
                self.states += [(now, s) for s in sts]
            time.sleep(0.002)

    def latest_state(self):
        with self.lock:
            return self.states[-1][1] if self.states else None

    def wait_state(self, state, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            s = self.latest_state()
            if s is not None and s.state == state:
                return time.monotonic()
            time.sleep(0.01)
        s = self.latest_state()
        pytest.fail(f"bridge never reached state {state} (last: {s.state if s else None}, {s.reason if s else ''})")


class HostStall(Exception):
    """The bridge damped on a stale robot state while the sim ran: only a host that held the sim
    or the bridge past the 50 ms watchdog does that (conftest.host_stall)."""


def _still_active(rec, what):
    st = rec.latest_state()
    if st.state == STATE_DAMPING and "robot state stale" in st.reason:
        raise HostStall(f"{what}: damped on a stale robot state")
    assert st.state == STATE_ACTIVE, what


def test_fault_injection_against_the_sim(tmp_path):
    """The faults in order; a run the host stalled before the first fault it injects itself (the
    bridge damped on a stale robot state with the sim running) is run again, up to three times."""
    stalls = []
    for k in range(3):
        (tmp_path / str(k)).mkdir()
        try:
            return _fault_injection(tmp_path / str(k))
        except HostStall as e:
            stalls.append(str(e))
            print(f"fault-injection attempt {k + 1}: the host stalled ({e}); running again")
    pytest.fail(f"all 3 attempts ended on a host stall: {stalls}")


def _fault_injection(tmp_path):
    # The graph walks in real time: release binaries, as users run it (a debug policy on a
    # loaded 2-core machine missed its deadlines and the robot fell before the faults began).
    rel = release_bin_dir()
    domain = next_domain()
    net = ["--network", "loopback", "--domain-id", str(domain)]
    sim = start("rpl-sim", "--config", str(SIM_CFG), *net, "--set", "sim.mode=realtime", bins=rel)
    bridge_args = ["--config", str(BRIDGE_CFG), *net, "--set", "bridge.ramp_time=0.3", "--set", "bridge.auto_start=true",
                   "--set", "bridge.auto_activate=true", "--set", "bridge.remote=false"]
    bridge = start("rpl-bridge", *bridge_args, bins=rel)
    policy = start("rpl-policy", "--config", str(POLICY_CFG), *net, bins=rel)
    procs = [sim, bridge, policy]
    try:
        dp = DomainParticipant(domain)
        rec = Recorder(dp)
        rec.start()
        cmd_w = DataWriter(dp, Topic(dp, "rt/rpl/cmd/locomotion", LocomotionCommand_))
        walk = LocomotionCommand_(header=Header_(stamp=Time_(0, 0), frame_id=""), mode=1, vx=0.4, vy=0.0, yaw_rate=0.0,
                                  base_height=0.75, waist_yaw=0.0, waist_roll=0.0, waist_pitch=0.0)
        rec.wait_state(STATE_ACTIVE, 30)
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            cmd_w.write(walk)
            time.sleep(0.05)
        # 1. NaN targets among the policy's.
        tw = DataWriter(dp, Topic(dp, "rt/rpl/action/lower", JointTargets_))
        matched(tw)
        before = rec.latest_state().targets_rejected
        for k in range(20):
            tw.write(JointTargets_(header=Header_(stamp=Time_(0, 0), frame_id=""), state_stamp=Time_(0, 0), state_tick=0,
                                   source="attacker", joint_indices=list(range(15)), q=[math.nan] * 15, kp=[], kd=[]))
            cmd_w.write(walk)
            time.sleep(0.02)
        wait_until(lambda: rec.latest_state().targets_rejected >= before + 20, 10,
                   lambda: f"20 NaN targets rejected ({rec.latest_state().targets_rejected - before} were)")
        _still_active(rec, "NaN targets must not disturb the bridge")
        # 2. Corrupt LowState frames alongside the sim's.
        lw = DataWriter(dp, Topic(dp, "rt/lowstate", LowState_))
        matched(lw)
        before = rec.latest_state().lowstate_rejected
        for k in range(20):
            bad = lowstate([2.5] * 29, mode_machine=5)
            bad.crc ^= 0x5A5A
            lw.write(bad)
            cmd_w.write(walk)
            time.sleep(0.02)
        wait_until(lambda: rec.latest_state().lowstate_rejected >= before + 20, 10,
                   lambda: f"20 corrupt LowStates rejected ({rec.latest_state().lowstate_rejected - before} were)")
        _still_active(rec, "corrupt frames must not disturb the bridge")
        # 3. Stop the policy mid-walk.
        for k in range(10):
            cmd_w.write(walk)
            time.sleep(0.05)
        t_kill = time.monotonic()
        policy.kill()
        policy.wait()
        t_damp = rec.wait_state(STATE_DAMPING, 5)
        assert t_damp - t_kill < 1.5, f"damping after {t_damp - t_kill:.2f} s (watchdog 0.31 s)"
        assert rec.latest_state().faults & FAULT_TARGETS_STALE

        def damping_sent():
            with rec.lock:
                return any(t >= t_damp and all(m.kp == 0.0 for m in c.motor_cmd[:29]) for t, c in rec.lowcmd)
        wait_until(damping_sent, 10, "a damping LowCmd after the damping status")
        with rec.lock:
            cmds = [c for _, c in rec.lowcmd]
        assert cmds
        for c in cmds:
            assert all(math.isfinite(m.q) and math.isfinite(m.kp) for m in c.motor_cmd), "NaN reached rt/lowcmd"
        held = [c for c in cmds if c.motor_cmd[3].kp > 0]
        for a, b in zip(held, held[1:]):
            jump = max(abs(a.motor_cmd[i].q - b.motor_cmd[i].q) for i in range(29))
            assert jump <= 1.0 + 1e-6, f"a LowCmd target jumped by {jump} rad"
        assert all(m.kp == 0.0 for m in cmds[-1].motor_cmd[:29]), "damping: kp = 0"
        # 4. Kill the bridge and start a new one: it re-acquires the state and starts from zero torque.
        bridge.kill()
        bridge.wait()
        log_path = tmp_path / "bridge.log"
        log = open(log_path, "w")
        bridge = start("rpl-bridge", *bridge_args, "--log-format", "json", "--log", "info", log=log, bins=rel)
        procs[1] = bridge
        # Its first transition, from its log: the robot lies where damping let it down, so the
        # ramp may last only until the tilt check sends it back to damping, too briefly for the
        # status reader to see.
        deadline = time.monotonic() + 20
        moves = []
        while not moves and time.monotonic() < deadline:
            time.sleep(0.1)
            lines = log_path.read_text().split("\n")[:-1]  # whole lines only
            events = [json.loads(line) for line in lines if line.startswith("{")]
            moves = [(e["from"], e["to"]) for e in events if e.get("message") == "bridge transition"]
        assert moves and moves[0] == ("ZeroTorque", "Ramp"), f"a new bridge starts in zero torque: {moves}"
        rec.running = False
    finally:
        for p in procs:
            stop(p)


def _proc_state(pid):
    """The process state letter of /proc/<pid>/stat (`T`: stopped), or None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return None


def test_a_bridge_stopped_and_continued_exits_rather_than_running_deaf(tmp_path):
    """RustDDS ends its participant's event loop when a poll is interrupted, and Linux interrupts
    epoll_wait when a process is stopped and continued. Without the runtime's watch on those
    threads the bridge ran on with no DDS: its sim clock froze, so no watchdog fired, and it sent
    nothing (measured: a real-time walk fell at 4.4 s with the bridge still ACTIVE)."""
    net = ["--network", "loopback", "--domain-id", str(next_domain())]
    path = tmp_path / "bridge.log"
    log = open(path, "w+")
    bridge = start("rpl-bridge", "--config", str(REPO / "config" / "bridge" / "g1_29dof_sim.yaml"), *net, log=log)
    try:
        wait_until(lambda: "bridge running" in path.read_text() or bridge.poll() is not None, 60,
                   "the bridge to start")
        # Each stop lands while the event loop waits in its poll (it is idle: no peers); one is
        # enough, a few are allowed.
        for _ in range(5):
            if bridge.poll() is not None:
                break
            os.kill(bridge.pid, signal.SIGSTOP)
            wait_until(lambda: _proc_state(bridge.pid) in ("T", None), 10, "the bridge to be stopped")
            os.kill(bridge.pid, signal.SIGCONT)
            try:
                bridge.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass
    finally:
        if bridge.poll() is None:
            bridge.kill()
            bridge.wait()
    text = path.read_text()
    assert bridge.returncode not in (None, 0, -9), text[-3000:]
    assert "the DDS thread" in text and "can no longer send or receive" in text, text[-3000:]
