"""Shared fixtures for the cross-language tests: where the Rust binaries and the .msg files are,
and helpers to run them."""

import contextlib
import itertools
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
MSGS = REPO / "msgs"

# The RTPS port mapping (7400 + 250 * domain + ...) stops at domain 232, and the nodes refuse a
# higher one. Every test takes its domain here, so a long run wraps around instead of running off
# the end. The start depends on the pid: two runs side by side share domains only when their
# starts lie within a run's length (~60 domains) of each other.
_domain_counter = itertools.count(os.getpid() % 200)


def next_domain() -> int:
    """A DDS domain (1..=232) of its own for one test's nodes and peers."""
    return 1 + next(_domain_counter) % 232


def bin_dir() -> Path:
    """Directory holding the built Rust binaries (set by tests/run, else the cargo default)."""
    if "RPL_BIN_DIR" in os.environ:
        return Path(os.environ["RPL_BIN_DIR"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "debug"


def release_bin_dir() -> Path:
    """Directory holding the release binaries (real-time runs are timed as users run them, not on
    unoptimized builds; set by tests/run, else the cargo default)."""
    if "RPL_RELEASE_BIN_DIR" in os.environ:
        path = Path(os.environ["RPL_RELEASE_BIN_DIR"])
    else:
        path = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target")) / "release"
    if not (path / "rpl-launch").exists():
        pytest.fail(f"no release binaries in {path}: cargo build --release --bins (tests/run does)")
    return path


def rpl_bin() -> Path:
    path = bin_dir() / "rpl"
    if not path.exists():
        pytest.fail(f"{path} does not exist: build the workspace first (tests/run does)")
    return path


def run_rpl(*args: str, stdin: str = "", timeout: float = 120) -> str:
    """Runs `rpl args...` to completion and returns stdout; fails the test on a non-zero exit."""
    proc = subprocess.run(
        [str(rpl_bin()), *args], input=stdin, capture_output=True, text=True, timeout=timeout
    )
    if proc.returncode != 0:
        pytest.fail(f"rpl {' '.join(args)} exited {proc.returncode}:\n{proc.stderr[-4000:]}")
    return proc.stdout


def echo_to_file(topic: str, typ: str, net: list, path) -> subprocess.Popen:
    """`rpl topic echo` (command QoS) into the file `path` (a pipe nobody reads until the end
    would fill up and stall it); read it with `stop_echo`."""
    p = subprocess.Popen([str(rpl_bin()), "topic", "echo", topic, typ, "--qos", "command", *net],
                         stdout=open(path, "w"), stderr=subprocess.DEVNULL, text=True)
    p.path = path
    return p


def echoed(p: subprocess.Popen) -> list:
    """The messages an `echo_to_file` has printed so far (whole lines only)."""
    text = Path(p.path).read_text()
    return [json.loads(line) for line in text[:text.rfind("\n") + 1].splitlines() if line.startswith("{")]


def stop_echo(p: subprocess.Popen) -> list:
    """Stops an `echo_to_file` and returns the messages it printed."""
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=30)
    return echoed(p)


def wait_echoed(p: subprocess.Popen, pred, timeout=30) -> list:
    """Waits until the messages an `echo_to_file` printed so far (whole lines) satisfy `pred`
    (a function of the list); fails with the last few after `timeout` s."""
    deadline = time.monotonic() + timeout
    while True:
        msgs = echoed(p)
        if pred(msgs):
            return msgs
        assert time.monotonic() < deadline, f"{p.path}: {len(msgs)} messages, the last {msgs[-3:]}"
        time.sleep(0.05)


def rpl_json_lines(*args: str, stdin: str = "") -> list:
    return [json.loads(line) for line in run_rpl(*args, stdin=stdin).splitlines() if line.strip()]


@pytest.fixture(scope="session")
def rpl_types() -> list:
    return run_rpl("msg", "list").split()


def recorder(tmp_path, name, topics, net):
    """A `running` entry for rpl-record of `topics` (`[(topic, type, qos or None)]`) into
    `<tmp_path>/<name>.mcap`, its config written to `<tmp_path>/<name>.yaml`."""
    cfg = tmp_path / f"{name}.yaml"
    lines = [f"    - {{topic: {t}, type: {ty}" + (f", qos: {q}}}" if q else "}") for t, ty, q in topics]
    cfg.write_text("runtime: {dds: {network: loopback}}\nrecorder:\n  topics:\n" + "\n".join(lines) + "\n")
    return ([bin_dir() / "rpl-record", "--config", cfg, "--output", tmp_path / f"{name}.mcap", *net], "recording")


def wait_until(pred, timeout, what):
    """Waits until `pred()` holds; fails after `timeout` s naming `what` (a text, or a function
    giving one at the time of failure)."""
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() >= end:
            pytest.fail(f"timed out waiting for {what() if callable(what) else what}")
        time.sleep(0.02)


def recorded_counts(path) -> dict:
    """Messages per topic in an MCAP file that may still be being written (rpl-record closes a
    chunk at least every flush period): what its whole chunks hold so far."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    counts, topics = {}, {}
    try:
        with open(path, "rb") as f:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    t = topics[record.channel_id]
                    counts[t] = counts.get(t, 0) + 1
    except Exception:  # not there yet, or the chunk being written
        pass
    return counts


def wait_recorded(path, want: dict, timeout=60) -> dict:
    """Waits until the MCAP file at `path` (being written by rpl-record) holds at least `want`
    ({topic: count}) messages; fails naming what it holds after `timeout` s."""
    deadline = time.monotonic() + timeout
    while True:
        got = recorded_counts(path)
        if all(got.get(t, 0) >= n for t, n in want.items()):
            return got
        assert time.monotonic() < deadline, f"{path}: recorded {got}, waiting for {want}"
        time.sleep(0.1)


# The bridge's state watchdog in the sim configs (bridge.watchdog.state_timeout, seconds).
STATE_WATCHDOG_S = 0.05


def stall_evidence(summary: dict):
    """What a run's own timing says about the host: a text if a control-path process was held for
    more than half the bridge's state watchdog (policy jitter p99 or the slowest state->LowCmd),
    else None."""
    t = summary.get("timing") or {}
    worst = max(t.get("policy_jitter_p99_ms", 0.0), (t.get("state_to_lowcmd_ms") or {}).get("max", 0.0))
    if worst <= 1000 * STATE_WATCHDOG_S / 2:
        return None
    return f"control path held {worst:.0f} ms (watchdog {1000 * STATE_WATCHDOG_S:.0f} ms)"


# The bridge's watchdogs, as its failure reasons name them: what a held host trips.
WATCHDOG_FAILURES = ("robot state stale", "policy targets stale")


def host_stall(summary: dict):
    """The evidence, if a real-time run's failure was the host's rather than the stack's; else
    None. It is when the bridge damped on one of its watchdogs (a stale robot state or stale
    policy targets) while the run's own timing shows a control-path process held for more than
    half the state watchdog: the sim's LowState and its /clock reach the bridge on separate
    streams, so a host that holds one of them that long makes sim time pass with no state (or no
    targets), and damping is then the bridge's correct answer. (Seen on a shared CI host: state->
    LowCmd p99 61-97 ms, policy jitter p99 57-95 ms; on this 2-core machine under `stress-ng --cpu
    8` the worst was 32 ms with no damping.)"""
    if not any(w in (summary.get("failure") or "") for w in WATCHDOG_FAILURES):
        return None
    return stall_evidence(summary)


def realtime_attempts(run, attempts=3, stalled=host_stall, skip_if_held=None):
    """Runs `run(k)` (a real-time run, attempt k; returns a tuple whose [1] is its summary) until
    one is not a host stall (`stalled(summary)` gives no evidence), and returns that result. A
    host that stalls every attempt fails the test naming the evidence, or, for a graph known to
    need more than a loaded 2-core host has, skips it with `skip_if_held` (why, and where its
    logic is tested without real time) and the evidence."""
    stalls = []
    for k in range(attempts):
        result = run(k)
        stall = stalled(result[1])
        if stall is None:
            return result
        stalls.append(stall)
        print(f"real-time attempt {k + 1}: the host stalled ({stall}); running again")
    if skip_if_held:
        pytest.skip(f"{skip_if_held}; the host stalled all {attempts} runs: {stalls}")
    pytest.fail(f"all {attempts} real-time runs ended on a host stall: {stalls}")


@contextlib.contextmanager
def running(tmp_path, nodes, timeout=60):
    """Starts each node of `nodes` ({name: (argv, ready text or None)}) with its output in
    `<tmp_path>/<name>.log`, waits until every log shows its ready text (failing if a node exits
    first or `timeout` passes), and stops them all with SIGTERM on leaving."""
    procs = []
    try:
        for name, (argv, _) in nodes.items():
            log = open(tmp_path / f"{name}.log", "w+")
            procs.append(subprocess.Popen([str(a) for a in argv], stdout=log, stderr=subprocess.STDOUT))
        deadline = time.monotonic() + timeout
        while not all(ready is None or ready in (tmp_path / f"{name}.log").read_text()
                      for name, (_, ready) in nodes.items()):
            assert time.monotonic() < deadline and all(p.poll() is None for p in procs), "nodes did not start"
            time.sleep(0.1)
        yield procs
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            p.wait(timeout=30)
