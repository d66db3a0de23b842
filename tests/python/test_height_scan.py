"""The sim's privileged height scan from outside, checked against the contract (RPL's released
sim-to-sim, rpl-released-contract.md sections 5 and 8.1), not against the Rust code: an
independent CycloneDDS controller drives `rpl-sim` on config/sim/rpl_course.yaml in lockstep,
takes its /rpl/sim/height_scan messages and the ground-truth pelvis poses of the same ticks, and
recomputes every value with MuJoCo's own `mj_ray` (the Python bindings) straight down from
z = 5 m against the course built here from the contract's table (boxes, the rotated slope, the
floor plane; all group 2), on the contract's grid (x = linspace(-0.8, 0.8, 16),
y = linspace(-0.5, 0.5, 10), x-major, in the pelvis yaw frame
yaw = atan2(2(wz + xy), 1 - 2(y^2 + z^2))). The sim's value is pelvis_z - terrain_z (the policy
subtracts the 0.7 m offset and clips), +inf where nothing is under a point."""

import json
import math
import subprocess
import tempfile
import time
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from conftest import REPO, bin_dir, next_domain
from cyclone_peer import (
    CRC, DataReader, DataWriter, DomainParticipant, Header_, LowCmd_, LowState_, MotorCmd_, Odometry_, Topic,
)
import cyclonedds.idl as idl
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types
from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.qos import Policy, Qos
from cyclonedds.util import duration

CONFIG = REPO / "config" / "sim" / "rpl_course.yaml"
SPAWN = (0.0, -2.0)  # the released run's start: the sim's base_pos is relative to it
TOLERANCE = 1e-6  # m (measured: 1.2e-7)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class HeightScan_(idl.IdlStruct, typename="rpl_msgs.msg.dds_.HeightScan_"):
    """rpl_msgs/HeightScan, from msgs/ros2/rpl_msgs/msg/HeightScan.msg."""
    header: Header_
    tick: types.uint32
    x: types.sequence[types.float32]
    y: types.sequence[types.float32]
    pelvis_z: types.float64
    terrain_z: types.sequence[types.float64]


# The contract's section 8.1 table: (centre, half-size[, quaternion w x y z]); group 2.
BOXES = [
    ((1.25, -2.0, 0.075), (0.125, 0.75, 0.075)),   # stair 1
    ((1.50, -2.0, 0.225), (0.125, 0.75, 0.075)),   # stair 2
    ((1.75, -2.0, 0.375), (0.125, 0.75, 0.075)),   # stair 3
    ((2.00, -2.0, 0.525), (0.125, 0.75, 0.075)),   # stair 4
    ((2.50, -2.0, 0.675), (0.375, 0.75, 0.075)),   # stair-top platform
    *[((x, y, 0.375), (0.125, 0.125, 0.375))       # stepping stones, from the floor up
      for x in (3.175, 3.775, 4.375, 4.975) for y in (-2.175, -1.875)],
    ((6.0, -2.0, 0.7), (0.65, 0.65, 0.05)),        # far-left platform
    ((6.0, -3.75, 0.7), (0.65, 0.65, 0.05)),       # far-right platform
    ((4.45, -3.75, 0.7), (0.65, 0.65, 0.05)),      # mid platform
    ((2.875, -3.75, 0.35), (1.0, 0.7, 0.05), (0.9848, 0.0, -0.17365, 0.0)),  # slope
]


