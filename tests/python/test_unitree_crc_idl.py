"""Unitree's CRC and IDL from outside: the Rust LowCmd/LowState CRC equals unitree_sdk2py's
(its C library and its pure-Python loop), and the Rust CDR bytes equal CycloneDDS's serialization
of Unitree's own IDL types."""

import json
import random

import numpy as np
import pytest

from conftest import rpl_json_lines, run_rpl
from cyclone_peer import CRC, IMUState_, LowCmd_, LowState_, MotorCmd_, MotorState_

F32 = lambda r, lo=-50.0, hi=50.0: float(np.float32(r.uniform(lo, hi)))  # noqa: E731


def random_lowcmd(r):
    return LowCmd_(
        mode_pr=r.randint(0, 1), mode_machine=r.randint(0, 255),
        motor_cmd=[MotorCmd_(mode=r.randint(0, 255), q=F32(r), dq=F32(r), tau=F32(r), kp=F32(r, 0, 300),
                             kd=F32(r, 0, 10), reserve=r.randint(0, 2**32 - 1)) for _ in range(35)],
        reserve=[r.randint(0, 2**32 - 1) for _ in range(4)], crc=0)


def random_lowstate(r):
    return LowState_(
        version=[r.randint(0, 2**32 - 1) for _ in range(2)], mode_pr=r.randint(0, 1),
        mode_machine=r.randint(0, 255), tick=r.randint(0, 2**32 - 1),
        imu_state=IMUState_(quaternion=[F32(r, -1, 1) for _ in range(4)], gyroscope=[F32(r) for _ in range(3)],
                            accelerometer=[F32(r) for _ in range(3)], rpy=[F32(r, -3, 3) for _ in range(3)],
                            temperature=r.randint(-(2**15), 2**15 - 1)),
        motor_state=[MotorState_(mode=r.randint(0, 255), q=F32(r), dq=F32(r), ddq=F32(r), tau_est=F32(r),
                                 temperature=[r.randint(-(2**15), 2**15 - 1) for _ in range(2)], vol=F32(r, 0, 60),
                                 sensor=[r.randint(0, 2**32 - 1) for _ in range(2)],
                                 motorstate=r.randint(0, 2**32 - 1),
                                 reserve=[r.randint(0, 2**32 - 1) for _ in range(4)]) for _ in range(35)],
        wireless_remote=[r.randint(0, 255) for _ in range(40)],
        reserve=[r.randint(0, 2**32 - 1) for _ in range(4)], crc=0)


def plain(obj):
    from cyclone_peer import to_plain
    return to_plain(obj)


def rust_crc(typename, msgs):
    """CRCs the Rust code stamps (encode --stamp-crc, then decode to read the crc field)."""
    hexes = run_rpl("msg", "encode", typename, "--stamp-crc", stdin="".join(json.dumps(plain(m)) + "\n" for m in msgs))
    return [d["crc"] for d in rpl_json_lines("msg", "decode", typename, stdin=hexes)]


def test_published_crc_test_vectors():
    zero = LowCmd_(mode_pr=0, mode_machine=0, motor_cmd=[MotorCmd_(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0) for _ in range(35)],
                   reserve=[0] * 4, crc=0)
    vec = LowCmd_(mode_pr=0, mode_machine=5, motor_cmd=[
        MotorCmd_(1, 0.25 * i, 0.0, 0.0, 40.0, 1.0, 0) if i < 29 else MotorCmd_(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)
        for i in range(35)], reserve=[0] * 4, crc=0)
    assert CRC().Crc(zero) == 0xFE172F9F
    assert CRC().Crc(vec) == 0x21C4F79E
    assert rust_crc("unitree_hg/msg/LowCmd", [zero, vec]) == [0xFE172F9F, 0x21C4F79E]


@pytest.mark.parametrize("typename,make", [("unitree_hg/msg/LowCmd", random_lowcmd),
                                           ("unitree_hg/msg/LowState", random_lowstate)])
def test_crc_matches_unitree_sdk(typename, make):
    r = random.Random(11)
    msgs = [make(r) for _ in range(40)]
    theirs_c = [CRC().Crc(m) for m in msgs]
    # The SDK's pure-Python loop over the same packed words, as a second independent reference.
    crc = CRC()
    pack = crc._CRC__PackHGLowCmd if typename.endswith("LowCmd") else crc._CRC__PackHGLowState
    theirs_py = [crc._crc_py(pack(m)) for m in msgs]
    assert theirs_c == theirs_py
    assert rust_crc(typename, msgs) == theirs_c


@pytest.mark.parametrize("typename,make", [("unitree_hg/msg/LowCmd", random_lowcmd),
                                           ("unitree_hg/msg/LowState", random_lowstate)])
def test_cdr_matches_unitree_idl_serialization(typename, make):
    r = random.Random(5)
    msgs = [make(r) for _ in range(20)]
    ours = run_rpl("msg", "encode", typename, stdin="".join(json.dumps(plain(m)) + "\n" for m in msgs)).split()
    assert [bytes.fromhex(h) for h in ours] == [m.serialize() for m in msgs]
