"""The whole stack from outside: `rpl-launch` starts the sim, the PD bridge, a policy and the
scenario node as separate processes over DDS, and what comes out is checked against the shared
reference rollouts of the original Python deploy logic.

- Lockstep: the FALCON stand / walk_fwd / walk_bwd / arms_stand scenarios and the unitree vx 0.5
  scenario reproduce the reference trajectories (no fall, pelvis xy within 2 cm at the end,
  joint angles within 0.02 rad RMS), in the reference CSV layout.
- Any scenario, not only those: a multi-segment tour (stand, walk, turn, side-step, back up,
  crouch, wave) matches an independent Python deploy loop written from the policy's SPEC.md
  (falcon_deploy.py: mujoco + onnxruntime) within the same bounds.
- The same run twice gives byte-identical trajectory files, and `rpl-graph` (the same node
  loops in one process on the in-memory bus, no DDS) gives the very bytes of each lockstep run.
- Real time: the same scenarios do not fall, and the summary reports the control-loop timing
  (a run whose own timing shows the host stalled the control path past the bridge's watchdog is
  run again, up to three times: conftest.host_stall).
- Killing any one node mid-run ends in a safe state and a failed run naming the node; killing the
  launcher itself leaves no node behind.
"""

import csv
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, bin_dir, next_domain, realtime_attempts, release_bin_dir, stall_evidence

ASSETS = Path(os.environ.get("RPL_ASSETS", REPO.parent / "shared" / "assets"))
FALCON_REF = ASSETS / "reference" / "falcon"
UNITREE_REF = ASSETS / "reference" / "unitree_g1_12dof"

# (profile, scenario, reference CSV)
CASES = {
    "falcon_stand": ("falcon_sim", "falcon_stand", FALCON_REF / "ref_falcon_stand.csv"),
    "falcon_walk_fwd": ("falcon_sim", "falcon_walk_fwd", FALCON_REF / "ref_falcon_walk_fwd.csv"),
    "falcon_walk_bwd": ("falcon_sim", "falcon_walk_bwd", FALCON_REF / "ref_falcon_walk_bwd.csv"),
    "falcon_arms_stand": ("falcon_sim", "falcon_arms_stand", FALCON_REF / "ref_falcon_arms_stand.csv"),
    "unitree_vx05": ("unitree_sim", "unitree_walk_vx05", UNITREE_REF / "ref_traj_vx0.5_onnx.csv"),
}
BASE = {"t", "step", "base_x", "base_y", "base_z", "base_qw", "base_qx", "base_qy", "base_qz",
        "quat_w", "quat_x", "quat_y", "quat_z"}


def launch_cmd(run_dir, *args, bins=None):
    bins = bins or bin_dir()
    return [str(bins / "rpl-launch"), "--run-dir", str(run_dir), "--domain-id", str(next_domain()),
            "--bin-dir", str(bins), *args]


def launch(run_dir, *args, timeout=600, bins=None):
    """Runs rpl-launch to its end; returns (exit code, summary, stdout + stderr)."""
    p = subprocess.run(launch_cmd(run_dir, *args, bins=bins), capture_output=True, text=True, timeout=timeout)
    out = p.stdout + p.stderr
    path = Path(run_dir) / "summary.json"
    assert path.exists(), f"no summary.json (exit {p.returncode}):\n{out[-4000:]}"
    return p.returncode, json.loads(path.read_text()), out


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    data = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=float)
    return header, data


_lockstep_runs = {}


def lockstep_run(case, tmp_root):
    """One lockstep run per case per session (the determinism test reruns one)."""
    if case not in _lockstep_runs:
        profile, scenario, _ = CASES[case]
        run_dir = tmp_root / f"lockstep-{case}"
        _lockstep_runs[case] = (run_dir, *launch(run_dir, "--profile", profile, "--scenario", scenario))
    return _lockstep_runs[case]


@pytest.fixture(scope="session")
def tmp_root(tmp_path_factory):
    return tmp_path_factory.mktemp("launch")


