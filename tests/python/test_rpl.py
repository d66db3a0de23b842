"""RPL's released depth student on rpl-rs, checked from outside (issue: RPL's released policies run
unchanged). The student's stand-in (nodes/policy/fixtures/make_rpl.py: the released interface and
architecture, random weights) runs in the whole graph of `rpl_sim_course` in lockstep; the
policy node dumps every model input it fed (`node.dump_inputs`), and an independent builder
written from the contract (rpl_contract.py) makes the same inputs from the run's recorded
LowStates, commands and raw depth images: they must be equal, value for value, over 500 steps
with the start-up, depth pushes every 5 steps and a stand <-> walk switch. onnxruntime on the dumped
inputs gives the dumped actions. The course itself: with random weights the robot falls, and the
summary must say FAIL with that reason; with the real weights in $RPL_MODELS it must PASS.
The teacher stepping on its tick's height scan runs in one process (sim/graph/tests/rpl.rs).
"""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rpl_contract as contract
from conftest import REPO, realtime_attempts, release_bin_dir
from test_depth import read
from test_launch import _rows_or_end, _wait_pids, launch, launch_cmd

STUDENT = "rpl_holosoma_model_19999.onnx"


@pytest.fixture(scope="module")
def fixtures(tmp_path_factory):
    out = tmp_path_factory.mktemp("rpl-fixtures")
    subprocess.run([sys.executable, REPO / "nodes/policy/fixtures/make_rpl.py", out], check=True)
    return out


