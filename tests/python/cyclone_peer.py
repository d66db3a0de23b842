"""An independent DDS peer: Eclipse CycloneDDS (Python binding) with Unitree's own unitree_hg IDL
types and CRC (unitree_sdk2py), plus IDL twins of a few rpl_msgs types written here from the .msg
definitions. Discovery is unicast on 127.0.0.1 (this machine's `lo` has no multicast)."""

import os
import tempfile
from dataclasses import dataclass

CYCLONE_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface name="lo"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>40</MaxAutoParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
"""


def configure():
    """Points CycloneDDS at a loopback-only unicast config; call before creating a participant."""
    path = os.path.join(tempfile.gettempdir(), f"rpl-cyclone-{os.getpid()}.xml")
    with open(path, "w") as f:
        f.write(CYCLONE_XML)
    os.environ["CYCLONEDDS_URI"] = f"file://{path}"


configure()

import cyclonedds.idl as idl  # noqa: E402
import cyclonedds.idl.annotations as annotate  # noqa: E402
import cyclonedds.idl.types as types  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402,F401
from cyclonedds.pub import DataWriter  # noqa: E402,F401
from cyclonedds.sub import DataReader  # noqa: E402,F401
from cyclonedds.topic import Topic  # noqa: E402,F401
from unitree_sdk2py.idl.unitree_hg.msg.dds_ import (  # noqa: E402,F401
    IMUState_, LowCmd_, LowState_, MotorCmd_, MotorState_,
)
from unitree_sdk2py.utils.crc import CRC  # noqa: E402,F401


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Time_(idl.IdlStruct, typename="builtin_interfaces.msg.dds_.Time_"):
    sec: types.int32
    nanosec: types.uint32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Header_(idl.IdlStruct, typename="std_msgs.msg.dds_.Header_"):
    stamp: Time_
    frame_id: str


@dataclass
@annotate.final
@annotate.autoid("sequential")
class LocomotionCommand_(idl.IdlStruct, typename="rpl_msgs.msg.dds_.LocomotionCommand_"):
    header: Header_
    mode: types.uint8
    vx: types.float32
    vy: types.float32
    yaw_rate: types.float32
    base_height: types.float32
    waist_yaw: types.float32
    waist_roll: types.float32
    waist_pitch: types.float32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class JointTargets_(idl.IdlStruct, typename="rpl_msgs.msg.dds_.JointTargets_"):
    header: Header_
    state_stamp: Time_
    state_tick: types.uint32
    source: str
    joint_indices: types.sequence[types.uint8]
    q: types.sequence[types.float32]
    kp: types.sequence[types.float32]
    kd: types.sequence[types.float32]


def to_plain(obj):
    """An IDL value as plain Python (dicts, lists, numbers), the shape `rpl` prints."""
    if hasattr(obj, "__dataclass_fields__"):
        return {k: to_plain(getattr(obj, k)) for k in obj.__dataclass_fields__}
    if isinstance(obj, (list, tuple)):
        return [to_plain(x) for x in obj]
    return obj


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Point_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Point_"):
    x: types.float64
    y: types.float64
    z: types.float64


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Quaternion_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Quaternion_"):
    x: types.float64
    y: types.float64
    z: types.float64
    w: types.float64


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Vector3_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Vector3_"):
    x: types.float64
    y: types.float64
    z: types.float64


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Pose_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Pose_"):
    position: Point_
    orientation: Quaternion_


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Twist_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Twist_"):
    linear: Vector3_
    angular: Vector3_


@dataclass
@annotate.final
@annotate.autoid("sequential")
class PoseWithCovariance_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.PoseWithCovariance_"):
    pose: Pose_
    covariance: types.array[types.float64, 36]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class TwistWithCovariance_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.TwistWithCovariance_"):
    twist: Twist_
    covariance: types.array[types.float64, 36]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Odometry_(idl.IdlStruct, typename="nav_msgs.msg.dds_.Odometry_"):
    header: Header_
    child_frame_id: str
    pose: PoseWithCovariance_
    twist: TwistWithCovariance_


@dataclass
@annotate.final
@annotate.autoid("sequential")
class BridgeStatus_(idl.IdlStruct, typename="rpl_msgs.msg.dds_.BridgeStatus_"):
    header: Header_
    state: types.uint8
    reason: str
    time_in_state: types.float64
    faults: types.uint32
    lowstate_received: types.uint64
    lowstate_rejected: types.uint64
    targets_received: types.uint64
    targets_rejected: types.uint64
    lowcmd_sent: types.uint64
    target_age: types.float64


@dataclass
@annotate.final
@annotate.autoid("sequential")
class BridgeRequest_(idl.IdlStruct, typename="rpl_msgs.msg.dds_.BridgeRequest_"):
    header: Header_
    request: types.uint8
    reason: str


STATE_ZERO_TORQUE, STATE_RAMP, STATE_HOLD, STATE_ACTIVE, STATE_DAMPING = range(5)
FAULT_STATE_STALE, FAULT_TARGETS_STALE, FAULT_TILT, FAULT_ESTOP, FAULT_BAD_INPUT = 1, 2, 4, 8, 16