@pytest.mark.parametrize("case", list(CASES))
def test_lockstep_runs_reproduce_the_reference(case, tmp_root):
    run_dir, code, summary, out = lockstep_run(case, tmp_root)
    assert code == 0, out[-4000:]
    assert summary["outcome"] == "completed" and not summary["fell"], summary
    assert summary["pace"] == "lockstep"
    assert summary["dropped"]["total"] == 0, summary["dropped"]
    ref_header, ref = read_csv(CASES[case][2])
    header, got = read_csv(run_dir / "trajectory.csv")
    assert header == ref_header, "trajectory.csv has the reference columns"
    t = header.index("t")
    # Rows are control steps from t = 0; the run also logs the state at the very end.
    n = len(ref)
    assert len(got) >= n, f"{len(got)} rows, reference {n}"
    assert np.abs(got[:n, t] - ref[:, t]).max() < 1e-9, "rows at the reference times"
    x, y = header.index("base_x"), header.index("base_y")
    dxy = float(np.hypot(*(got[n - 1, [x, y]] - ref[n - 1, [x, y]])))
    assert dxy < 0.02, f"pelvis {dxy:.4f} m from the reference at the end"
    joints = [i for i, h in enumerate(header) if h not in BASE]
    rms = float(np.sqrt(np.mean((got[:n, joints] - ref[:, joints]) ** 2)))
    assert rms < 0.02, f"joint angles {rms:.4f} rad RMS from the reference"
    assert summary["rows"] == len(got) and summary["control_steps"] >= n - 1
    print(f"{case}: end |dxy| {dxy:.2e} m, joints {rms:.2e} rad RMS, "
          f"{summary['motion']['fwd']:.2f} m forward, wall {summary['wall_time']:.1f} s")


def graph_run(out_dir, *args):
    """Runs the profile in one process with rpl-graph; returns trajectory.csv's bytes."""
    p = subprocess.run([str(bin_dir() / "rpl-graph"), "--out", str(out_dir), *args],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, (p.stdout + p.stderr)[-4000:]
    print(p.stdout.strip())
    return (Path(out_dir) / "trajectory.csv").read_bytes()


@pytest.mark.parametrize("case", list(CASES))
def test_the_in_process_graph_gives_the_dds_runs_bytes(case, tmp_root):
    run_dir, code, _, out = lockstep_run(case, tmp_root)
    assert code == 0, out[-4000:]
    profile, scenario, _ = CASES[case]
    got = graph_run(tmp_root / f"graph-{case}", "--profile", profile, "--scenario", scenario)
    want = (run_dir / "trajectory.csv").read_bytes()
    assert len(want) > 10_000 and got == want, "in-process == multi-process DDS, bit for bit"


def test_any_scenario_matches_the_independent_deploy_loop(tmp_root):
    import falcon_deploy
    run_dir = tmp_root / "tour"
    code, summary, out = launch(run_dir, "--profile", "falcon_sim", "--scenario", "falcon_tour")
    assert code == 0 and not summary["fell"], out[-4000:]
    header, got = read_csv(run_dir / "trajectory.csv")
    expected = falcon_deploy.run(ASSETS, REPO / "config/scenarios/falcon_tour.yaml")
    assert got.shape == expected.shape, (got.shape, expected.shape)
    assert np.abs(got[:, 0] - expected[:, 0]).max() < 1e-9
    dxy = np.hypot(got[:, 1] - expected[:, 1], got[:, 2] - expected[:, 2])
    rms = float(np.sqrt(np.mean((got[:, 8:] - expected[:, 8:]) ** 2)))
    print(f"tour: end |dxy| {dxy[-1]:.2e} m (max {dxy.max():.2e}), joints {rms:.2e} rad RMS")
    assert dxy[-1] < 0.02 and rms < 0.02
    # The tour turns (> 1 rad), side-steps and walks back: it is not one of the reference cases.
    assert abs(summary["motion"]["yaw_change"]) > 1.0
    # In one process on the bus: the same bytes.
    graph = graph_run(tmp_root / "graph-tour", "--profile", "falcon_sim", "--scenario", "falcon_tour")
    assert graph == (run_dir / "trajectory.csv").read_bytes()


def test_the_same_run_twice_gives_identical_trajectories(tmp_root):
    first_dir, code, _, out = lockstep_run("falcon_arms_stand", tmp_root)
    assert code == 0, out[-4000:]
    again = tmp_root / "again-falcon_arms_stand"
    code, summary, out = launch(again, "--profile", "falcon_sim", "--scenario", "falcon_arms_stand")
    assert code == 0, out[-4000:]
    a = (first_dir / "trajectory.csv").read_bytes()
    b = (again / "trajectory.csv").read_bytes()
    assert len(a) > 10_000 and a == b, "lockstep runs are reproducible bit for bit"


@pytest.mark.parametrize("case", list(CASES))
def test_realtime_runs_do_not_fall_and_report_timing(case, tmp_root):
    profile, scenario, _ = CASES[case]
    code, summary, out = realtime_attempts(
        lambda k: launch(tmp_root / f"realtime-{case}-{k}", "--profile", profile, "--scenario", scenario,
                         "--realtime", bins=release_bin_dir()))
    assert code == 0, out[-4000:]
    assert summary["pace"] == "realtime" and summary["outcome"] == "completed"
    assert not summary["fell"], summary["motion"]
    timing = summary["timing"]
    # The policy runs at its 50 Hz control rate on the wall clock, and the latencies of the
    # control path are measured.
    assert 15.0 < timing["policy_period_mean_ms"] < 25.0, timing
    for k in ("state_to_action_ms", "state_to_lowcmd_ms"):
        assert timing[k]["n"] > 0.8 * summary["control_steps"] and 0 < timing[k]["p50"] <= timing[k]["p99"], timing
    assert timing["policy_jitter_p99_ms"] >= 0
    assert 0.8 < summary["real_time_factor"] < 1.1, summary["real_time_factor"]
    if summary["scenario"] != "falcon_stand" and "walk" in summary["scenario"]:
        assert abs(summary["motion"]["fwd"]) > 2.0, "it walked"


def _wait_rows(run_dir, rows, proc, timeout=120):
    assert _rows_or_end(run_dir, rows, proc, timeout), "the launcher ended early"


def _rows_or_end(run_dir, rows, proc, timeout=120):
    """True once the trajectory has more than `rows` rows, False if the launcher ended first;
    fails after `timeout` s."""
    path = Path(run_dir) / "trajectory.csv"
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and path.read_text().count("\n") > rows:
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.1)
    pytest.fail(f"fewer than {rows} rows in {timeout} s")


