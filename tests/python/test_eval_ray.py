"""`rpl-eval --ray`: the CI sweep (config/eval/ci_small.yaml, 18 episodes) on a one-machine Ray
cluster that the test starts (`ray start --head` on 127.0.0.1, 2 CPUs, token authentication with
a token of its own, stopped after) gives exactly the rows of the same sweep on local worker
processes; a rerun on Ray finds everything done."""

import os
import secrets
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

import pytest

from conftest import release_bin_dir

ray = pytest.importorskip("ray", reason="ray is not installed (tests/python/requirements.txt has it)")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster():
    """A Ray head on this machine; yields its address and the environment that reaches it."""
    tmp = Path(tempfile.mkdtemp(prefix="rplray"))  # short: Ray's socket paths live under it
    token = tmp / "token"
    token.write_text(secrets.token_hex(32))
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_USAGE_STATS_ENABLED": "0"}
    ray_bin = Path(os.environ.get("RPL_VENV", "")) / "bin" / "ray"
    port = free_port()
    subprocess.run([str(ray_bin), "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
                    "--num-cpus", "2", "--include-dashboard=false", "--disable-usage-stats",
                    "--temp-dir", str(tmp / "ray")], env=env, check=True, capture_output=True, timeout=120)
    try:
        yield f"127.0.0.1:{port}", env
    finally:
        subprocess.run([str(ray_bin), "stop"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(tmp, ignore_errors=True)


def sweep(out, env, *args):
    p = subprocess.run([str(release_bin_dir() / "rpl-eval"), "--sweep", "ci_small", "--out", str(out), *args],
                       env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-4000:]
    return sorted((Path(out) / "results.jsonl").read_text().splitlines()), p.stderr


def test_a_sweep_on_ray_gives_the_rows_of_a_local_sweep(cluster, tmp_path):
    address, env = cluster
    on_ray, log = sweep(tmp_path / "ray", env, "--ray", address)
    assert "18 to run on Ray" in log, log
    local, _ = sweep(tmp_path / "local", env, "--workers", "2")
    assert len(on_ray) == 18 and on_ray == local, "same seeds, same rows"
    # A rerun finds every episode done.
    again, log = sweep(tmp_path / "ray", env, "--ray", address)
    assert "0 to run" in log and again == on_ray, log
