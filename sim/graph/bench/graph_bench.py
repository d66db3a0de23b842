"""Whole-graph throughput: seconds of sim time per wall second, on one core, for the FALCON
walk_fwd graph three ways. Prints a table (and one JSON line per row with --json). "run" is the
stepping alone, "process" includes start-up (loading models, discovery): what a user waits.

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


def in_process():
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run([*PIN, str(BIN / "rpl-graph"), "--profile", "falcon_sim", "--scenario", SCENARIO,
                        "--out", d], capture_output=True, text=True, check=True)
        process = time.perf_counter() - t0
        s = json.loads((Path(d) / "summary.json").read_text())
        return s["sim_time"], s["wall"], process


def dds():
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([*PIN, str(BIN / "rpl-launch"), "--profile", "falcon_sim", "--scenario", SCENARIO,
                        "--no-record", "-q", "--run-dir", d, "--bin-dir", str(BIN),
                        "--domain-id", str(150 + os.getpid() % 50)],
                       capture_output=True, text=True, check=True)
        s = json.loads((Path(d) / "summary.json").read_text())
        return s["sim_time"], s["sim_time"] / s["real_time_factor"], s["wall_time"]


def python_loop():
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


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rows = []
    for name, f in [("in-process (rpl-graph)", in_process), ("DDS lockstep (rpl-launch)", dds),
                    ("Python MuJoCo + onnxruntime", python_loop)]:
        runs = [f() for _ in range(a.repeat)]
        sim = runs[0][0]
        run = min(r for _, r, _ in runs)
        process = min(p for _, _, p in runs)
        rows.append((name, sim, run, process))
        if a.json:
            print(json.dumps({"graph": name, "sim_s": sim, "run_s": run, "process_s": process}))
    base = rows[0][1] / rows[0][2]
    print(f"{'graph (FALCON ' + SCENARIO + ', one core)':36} {'sim s':>6} {'run s':>7} {'x real time':>12}"
          f" {'vs in-process':>14} {'process s':>10} {'x real time':>12}")
    for name, sim, run, process in rows:
        print(f"{name:36} {sim:6.2f} {run:7.3f} {sim / run:12.1f} {sim / run / base:14.2f}"
              f" {process:10.2f} {sim / process:12.1f}")


if __name__ == "__main__":
    main()