def _wait_pids(log, proc, count=5, timeout=60):
    """The node pids rpl-launch reported as ready, once all `count` are: a sim in lockstep can
    write rows before its first heartbeat makes the launcher report it ready."""
    end = time.monotonic() + timeout
    while True:
        log.seek(0)
        pids = _pids(log.readlines())
        if len(pids) >= count:
            return pids
        assert proc.poll() is None, "the launcher ended early"
        assert time.monotonic() < end, f"only {sorted(pids)} ready after {timeout} s"
        time.sleep(0.05)


def _pids(stderr_lines):
    pids = {}
    for line in stderr_lines:
        m = re.search(r"rpl-launch: (\w+) ready \(pid (\d+)\)", line)
        if m:
            pids[m.group(1)] = int(m.group(2))
    return pids


def kill_mid_run(run_dir, victim, rows, stderr_path):
    """Starts the default falcon walk, SIGKILLs node `victim` once `rows` trajectory rows exist and
    lets the launcher end. Returns (launcher exit code, its stdout, the node pids)."""
    log = open(stderr_path, "w+")
    p = subprocess.Popen(launch_cmd(run_dir, "--profile", "falcon_sim", "--scenario", "falcon_walk_fwd"),
                         stdout=subprocess.PIPE, stderr=log, text=True)
    try:
        _wait_rows(run_dir, rows, p)
        pids = _wait_pids(log, p)
        os.kill(pids[victim], signal.SIGKILL)
        out, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return p.returncode, out, pids


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie not yet reaped by its parent counts as gone.
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _left_running(pids, timeout=10):
    """The nodes of `pids` ({name: pid}) still alive after up to `timeout` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and any(_alive(pid) for pid in pids.values()):
        time.sleep(0.1)
    return [n for n, pid in pids.items() if _alive(pid)]


@pytest.mark.parametrize("victim,safe", [
    ("policy", "bridge damping"), ("scenario", "bridge damping"), ("sim", "bridge damping"),
    ("bridge", "sim stopped"),
])
def test_killing_a_node_fails_the_run_in_a_safe_state(victim, safe, tmp_root):
    run_dir = tmp_root / f"kill-{victim}"
    code, out, pids = kill_mid_run(run_dir, victim, 100, tmp_root / f"kill-{victim}.stderr")
    assert set(pids) == {"recorder", "scenario", "policy", "bridge", "sim"}, pids
    assert code == 1, out
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["outcome"] == "failed"
    assert summary["failure"] == f"node {victim} killed by signal 9 (SIGKILL)", summary["failure"]
    assert summary["safe_state"].startswith(safe), summary["safe_state"]
    assert not summary["fell"], "stopped before anything bad happened"
    if safe == "bridge damping":
        assert summary["bridge"]["state"] == "DAMPING"
    assert 1.9 < summary["sim_time"] < 10.0
    assert not _left_running(pids), "no node left running"


def test_a_killed_launcher_leaves_no_orphans(tmp_root):
    run_dir = tmp_root / "kill-launcher"
    log = open(tmp_root / "kill-launcher.stderr", "w+")
    p = subprocess.Popen(launch_cmd(run_dir, "--profile", "falcon_sim", "--scenario", "falcon_walk_fwd"),
                         stdout=subprocess.DEVNULL, stderr=log)
    try:
        _wait_rows(run_dir, 50, p)
        pids = _wait_pids(log, p)
        assert len(pids) == 5, pids
        p.kill()
        p.wait()
    finally:
        if p.poll() is None:
            p.kill()
    assert not _left_running(pids), "nodes outlived the launcher"


def test_bad_options_are_named(tmp_root):
    p = subprocess.run(launch_cmd(tmp_root / "bad", "--scenario", "no_such_scenario"),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert "no_such_scenario" in p.stderr and "falcon_walk_fwd" in p.stderr, p.stderr
    p = subprocess.run(launch_cmd(tmp_root / "bad", "--set", "nosuchnode:a=1"),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "no node named nosuchnode" in p.stderr, p.stderr
    p = subprocess.run(launch_cmd(tmp_root / "bad", "--set", "sim:sim.timestep=-1"),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and "sim" in p.stdout, p.stdout
    summary = json.loads((tmp_root / "bad" / "summary.json").read_text())
    assert summary["failure"].startswith("node sim exited with status"), summary
    assert "timestep" in summary["failure_log"], summary["failure_log"]


@pytest.mark.parametrize("profile, nodes", [("falcon_robot", ["recorder", "policy", "bridge"]),
                                           ("falcon_robot_remote", ["recorder", "teleop", "policy", "bridge"])])
def test_robot_profile_ends_through_damping(tmp_root, profile, nodes):
    """The robot graphs (policy + bridge, wall clock, no sim node of its own; with the remote's
    teleop or without a command source) against the sim standing in for the G1 (release
    binaries, as the robot runs them): a user's Ctrl-C ends the run through bridge damping, not
    by cutting the LowCmd stream. A run with LowState gaps whose timing shows the host held the
    control path is run again (conftest.realtime_attempts)."""

    def attempt(k):
        bins = release_bin_dir()
        domain = next_domain()
        net = ["--network", "loopback", "--domain-id", str(domain)]
        robot = subprocess.Popen([str(bins / "rpl-sim"), "--config", str(REPO / "config/sim/falcon_g1_29dof.yaml"),
                                  *net, "--set", "sim.mode=realtime"], stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        run_dir = tmp_root / f"{profile}-{k}"
        log = open(tmp_root / f"{profile}-{k}.stderr", "w+")
        cmd = [str(bins / "rpl-launch"), "--run-dir", str(run_dir), "--bin-dir", str(bins),
               "--profile", profile, *net]
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True)
        try:
            end = time.monotonic() + 60
            while time.monotonic() < end:
                log.seek(0)
                if "bridge ready" in log.read():
                    break
                assert p.poll() is None, "the launcher ended early"
                time.sleep(0.1)
            time.sleep(2.0)
            p.send_signal(signal.SIGINT)
            out, _ = p.communicate(timeout=60)
        finally:
            for q in (p, robot):
                if q.poll() is None:
                    q.kill()
                    q.wait()
        return p.returncode, json.loads((run_dir / "summary.json").read_text()), out

    def gaps_on_a_held_host(summary):
        if summary["dropped"]["monitor_lowstate_gaps"] < 5:
            return None
        return stall_evidence(summary)

    code, summary, out = realtime_attempts(attempt, stalled=gaps_on_a_held_host)
    assert code == 0, out
    assert summary["target"] == "robot" and summary["outcome"] == "completed", summary
    assert summary["safe_state"] == "bridge damping (damp requested: rpl-launch: stopped by the user)"
    assert summary["control_steps"] > 20, "the policy ran on the robot's state"
    assert summary["rows"] > 20 and summary["dropped"]["monitor_lowstate_gaps"] < 5
    assert [n["name"] for n in summary["nodes"]] == nodes, "no scenario, no sim"
    assert summary["recording"] == "recording.mcap"


def test_ros2_launch_files_name_existing_configs():
    """The ROS 2 launch files (for users with ROS 2; no ROS here to run them) parse and every
    config they start a node with exists."""
    import ast
    files = sorted((REPO / "launch_scripts" / "ros2").glob("*.launch.py"))
    assert len(files) == 2
    for f in files:
        tree = ast.parse(f.read_text(), str(f))
        names = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        assert "generate_launch_description" in names, f
        configs = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
                   and n.value.endswith(".yaml") and "/" in n.value]
        assert configs, f
        for c in configs:
            assert (REPO / "config" / c).is_file(), f"{f.name}: {c}"


def test_profiles_by_name_come_from_the_tree_rpl_root_names(tmp_path):
    """`rpl-launch --profile NAME` looks in `$RPL_ROOT/config/launch` (the tree setup.sh runs
    from), so a binary built by another clone sharing the target dir still finds this tree's."""
    (tmp_path / "config" / "launch").mkdir(parents=True)
    (tmp_path / "config" / "launch" / "only_here.yaml").write_text("launch: {}\n")
    env = dict(os.environ, RPL_ROOT=str(tmp_path))
    r = subprocess.run([str(bin_dir() / "rpl-launch"), "--profile", "nowhere"],
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode != 0 and "(known: only_here)" in r.stderr, r.stderr
