"""The sim from outside: an independent CycloneDDS controller with Unitree's own IDL types and
CRC drives `rpl-sim` through the lockstep contract (rt/lowstate -> rt/lowcmd), replaying the
FALCON stance reference; it checks Unitree's CRC on every LowState, the reference trajectory
(joints from LowState, pelvis from the ground-truth topic), that corrupt and non-finite frames are
rejected and counted without affecting the physics, and that two runs are bit-identical."""

import itertools
import json
import math
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, bin_dir
from cyclone_peer import (
    CRC, DataReader, DataWriter, DomainParticipant, LowCmd_, LowState_, MotorCmd_, Odometry_, Topic,
)
from cyclonedds.core import ReadCondition, SampleState, ViewState, InstanceState, WaitSet
from cyclonedds.qos import Policy, Qos
from cyclonedds.util import duration

ASSETS = Path(os.environ.get("RPL_ASSETS", REPO.parent / "shared" / "assets"))
CONFIG = REPO / "config" / "sim" / "falcon_g1_29dof.yaml"
KP = [100, 100, 100, 200, 20, 20] * 2 + [300] * 3 + [90, 60, 20, 60, 4, 4, 4] * 2
KD = [2.5, 2.5, 2.5, 5, 0.2, 0.1] * 2 + [5] * 3 + [2, 1, 0.4, 1, 0.2, 0.2, 0.2] * 2
_domains = itertools.count(190 + os.getpid() % 30)


def lowcmd(q):
    m = LowCmd_(mode_pr=0, mode_machine=5, motor_cmd=[
        MotorCmd_(mode=1, q=float(np.float32(q[i])), dq=0.0, tau=0.0, kp=float(KP[i]), kd=float(KD[i]), reserve=0)
        if i < 29 else MotorCmd_(mode=0, q=0.0, dq=0.0, tau=0.0, kp=0.0, kd=0.0, reserve=0)
        for i in range(35)], reserve=[0, 0, 0, 0], crc=0)
    m.crc = CRC().Crc(m)
    return m


def drive(case, attack=False):
    """Runs rpl-sim in lockstep for one reference case; returns per-tick (crc, q) and, per control
    step, joints and pelvis position, and the sim's final counters."""
    domain = next(_domains)
    ref = np.load(ASSETS / "reference" / "falcon" / f"{case}_io.npz")
    q_target = ref["q_target"]
    steps = len(q_target)
    log = tempfile.TemporaryFile(mode="w+")
    sim = subprocess.Popen(
        [str(bin_dir() / "rpl-sim"), "--config", str(CONFIG), "--domain-id", str(domain), "--network", "loopback",
         "--set", f"sim.duration={steps * 0.02}", "--log-format", "json", "--log", "info"],
        stdout=subprocess.DEVNULL, stderr=log, text=True)
    dp = DomainParticipant(domain)
    keep = Qos(Policy.History.KeepLast(256))
    state_reader = DataReader(dp, Topic(dp, "rt/lowstate", LowState_), qos=keep)
    truth_reader = DataReader(dp, Topic(dp, "rt/rpl/sim/ground_truth", Odometry_), qos=keep)
    writer = DataWriter(dp, Topic(dp, "rt/lowcmd", LowCmd_))
    ws = WaitSet(dp)
    ws.attach(ReadCondition(state_reader, SampleState.Any | ViewState.Any | InstanceState.Any))
    ticks, joints, pelvis = [], [], {}
    bad_sent = 0
    try:
        end = time.monotonic() + 120
        while len(ticks) <= steps * 4 and time.monotonic() < end:
            ws.wait(duration(milliseconds=200))
            for t in truth_reader.take(64):
                pelvis[round(t.header.stamp.sec * 1000 + t.header.stamp.nanosec / 1e6)] = (
                    t.pose.pose.position.x, t.pose.pose.position.y, t.pose.pose.position.z)
            for s in state_reader.take(16):
                k = s.tick
                assert k == len(ticks), f"tick {k} after {len(ticks)}"
                assert s.crc == CRC().Crc(s), f"tick {k}: Unitree's CRC rejects the sim's LowState"
                ticks.append((s.crc, [m.q for m in s.motor_state[:29]]))
                if k % 4 == 0:
                    joints.append([m.q for m in s.motor_state[:29]])
                target = q_target[min(k // 4, steps - 1)]
                if attack and k % 4 in (1, 2) and k // 4 % 25 == 1:
                    # The response to this tick is a bad frame. Inside a control step the
                    # command in force does not change, so a refused frame leaves the
                    # trajectory exactly as the good one would.
                    bad = lowcmd(target)
                    if k % 4 == 1:
                        bad.motor_cmd[3].q += 0.5
                        bad.crc ^= 0xDEAD
                    else:
                        bad.motor_cmd[7].kp = math.nan
                        bad.crc = CRC().Crc(bad)
                    writer.write(bad)
                    bad_sent += 1
                else:
                    writer.write(lowcmd(target))
        assert sim.wait(30) == 0
    finally:
        if sim.poll() is None:
            sim.kill()
            sim.wait()
    log.seek(0)
    events = [json.loads(line) for line in log.read().splitlines() if line.startswith("{")]
    stopped = [e for e in events if e.get("message") == "sim stopped"]
    assert stopped, f"no summary in the sim's log: {events[-3:]}"
    return ticks, joints, pelvis, stopped[0], bad_sent


def test_lockstep_peer_reproduces_the_stance_reference_and_rejects_bad_frames():
    case = "ref_falcon_stand"
    ticks, joints, pelvis, summary, bad_sent = drive(case, attack=True)
    rows = np.loadtxt(ASSETS / "reference" / "falcon" / f"{case}.csv", delimiter=",", skiprows=1)
    assert len(joints) == len(rows) + 1
    dq = np.abs(np.array(joints[: len(rows)]) - rows[:, 8:37]).max()
    assert dq < 1e-3, f"joints off the reference by {dq} rad"
    # The ground truth at each control step (stamped with sim time) against the reference pelvis.
    worst = 0.0
    for k, row in enumerate(rows):
        p = pelvis.get(round(k * 20))
        assert p is not None, f"no ground truth at control step {k}"
        worst = max(worst, np.abs(np.array(p) - row[1:4]).max())
    assert worst < 1e-3, f"pelvis off the reference by {worst} m"
    assert bad_sent >= 8
    assert summary["rejected_crc"] == bad_sent // 2
    assert summary["rejected_non_finite"] == bad_sent // 2
    assert summary["lockstep_timeouts"] == 0


def test_two_runs_give_bit_identical_lowstate_streams():
    a = drive("ref_dec_loco_stand")[0]
    b = drive("ref_dec_loco_stand")[0]
    assert len(a) == len(b) > 1000
    assert a == b