def course_model():
    geoms = ['<geom name="floor" type="plane" size="0 0 0.05" group="2"/>']
    for b in BOXES:
        quat = f' quat="{" ".join(map(str, b[2]))}"' if len(b) > 2 else ""
        geoms.append(f'<geom type="box" pos="{" ".join(map(str, b[0]))}" '
                     f'size="{" ".join(map(str, b[1]))}"{quat} group="2"/>')
    xml = "<mujoco><worldbody>" + "".join(geoms) + "</worldbody></mujoco>"
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def expected_scan(m, d, pos, quat_wxyz):
    """The contract's scan at a pelvis pose: the terrain height under each grid point, x-major
    (-inf over nothing)."""
    w, x, y, z = quat_wxyz
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    c, s = math.cos(yaw), math.sin(yaw)
    xs, ys = np.linspace(-0.8, 0.8, 16), np.linspace(-0.5, 0.5, 10)
    group = np.array([0, 0, 1, 0, 0, 0], dtype=np.uint8)
    geomid = np.zeros(1, dtype=np.int32)
    out = []
    for px, py in ((a, b) for a in xs for b in ys):  # meshgrid "ij", flattened x-major
        wx, wy = pos[0] + c * px - s * py, pos[1] + s * px + c * py
        dist = mujoco.mj_ray(m, d, np.array([wx, wy, 5.0]), np.array([0.0, 0.0, -1.0]), group, 1, -1, geomid)
        out.append(5.0 - dist if dist >= 0 else -math.inf)
    return np.array(out)


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def limp():
    """A LowCmd with every motor enabled at zero gains (the robot is free to fall)."""
    m = LowCmd_(mode_pr=0, mode_machine=5, motor_cmd=[
        MotorCmd_(mode=1 if i < 29 else 0, q=0.0, dq=0.0, tau=0.0, kp=0.0, kd=0.0, reserve=0)
        for i in range(35)], reserve=[0, 0, 0, 0], crc=0)
    m.crc = CRC().Crc(m)
    return m


def run_sim(overrides, ticks=40):
    """rpl-sim on the course in lockstep for `ticks` physics steps (depth off): the height scans,
    the ground-truth poses by stamp, and how many scans were already there when their tick's
    LowState came."""
    domain = next_domain()
    log = tempfile.TemporaryFile(mode="w+")
    args = [str(bin_dir() / "rpl-sim"), "--config", str(CONFIG), "--domain-id", str(domain),
            "--network", "loopback", "--set", "depth.enabled=false",
            "--set", f"sim.duration={ticks * 0.005}", "--log-format", "json", "--log", "info"]
    for o in overrides:
        args += ["--set", o]
    sim = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=log, text=True)
    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(256))
    state_reader = DataReader(dp, Topic(dp, "rt/lowstate", LowState_), qos=reliable)
    truth_reader = DataReader(dp, Topic(dp, "rt/rpl/sim/ground_truth", Odometry_), qos=reliable)
    scan_reader = DataReader(dp, Topic(dp, "rt/rpl/sim/height_scan", HeightScan_), qos=reliable)
    writer = DataWriter(dp, Topic(dp, "rt/lowcmd", LowCmd_))
    any_sample = SampleState.Any | ViewState.Any | InstanceState.Any
    states = WaitSet(dp)
    states.attach(ReadCondition(state_reader, any_sample))
    scans_ws = WaitSet(dp)
    scans_ws.attach(ReadCondition(scan_reader, any_sample))
    scans, poses, first = {}, {}, 0
    cmd = limp()
    try:
        end = time.monotonic() + 120
        seen = 0
        while seen <= ticks and time.monotonic() < end:
            states.wait(duration(milliseconds=200))
            for s in state_reader.take(16):
                k = s.tick
                assert k == seen, f"tick {k} after {seen}"
                seen += 1
                for h in scan_reader.take(16):
                    scans[h.tick] = h
                if k % 4 == 0:
                    first += k in scans
                    # The scan of this tick was published before its LowState: wait for it
                    # (reliable, so it comes) before letting the sim step on.
                    wait_end = time.monotonic() + 10
                    while k not in scans and time.monotonic() < wait_end:
                        scans_ws.wait(duration(milliseconds=200))
                        for h in scan_reader.take(16):
                            scans[h.tick] = h
                    assert k in scans, f"no height scan for tick {k}"
                writer.write(cmd)
        assert sim.wait(30) == 0
        for t in truth_reader.take(512):
            p, q = t.pose.pose.position, t.pose.pose.orientation
            poses[stamp_ns(t.header)] = ((p.x, p.y, p.z), (q.w, q.x, q.y, q.z))
    finally:
        if sim.poll() is None:
            sim.kill()
            sim.wait()
    log.seek(0)
    events = [json.loads(line) for line in log.read().splitlines() if line.startswith("{")]
    assert any(e.get("message") == "sim stopped" for e in events), events[-3:]
    return scans, poses, first