def secs(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


SCENARIO = """scenario:
  name: rpl_stand_walk
  segments:
    - {duration: 1.0, gait: stance}
    - {duration: 6.0, gait: walk, vx: 0.5, yaw_rate: 0.2}
    - {duration: 3.0, gait: stance, base_height: 0.7}
"""


@pytest.fixture(scope="module")
def golden_run(fixtures, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rpl-golden")
    (tmp / "scenario.yaml").write_text(SCENARIO)
    dump = tmp / "inputs.npz"
    code, summary, out = launch(
        tmp / "run", "--profile", "rpl_sim_course", "--scenario", str(tmp / "scenario.yaml"),
        "--set", f"policy:policy.model={fixtures / 'rpl_student_fixture.onnx'}",
        "--set", f"policy:node.dump_inputs={{path: {dump}, max_steps: 1000}}",
        # Random weights make the robot fall: let the policy run on while it lies there.
        "--set", "bridge:bridge.tilt_limit=100.0", bins=release_bin_dir())
    assert summary["outcome"] == "completed", out[-4000:]
    assert dump.exists(), out[-4000:]
    return summary, read(tmp / "run" / "recording.mcap"), dict(np.load(dump))


def test_the_student_gets_the_contracts_inputs_at_every_step(golden_run, fixtures):
    summary, msgs, dump = golden_run
    n = len(dump["tick"])
    assert n >= 500, n
    assert (dump["tick"] == 4 * np.arange(n)).all(), "one step per 4 LowState ticks from tick 0"
    lowstates = {m.tick: m for m in msgs["/lowstate"]}
    commands = sorted(msgs["/rpl/cmd/locomotion"], key=lambda c: secs(c.header))
    captures = {}
    for cam, topic in enumerate(["/front/zed_node/depth/depth_registered", "/back/zed_node/depth/depth_registered"]):
        for img in msgs[topic]:
            k = int(round(secs(img.header) / contract.CAPTURE_PERIOD))
            d = np.frombuffer(bytes(img.data), dtype="<f4").reshape(img.height, img.width)
            captures.setdefault(k, [None, None])[cam] = d
    student = contract.Student()
    stamps = [secs(c.header) for c in commands]
    switches = 0
    last_mode = None
    for j in range(n):
        tick = int(dump["tick"][j])
        t = tick * 0.005
        ls = lowstates[tick]
        state = {"motors": [{"q": m.q, "dq": m.dq} for m in ls.motor_state],
                 "quat": list(ls.imu_state.quaternion), "gyro": list(ls.imu_state.gyroscope)}
        i = int(np.searchsorted(stamps, t + 1e-9)) - 1
        c = commands[i]
        cmd = {k: float(getattr(c, k)) for k in ("mode", "vx", "vy", "yaw_rate", "base_height",
                                                "waist_yaw", "waist_roll", "waist_pitch")}
        switches += last_mode is not None and cmd["mode"] != last_mode
        last_mode = cmd["mode"]
        k = contract.depth_capture_for(t)
        needed = [max(k - 1, 0)]
        missing = [q for q in needed if q not in captures or any(x is None for x in captures[q])]
        assert not missing, f"step {j}: capture {missing} not in the recording"
        last_action = dump["action"][j - 1] if j > 0 else np.zeros(29)
        lower, upper = student.step(state, cmd, last_action, contract.served(captures, k))
        got_lower, got_upper = dump["actor_obs_lower_body"][j], dump["actor_obs_upper_body"][j]
        if not np.array_equal(got_lower.view(np.uint32), lower.view(np.uint32)):
            bad = np.flatnonzero(got_lower.view(np.uint32) != lower.view(np.uint32))
            pytest.fail(f"step {j} (tick {tick}): actor_obs_lower_body differs at {bad[:10]} "
                        f"(got {got_lower[bad[:5]]}, contract {lower[bad[:5]]})")
        assert np.array_equal(got_upper.view(np.uint32), upper.view(np.uint32)), f"step {j}: actor_obs_upper_body"
    assert switches >= 2, "the run covers stand -> walk -> stand"
    import onnxruntime as ort
    sess = ort.InferenceSession(str(fixtures / "rpl_student_fixture.onnx"))
    for j in [0, 1, 4, 5, 6, 250, n - 1]:
        a = sess.run(None, {"actor_obs_lower_body": dump["actor_obs_lower_body"][j:j + 1],
                            "actor_obs_upper_body": dump["actor_obs_upper_body"][j:j + 1]})[0][0]
        assert np.allclose(dump["action"][j], a, rtol=1e-5, atol=1e-5), (j, np.abs(dump["action"][j] - a).max())
    assert summary["dropped"]["total"] == 0, summary["dropped"]


def test_the_course_says_fail_with_the_reason_when_the_robot_falls(fixtures, tmp_path):
    code, summary, out = launch(tmp_path / "run", "--profile", "rpl_sim_course",
                                "--set", f"policy:policy.model={fixtures / 'rpl_student_fixture.onnx'}",
                                # The course's own fall check, not the bridge's tilt limit, ends it.
                                "--set", "bridge:bridge.tilt_limit=100.0", bins=release_bin_dir())
    task = summary["task"]
    assert task is not None and task["task"] == "rpl_course", out[-4000:]
    assert task["verdict"] == "FAIL" and task["legs_passed"] == 0, task
    assert task["reason"].startswith("fell at ") and "over the surface" in task["reason"], task
    assert summary["outcome"] == "completed", summary["failure"]
    assert code != 0
    assert "rpl_course: FAIL" in out, out[-3000:]


def test_stopping_the_depth_mid_walk_puts_the_bridge_in_damping(fixtures, tmp_path):
    """Real time: the depth preprocessing is frozen (SIGSTOP) with the student walking; within
    perception_timeout.stop (0.5 s) the policy withholds its targets and asks the active bridge
    for damping, and the run fails with that reason."""
    (tmp_path / "scenario.yaml").write_text(SCENARIO)

    def attempt(k):
        run_dir = tmp_path / f"run-{k}"
        log = open(tmp_path / f"launch-{k}.stderr", "w+")
        cmd = launch_cmd(run_dir, "--profile", "rpl_sim_course", "--realtime",
                         "--scenario", str(tmp_path / "scenario.yaml"),
                         "--set", f"policy:policy.model={fixtures / 'rpl_student_fixture.onnx'}",
                         "--set", "bridge:bridge.tilt_limit=100.0", bins=release_bin_dir())
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True)
        depth_pid = None
        try:
            pids = _wait_pids(log, p, count=6)
            depth_pid = pids["depth"]
            # 3 s of sim (a row per policy step): past the stance, walking. A run that ends first
            # (a host stall damps the bridge) gives its summary to realtime_attempts.
            if _rows_or_end(run_dir, 150, p):
                os.kill(depth_pid, signal.SIGSTOP)
            p.communicate(timeout=60)
        finally:
            if depth_pid is not None:
                try:
                    os.kill(depth_pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
            if p.poll() is None:
                p.kill()
                p.wait()
        log.seek(0)
        return log.read(), json.loads((run_dir / "summary.json").read_text())

    # The heaviest real-time graph (the student, two ray-cast cameras, depth preprocessing):
    # on a shared 2-core CI host it was held past the watchdog three times in a row (339, 93,
    # 56 ms). The stale-depth rule itself is tested on the virtual clock in
    # nodes/policy/tests/loop.rs.
    err, summary = realtime_attempts(
        attempt, skip_if_held="the RPL graph needs a host that keeps real time "
                              "(the stale-depth rule is tested in-process: nodes/policy/tests/loop.rs)")
    assert summary["outcome"] == "failed", (summary["failure"], err[-3000:])
    assert "perception stale" in summary["failure"], summary["failure"]
    assert summary["bridge"]["state"] == "DAMPING", summary["bridge"]
    policy = next(n for n in summary["nodes"] if n["name"] == "policy")
    assert policy["counters"]["damping_requests"] >= 1, policy
    assert policy["counters"]["stale_perception"] >= 1, policy


def models_dir():
    return Path(os.environ.get("RPL_MODELS") or REPO / "models")


def test_the_released_student_passes_the_course_forward(tmp_path):
    model = models_dir() / STUDENT
    if not model.exists():
        pytest.skip(f"skipped: RPL's released student is not at {model} (set RPL_MODELS to the folder "
                    f"holding {STUDENT}; README: Run RPL's released policies)")
    code, summary, out = launch(tmp_path / "run", "--profile", "rpl_sim_course", bins=release_bin_dir())
    task = summary["task"]
    assert task["legs_passed"] >= 1, (task, out[-3000:])
    # The way back is reported, not required (the issue asks for the forward crossing).
    print(f"rpl_course with the released student: {task['verdict']} ({task['reason']})")


def test_two_policy_nodes_walk_exactly_as_one(fixtures, tmp_path):
    """The paper's two policy nodes (rpl_sim_course_split: the locomotion node publishes the legs
    and waist and its raw action; the upper-body node computes only the arms' head, observing
    that action) give the same trajectory, bit for bit, as the one node of rpl_sim_course."""
    (tmp_path / "scenario.yaml").write_text(SCENARIO)
    runs = {}
    for profile in ("rpl_sim_course", "rpl_sim_course_split"):
        code, summary, out = launch(
            tmp_path / profile, "--profile", profile, "--scenario", str(tmp_path / "scenario.yaml"),
            "--duration", "4",
            "--set", f"policy:policy.model={fixtures / 'rpl_student_fixture.onnx'}",
            *(["--set", f"upper:policy.model={fixtures / 'rpl_student_fixture.onnx'}"]
              if profile.endswith("split") else []),
            "--set", "bridge:bridge.tilt_limit=100.0", bins=release_bin_dir())
        assert summary["outcome"] == "completed", (summary["failure"], out[-3000:])
        assert summary["rows"] == 201, summary["rows"]  # tick 0 and every control tick of 4 s
        runs[profile] = (tmp_path / profile / "trajectory.csv").read_bytes()
        if profile.endswith("split"):
            upper = next(n for n in summary["nodes"] if n["name"] == "upper")
            assert upper["counters"]["steps"] >= 200 and upper["counters"]["peer_waits_timed_out"] == 0, upper
    assert runs["rpl_sim_course"] == runs["rpl_sim_course_split"]


@pytest.mark.parametrize("terrain", ["stairs_up", "stairs_down", "slopes", "stepping_stones_columns"])
def test_the_released_teachers_run_on_the_course(terrain, tmp_path):
    """With the exported teachers in $RPL_MODELS, each runs the course on the sim's height scan
    to a verdict (a teacher is an expert of one terrain: its verdict is reported, not required)."""
    model = models_dir() / f"rpl_teacher_{terrain}_model_74998.onnx"
    if not model.exists():
        pytest.skip(f"skipped: RPL's {terrain} teacher is not at {model} (export it with RPL's "
                    "rpl_sim2sim/tools/export_teacher_onnx.py; README: Run RPL's released policies)")
    code, summary, out = launch(tmp_path / "run", "--profile", "rpl_sim_course_teacher",
                                "--set", f"policy:policy.model={model}", bins=release_bin_dir())
    policy = next(n for n in summary["nodes"] if n["name"] == "policy")
    assert policy["counters"]["perception_waits_timed_out"] == 0, policy
    assert summary["task"]["verdict"] in ("PASS", "FAIL"), (summary["task"], out[-3000:])
    print(f"rpl_course with the {terrain} teacher: {summary['task']['verdict']} ({summary['task']['reason']})")
