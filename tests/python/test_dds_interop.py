"""DDS interop with an independent peer: a Rust node (the `rpl` tool on rpl-runtime) and a
CycloneDDS participant exchange `rt/lowcmd` (Unitree's own IDL type and CRC) and rpl_msgs topics
in both directions, discovering each other by unicast on 127.0.0.1. A Rust node that is stopped by
SIGTERM leaves cleanly and its peers are told at once, not after a lease expires."""

import json
import signal
import subprocess
import tempfile
import time

import pytest

from conftest import next_domain, rpl_bin, wait_until
from cyclone_peer import (
    CRC, DataReader, DataWriter, DomainParticipant, Header_, JointTargets_, LocomotionCommand_, LowCmd_,
    MotorCmd_, Time_, Topic, to_plain,
)


@pytest.fixture
def domain():
    return next_domain()


class RustNode:
    """`rpl topic ...` as a child process on the loopback network."""

    def __init__(self, domain, *args):
        self.out = tempfile.TemporaryFile(mode="w+")
        self.err = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            [str(rpl_bin()), "topic", *args, "--network", "loopback", "--domain-id", str(domain)],
            stdout=self.out, stderr=self.err, text=True)

    def wait(self, timeout=30):
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f"rust node did not finish:\n{self.stderr()}")
        return self.proc.returncode

    def stdout_json(self):
        self.out.seek(0)
        return [json.loads(line) for line in self.out.read().splitlines() if line.strip()]

    def stderr(self):
        self.err.seek(0)
        return self.err.read()[-4000:]

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def sample_lowcmd(i=0):
    m = LowCmd_(mode_pr=1, mode_machine=5, motor_cmd=[
        MotorCmd_(mode=1 if j < 29 else 0, q=0.125 * j + i, dq=-0.5, tau=0.25, kp=40.0 + j, kd=1.5, reserve=j)
        for j in range(35)], reserve=[1, 2, 3, 4], crc=0)
    m.crc = CRC().Crc(m)
    return m


def test_rust_lowcmd_reaches_cyclone_with_unitree_crc(domain):
    dp = DomainParticipant(domain)
    reader = DataReader(dp, Topic(dp, "rt/lowcmd", LowCmd_))
    sent = to_plain(sample_lowcmd())
    sent["crc"] = 0  # the Rust side stamps it
    node = RustNode(domain, "pub", "rt/lowcmd", "unitree_hg/msg/LowCmd", json.dumps(sent),
                    "--stamp-crc", "--count", "30", "--rate", "20", "--wait-readers", "1")
    try:
        got = []
        wait_until(lambda: got.extend(reader.take(10)) or len(got) >= 5, 20, "LowCmd from Rust")
        assert node.wait() == 0, node.stderr()
    finally:
        node.close()
    for m in got:
        assert m.crc == CRC().Crc(m), "Unitree's CRC must accept the Rust frame"
        plain = to_plain(m)
        plain["crc"] = 0
        assert plain == sent


def test_cyclone_lowcmd_reaches_rust_and_bad_crc_is_flagged(domain):
    dp = DomainParticipant(domain)
    writer = DataWriter(dp, Topic(dp, "rt/lowcmd", LowCmd_))
    node = RustNode(domain, "echo", "rt/lowcmd", "unitree_hg/msg/LowCmd", "--count", "6", "--timeout", "20")
    try:
        wait_until(lambda: writer.get_matched_subscriptions(), 15, "the Rust reader")
        good = [sample_lowcmd(i) for i in range(3)]
        bad = [sample_lowcmd(i) for i in range(3, 6)]
        for m in bad:
            m.crc ^= 1
        for m in good + bad:
            writer.write(m)
            time.sleep(0.05)
        assert node.wait() == 0, node.stderr()
        assert node.stdout_json() == [to_plain(m) for m in good + bad]
        assert "6 received, 3 checksum mismatches" in node.stderr()
    finally:
        node.close()


