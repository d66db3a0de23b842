"""Whole-graph throughput: seconds of sim time per wall second, on one core, for the FALCON
walk_fwd graph three ways. Prints a table (and one JSON line per row with --json).

- in-process: `rpl-graph` (sim, bridge, policy, scenario and the monitor in one thread on the
  in-memory bus), pinned to CPU 0;
- DDS lockstep: `rpl-launch` (every node its own process over DDS on loopback), all pinned to
  CPU 0; wall time is the launcher's `wall_time` (start-up included: what a user waits);
- Python: MuJoCo + onnxruntime in one loop (tests/python/falcon_deploy.py, the independent deploy
  loop the tests compare with), pinned to CPU 0, one onnxruntime thread.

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
    t0 = time.perf_counter()
    out = subprocess.run([*PIN, str(BIN / "rpl-graph"), "--profile", "falcon_sim", "--scenario", SCENARIO],
                         capture_output=True, text=True, check=True).stdout
    wall = time.perf_counter() - t0
    sim = float(out.split(": ", 1)[1].split(" s of sim")[0])
    return sim, wall


def dds():
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([*PIN, str(BIN / "rpl-launch"), "--profile", "falcon_sim", "--scenario", SCENARIO,
                        "--no-record", "-q", "--run-dir", d, "--bin-dir", str(BIN),
                        "--domain-id", str(150 + os.getpid() % 50)],
                       capture_output=True, text=True, check=True)
        s = json.loads((Path(d) / "summary.json").read_text())
        return s["sim_time"], s["wall_time"]


def python_loop():
    code = ("import sys, time, os; sys.path.insert(0, %r); os.environ['OMP_NUM_THREADS'] = '1'\n"
            "import falcon_deploy, onnxruntime\n"
            "t0 = time.perf_counter(); rows = falcon_deploy.run(%r, %r); w = time.perf_counter() - t0\n"
            "print(rows[-1][0], w)") % (str(REPO / "tests/python"), str(ASSETS),
                                          str(REPO / f"config/scenarios/{SCENARIO}.yaml"))
    out = subprocess.run([*PIN, sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    sim, wall = map(float, out.split())
    return sim, wall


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
        best = min(w for _, w in runs)
        rows.append((name, sim, best, sim / best))
        if a.json:
            print(json.dumps({"graph": name, "sim_s": sim, "wall_s": best, "x_real_time": sim / best}))
    base = rows[0][3]
    print(f"{'graph (FALCON ' + SCENARIO + ', one core)':44} {'sim s':>7} {'wall s':>8} {'x real time':>12} {'vs in-process':>14}")
    for name, sim, wall, x in rows:
        print(f"{name:44} {sim:7.2f} {wall:8.2f} {x:12.1f} {x / base:14.2f}")


if __name__ == "__main__":
    main()
