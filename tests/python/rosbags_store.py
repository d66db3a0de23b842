"""A rosbags typestore holding the independent truth for every rpl-rs message type: ROS 2
Jazzy's own definitions for the standard types (shipped with rosbags), and the project's .msg
files for unitree_hg and rpl_msgs."""

import random

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.interfaces import Nodetype

from conftest import MSGS

NUMPY = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}
INT_RANGE = {
    "byte": (0, 255), "char": (0, 255), "int8": (-128, 127), "uint8": (0, 255),
    "int16": (-(2**15), 2**15 - 1), "uint16": (0, 2**16 - 1), "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1), "int64": (-(2**63), 2**63 - 1), "uint64": (0, 2**64 - 1),
}


def project_msg_types(packages=("unitree_hg", "rpl_msgs"), root=MSGS / "ros2") -> dict:
    types = {}
    for pkg in packages:
        for f in sorted((root / pkg / "msg").glob("*.msg")):
            types.update(get_types_from_msg(f.read_text(), f"{pkg}/msg/{f.stem}"))
    return types


def make_store():
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(project_msg_types())
    return store


class Values:
    """Random message values as plain JSON-able Python (what `rpl msg encode` reads), and their
    conversion to rosbags objects."""

    def __init__(self, store, seed: int):
        self.store = store
        self.rng = random.Random(seed)

    def message(self, typename: str, empty: bool = False) -> dict:
        _, fields = self.store.fielddefs[typename]
        return {name: self.field(desc, empty) for name, desc in fields}

    def field(self, desc, empty):
        kind, d = desc
        if kind == Nodetype.BASE:
            return self.base(d[0], empty)
        if kind == Nodetype.NAME:
            return self.message(d, empty)
        if kind == Nodetype.ARRAY:
            sub, n = d
            return [self.field(sub, empty) for _ in range(n)]
        if kind == Nodetype.SEQUENCE:
            sub, _ = d
            if empty:
                n = 0
            elif sub[0] == Nodetype.BASE and sub[1][0] in ("uint8", "float32"):
                n = self.rng.choice([0, 1, 3, 17, 64])
            else:
                n = self.rng.choice([0, 1, 2, 5])
            return [self.field(sub, empty) for _ in range(n)]
        raise ValueError(f"unknown node type {kind}")

    def base(self, t: str, empty: bool):
        r = self.rng
        if t == "bool":
            return False if empty else r.random() < 0.5
        if t in INT_RANGE:
            if empty:
                return 0
            lo, hi = INT_RANGE[t]
            return r.choice([lo, hi, r.randint(lo, hi), r.randint(lo, hi)])
        if t == "float32":
            if empty:
                return 0.0
            v = r.choice([0.0, -0.0, 1.0, -2.5, r.uniform(-1e4, 1e4), r.uniform(-1, 1) * 1e-30])
            return float(np.float32(v))
        if t == "float64":
            if empty:
                return 0.0
            return r.choice([0.0, -0.0, 3.141592653589793, r.uniform(-1e9, 1e9), r.uniform(-1, 1) * 1e-300])
        if t == "string":
            if empty:
                return ""
            n = r.choice([0, 1, 2, 3, 4, 7, 12])
            return "".join(r.choice("abcXYZ_/09 é→") for _ in range(n))
        raise ValueError(f"unknown base type {t}")

    def to_ros(self, typename: str, value: dict):
        _, fields = self.store.fielddefs[typename]
        cls = self.store.types[typename]
        return cls(**{name: self.conv(desc, value[name]) for name, desc in fields})

    def conv(self, desc, v):
        kind, d = desc
        if kind == Nodetype.BASE:
            return v
        if kind == Nodetype.NAME:
            return self.to_ros(d, v)
        sub = d[0]
        if sub[0] == Nodetype.BASE and sub[1][0] != "string":
            return np.array(v, dtype=NUMPY[sub[1][0]])
        return [self.conv(sub, x) for x in v]