def locomotion(i):
    return LocomotionCommand_(header=Header_(stamp=Time_(sec=10 + i, nanosec=500), frame_id="pelvis"), mode=1,
                              vx=0.5, vy=-0.25, yaw_rate=0.125 * i, base_height=0.75, waist_yaw=0.0,
                              waist_roll=-0.0625, waist_pitch=0.03125)


def targets(i):
    return JointTargets_(header=Header_(stamp=Time_(sec=3, nanosec=i), frame_id=""),
                         state_stamp=Time_(sec=2, nanosec=999_999_999), state_tick=1000 + i, source="falcon",
                         joint_indices=list(range(i)), q=[0.5 * j for j in range(i)], kp=[], kd=[1.0] * i)


RPL_CASES = [
    ("/rpl/cmd/locomotion", "rt/rpl/cmd/locomotion", "rpl_msgs/msg/LocomotionCommand", LocomotionCommand_, locomotion),
    ("/rpl/action/lower", "rt/rpl/action/lower", "rpl_msgs/msg/JointTargets", JointTargets_, targets),
]


@pytest.mark.parametrize("ros_topic,dds_topic,typename,idl,make", RPL_CASES)
def test_rpl_msgs_from_cyclone_to_rust(domain, ros_topic, dds_topic, typename, idl, make):
    dp = DomainParticipant(domain)
    writer = DataWriter(dp, Topic(dp, dds_topic, idl))
    node = RustNode(domain, "echo", ros_topic, typename, "--count", "4", "--timeout", "20")
    try:
        wait_until(lambda: writer.get_matched_subscriptions(), 15, "the Rust reader")
        msgs = [make(i) for i in range(4)]
        for m in msgs:
            writer.write(m)
            time.sleep(0.05)
        assert node.wait() == 0, node.stderr()
        assert node.stdout_json() == [to_plain(m) for m in msgs]
    finally:
        node.close()


@pytest.mark.parametrize("ros_topic,dds_topic,typename,idl,make", RPL_CASES)
def test_rpl_msgs_from_rust_to_cyclone(domain, ros_topic, dds_topic, typename, idl, make):
    dp = DomainParticipant(domain)
    reader = DataReader(dp, Topic(dp, dds_topic, idl))
    msgs = [to_plain(make(i)) for i in range(5)]
    # The Rust side publishes the JSON lines it reads from stdin, cycling through them.
    proc = subprocess.Popen(
        [str(rpl_bin()), "topic", "pub", ros_topic, typename, "-", "--count", "40", "--rate", "40",
         "--wait-readers", "1", "--network", "loopback", "--domain-id", str(domain)],
        stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        proc.stdin.write("".join(json.dumps(m) + "\n" for m in msgs))
        proc.stdin.close()
        got = []
        wait_until(lambda: got.extend(reader.take(50)) or len(got) >= 10, 20, f"{typename} from Rust")
        assert proc.wait(30) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    got = [to_plain(m) for m in got]
    # Every sample is one of the published messages, in the published cyclic order.
    first = msgs.index(got[0])
    assert got == [msgs[(first + k) % len(msgs)] for k in range(len(got))]


def test_sigterm_leaves_cleanly_and_peers_are_told(domain):
    dp = DomainParticipant(domain)
    writer = DataWriter(dp, Topic(dp, "rt/lowcmd", LowCmd_))
    node = RustNode(domain, "echo", "rt/lowcmd", "unitree_hg/msg/LowCmd")
    try:
        wait_until(lambda: writer.get_matched_subscriptions(), 15, "the Rust reader")
        node.proc.send_signal(signal.SIGTERM)
        assert node.wait(10) == 0, node.stderr()
        # RustDDS announces an infinite participant lease: only the explicit disposes sent on
        # shutdown can unmatch the reader.
        wait_until(lambda: not writer.get_matched_subscriptions(), 10, "the reader to be unmatched")
    finally:
        node.close()
