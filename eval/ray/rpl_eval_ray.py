"""The Ray driver of `rpl-eval --ray ADDRESS` (rpl-eval starts it; it is not a tool of its own).

It reads episodes (JSON lines, as `rpl-eval worker` takes them) on stdin to its end, runs each as
a Ray task of one CPU that pipes that episode through the same `rpl-eval worker` binary a local
sweep uses, and prints each task's row (a JSON line) on stdout as the task finishes, in the order
they finish. rpl-eval keeps the results file, the progress line and the report, so a sweep on Ray
gives the rows of a local one and resumes the same way.

Every node of the cluster needs the binary, the source tree (configs) and the assets at the paths
the driver has (a shared file system, or the same image on each node); the driver's `RPL_*` and
`MUJOCO_*` variables are passed on to the tasks. A task that fails is reported on stderr with the
worker's last words and the others go on; the exit code is 1 if any failed (rpl-eval then names the
episodes without a row, which a rerun retries).
"""

import argparse
import json
import os
import subprocess
import sys

import ray


@ray.remote(num_cpus=1, max_retries=0)
def run_episode(episode: str, argv: list, cwd: str) -> str:
    p = subprocess.run(argv, input=episode + "\n", capture_output=True, text=True, cwd=cwd)
    rows = p.stdout.strip().splitlines()
    if p.returncode != 0 or len(rows) != 1:
        raise RuntimeError(f"rpl-eval worker exited with {p.returncode}: {p.stderr.strip()[-2000:]}")
    return rows[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--address", required=True, help="Ray cluster: `auto` or HOST:PORT")
    ap.add_argument("--worker-bin", required=True, help="the rpl-eval binary")
    ap.add_argument("--out", required=True, help="the sweep's output folder")
    ap.add_argument("--revision", required=True, help="git revision the rows record")
    args = ap.parse_args()

    env = {k: v for k, v in os.environ.items() if k.startswith(("RPL_", "MUJOCO_"))}
    ray.init(address=args.address, runtime_env={"env_vars": env}, log_to_driver=False,
             logging_level="WARNING", configure_logging=False)
    argv = [args.worker_bin, "worker", "--out", args.out, "--revision", args.revision]
    pending = {}
    for line in sys.stdin:
        line = line.strip()
        if line:
            pending[run_episode.remote(line, argv, os.getcwd())] = line
    resources = ray.cluster_resources()
    print(f"rpl-eval-ray: {len(pending)} episodes on a cluster of {resources.get('CPU', 0):.0f} CPUs",
          file=sys.stderr, flush=True)
    failed = 0
    while pending:
        (ref,), _ = ray.wait(list(pending), num_returns=1)
        episode = json.loads(pending.pop(ref))
        try:
            row = ray.get(ref)
        except Exception as e:  # the task's own error, with the worker's stderr
            failed += 1
            print(f"rpl-eval-ray: {episode['family']} level {episode['level']} seed {episode['seed']}: {e}",
                  file=sys.stderr, flush=True)
            continue
        print(row, flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
