"""Whole-graph throughput: seconds of sim time per wall second, on one core, for the FALCON
walk_fwd graph three ways. Prints a table (and one JSON line per row with --json). "run" is the
stepping alone, "process" includes start-up (loading models, discovery): what a user waits;
"episodes / core-hour" is 3600 s over the process time of one such 10 s episode.
`--profile falcon_sim_depth` adds the perception path (the sim's two ray-cast depth cameras at
10 Hz, rpl-depth-preprocess); the Python loop has no depth and runs only for falcon_sim.
`--eval` adds an rpl-eval sweep (config/eval/ci_small.yaml, 18 episodes) on one worker pinned
to one core: its episodes per core-hour, start-up and early ends included.

- in-process: `rpl-graph` (sim, bridge, policy, scenario and the monitor in one thread on the
  in-memory bus), pinned to CPU 0; run = its summary's wall time of the graph run;
- DDS lockstep: `rpl-launch` (every node its own process over DDS on loopback), all pinned to
  CPU 0; run = from the first LowState to the end (the summary's real-time factor);
- Python: MuJoCo + onnxruntime in one loop (tests/python/falcon_deploy.py, the independent deploy
  loop the tests compare with), pinned to CPU 0; run = the loop minus a (warm) zero-length run's
  set-up.

Run with the release binaries: `python sim/graph/bench/graph_bench.py [--repeat 3]` after
`source launch_scripts/setup.sh` (it reads CARGO_TARGET_DIR, RPL_ASSETS and RPL_VENV's Python).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
BIN = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target")) / "release"
ASSETS = Path(os.environ.get("RPL_ASSETS", REPO.parent / "shared" / "assets"))
SCENARIO = "falcon_walk_fwd"
PIN = ["taskset", "-c", "0"]


def in_process(profile):
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run([*PIN, str(BIN / "rpl-graph"), "--profile", profile, "--scenario", SCENARIO,
                        "--out", d], capture_output=True, text=True, check=True)
        process = time.perf_counter() - t0
        s = json.loads((Path(d) / "summary.json").read_text())
        return s["sim_time"], s["wall"], process


def dds(profile):
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([*PIN, str(BIN / "rpl-launch"), "--profile", profile, "--scenario", SCENARIO,
                        "--no-record", "-q", "--run-dir", d, "--bin-dir", str(BIN),
                        "--domain-id", str(150 + os.getpid() % 50)],
                       capture_output=True, text=True, check=True)
        s = json.loads((Path(d) / "summary.json").read_text())
        return s["sim_time"], s["sim_time"] / s["real_time_factor"], s["wall_time"]


def python_loop(_profile):
    code = ("import sys, time, os; sys.path.insert(0, %r); os.environ['OMP_NUM_THREADS'] = '1'\n"
            "import falcon_deploy, onnxruntime\n"
            "a, s = %r, %r\n"
            "falcon_deploy.run(a, s, duration=0.0)\n"
            "t0 = time.perf_counter(); falcon_deploy.run(a, s, duration=0.0); t1 = time.perf_counter()\n"
            "rows = falcon_deploy.run(a, s); t2 = time.perf_counter()\n"
            "print(rows[-1][0], (t2 - t1) - (t1 - t0), t2 - t1)") % (
                str(REPO / "tests/python"), str(ASSETS), str(REPO / f"config/scenarios/{SCENARIO}.yaml"))
    t0 = time.perf_counter()
    out = subprocess.run([*PIN, sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    process = time.perf_counter() - t0
    sim, run, _ = map(float, out.split())
    return sim, run, process


def eval_sweep():
    """rpl-eval's ci_small on one worker, one core: (episodes, wall s)."""
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run([*PIN, str(BIN / "rpl-eval"), "--sweep", "ci_small", "--out", d, "--workers", "1"],
                       capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
        n = len((Path(d) / "results.jsonl").read_text().splitlines())
        return n, wall


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", action="append", help="launch profile(s) (default falcon_sim)")
    ap.add_argument("--eval", action="store_true", help="also time rpl-eval's ci_small sweep")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rows = []
    for profile in a.profile or ["falcon_sim"]:
        ways = [("in-process (rpl-graph)", in_process), ("DDS lockstep (rpl-launch)", dds)]
        if profile == "falcon_sim":
            ways.append(("Python MuJoCo + onnxruntime", python_loop))
        for name, f in ways:
            runs = [f(profile) for _ in range(a.repeat)]
            sim = runs[0][0]
            run = min(r for _, r, _ in runs)
            process = min(p for _, _, p in runs)
            rows.append((profile, name, sim, run, process))
            if a.json:
                print(json.dumps({"profile": profile, "graph": name, "sim_s": sim, "run_s": run,
                                  "process_s": process}))
    print(f"{'profile':17} {'graph (' + SCENARIO + ', one core)':36} {'sim s':>6} {'run s':>7}"
          f" {'x real time':>12} {'vs in-process':>14} {'process s':>10} {'x real time':>12}"
          f" {'episodes/core-h':>16}")
    base = {}
    for profile, name, sim, run, process in rows:
        base.setdefault(profile, sim / run)
        print(f"{profile:17} {name:36} {sim:6.2f} {run:7.3f} {sim / run:12.1f}"
              f" {sim / run / base[profile]:14.2f} {process:10.2f} {sim / process:12.1f}"
              f" {3600 / process:16.0f}")
    if a.eval:
        best = min((eval_sweep() for _ in range(a.repeat)), key=lambda r: r[1])
        n, wall = best
        print(f"rpl-eval ci_small, 1 worker on one core: {n} episodes in {wall:.1f} s ="
              f" {3600 * n / wall:.0f} episodes per core-hour")
        if a.json:
            print(json.dumps({"eval": "ci_small", "episodes": n, "wall_s": wall}))


if __name__ == "__main__":
    main()