def quat(yaw, pitch=0.0):
    """(w, x, y, z) of a yaw about z, then a pitch about the new y."""
    cy, sy, cp, sp = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    return (cy * cp, -sy * sp, cy * sp, sy * cp)


# (world pelvis position, yaw, pitch): the spawn standing on the floor, then high above the
# course (falling freely, so the poses change from scan to scan) over each of its parts.
CASES = {
    "spawn": None,
    "stairs": ((1.3, -2.0, 2.0), 0.3, 0.0),
    "stones": ((4.1, -2.1, 2.5), 1.2, 0.25),
    "slope_and_platforms": ((3.4, -3.6, 2.0), -0.6, 0.0),
    "far_platforms": ((5.6, -3.0, 2.0), -2.5, -0.2),
}


@pytest.fixture(scope="module")
def course():
    return course_model()


@pytest.mark.parametrize("case", list(CASES))
def test_height_scan_matches_mj_ray_on_the_contract_course(case, course):
    overrides = []
    if CASES[case] is not None:
        (x, y, z), yaw, pitch = CASES[case]
        q = quat(yaw, pitch)
        overrides = [f"sim.initial.base_pos=[{x - SPAWN[0]!r}, {y - SPAWN[1]!r}, {z!r}]",
                     "sim.initial.base_quat=[" + ", ".join(repr(v) for v in q) + "]"]
    scans, poses, first = run_sim(overrides)
    m, d = course
    assert sorted(scans) == list(range(0, 41, 4)), sorted(scans)
    worst, finite, covered = 0.0, 0, set()
    for tick, s in sorted(scans.items()):
        assert s.header.frame_id == "pelvis_yaw"
        assert np.array_equal(np.array(s.x, dtype=np.float32), np.linspace(-0.8, 0.8, 16).astype(np.float32))
        assert np.array_equal(np.array(s.y, dtype=np.float32), np.linspace(-0.5, 0.5, 10).astype(np.float32))
        # The scan's stamp is its state's sim time; the ground truth of that state has it too.
        assert stamp_ns(s.header) == tick * 5_000_000
        pos, q = poses[stamp_ns(s.header)]
        if tick == 0 and CASES[case] is None:
            assert abs(pos[0]) < 1e-9 and abs(pos[1] + 2.0) < 1e-9, pos  # the released spawn
        want = expected_scan(m, d, pos, q)
        assert s.pelvis_z == pos[2], f"tick {tick}: the scan's pelvis height is its state's"
        got = np.array(s.terrain_z, dtype=np.float64)
        assert np.array_equal(np.isinf(got), np.isinf(want)), f"tick {tick}: misses differ"
        ok = np.isfinite(want)
        finite += int(ok.sum())
        diff = np.abs(got[ok] - want[ok])
        worst = max(worst, float(diff.max()) if diff.size else 0.0)
        covered |= {round(float(v), 2) for v in want[ok]}
    print(f"{case}: {len(scans)} scans, {finite} values, max |sim - mj_ray| = {worst:.3e} m, "
          f"{first}/{len(scans)} scans there before their LowState; terrain heights {sorted(covered)[:12]}")
    assert finite == 160 * len(scans)  # the course stands on the floor: something under every point
    assert worst < TOLERANCE, f"{case}: max diff {worst} m"
    if CASES[case] is None:
        assert covered == {0.0}, "all floor around the spawn"
    else:
        assert len(covered) >= 2 and max(covered) >= 0.15, f"{case}: the grid covers the course ({covered})"
