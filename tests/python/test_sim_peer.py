"""The sim from outside: an independent CycloneDDS controller with Unitree's own IDL types and
CRC drives `rpl-sim` through the lockstep contract (rt/lowstate -> rt/lowcmd), replaying the
FALCON stance reference; it checks Unitree's CRC on every LowState, the reference trajectory
(joints from LowState, pelvis from the ground-truth topic), that corrupt and non-finite frames are
rejected and counted without affecting the physics, and that two runs are bit-identical."""

import json
import math
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from conftest import REPO, bin_dir, next_domain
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
    domain = next_domain()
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


def test_garbage_on_lowcmd_never_crashes_the_sim():
    """Frames that are not LowCmd at all (wrong sizes, random bytes under LowCmd's type name),
    random fields with random CRCs, and non-finite values: the sim keeps running in real time,
    counts each as undecodable or rejected, and accepts the good frames among them."""
    import random

    import cyclonedds.idl as idl
    import cyclonedds.idl.annotations as annotate
    import cyclonedds.idl.types as types
    from dataclasses import dataclass

    @dataclass
    @annotate.final
    class Junk(idl.IdlStruct, typename="unitree_hg.msg.dds_.LowCmd_"):
        data: types.sequence[types.uint8]

    domain = next_domain()
    log = tempfile.TemporaryFile(mode="w+")
    sim = subprocess.Popen(
        [str(bin_dir() / "rpl-sim"), "--config", str(CONFIG), "--domain-id", str(domain), "--network", "loopback",
         "--set", "sim.mode=realtime", "--set", "sim.wait_for_controller=false", "--set", "sim.duration=3.0",
         "--log-format", "json", "--log", "info"],
        stdout=subprocess.DEVNULL, stderr=log, text=True)
    try:
        dp = DomainParticipant(domain)
        junk_writer = DataWriter(dp, Topic(dp, "rt/lowcmd", Junk))
        writer = DataWriter(dp, Topic(dp, "rt/lowcmd", LowCmd_))
        end = time.monotonic() + 15
        while not writer.get_matched_subscriptions() and time.monotonic() < end:
            time.sleep(0.02)
        rng = random.Random(3)
        sent = {"junk": 0, "bad_crc": 0, "nan": 0, "good": 0}
        for i in range(60):
            junk_writer.write(Junk(data=[rng.randrange(256) for _ in range(rng.choice([0, 1, 7, 300, 999]))]))
            sent["junk"] += 1
            m = lowcmd([rng.uniform(-3, 3) for _ in range(29)])
            m.crc = rng.randrange(2**32)
            writer.write(m)
            sent["bad_crc"] += 1
            m = lowcmd([0.0] * 29)
            m.motor_cmd[rng.randrange(35)].tau = rng.choice([math.nan, math.inf, -math.inf])
            m.crc = CRC().Crc(m)
            writer.write(m)
            sent["nan"] += 1
            writer.write(lowcmd([0.0] * 29))
            sent["good"] += 1
            time.sleep(0.02)
        assert sim.wait(30) == 0, "the sim must survive and finish its run"
    finally:
        if sim.poll() is None:
            sim.kill()
            sim.wait()
    log.seek(0)
    summary = [json.loads(l) for l in log.read().splitlines() if l.startswith("{") and "sim stopped" in l][0]
    assert summary["rejected_non_finite"] == sent["nan"]
    assert summary["rejected_crc"] >= sent["bad_crc"]  # plus any junk that happened to decode
    assert summary["accepted"] == sent["good"]
    assert summary["undecodable"] + summary["rejected_crc"] == sent["junk"] + sent["bad_crc"]
