"""The Rust messages serialize to the same CDR bytes as an independent implementation: rosbags'
typesys + serde, built from ROS 2 Jazzy's definitions (standard types) and the project's .msg
files (unitree_hg, rpl_msgs). Both directions: Rust encode == rosbags encode, and Rust decodes
rosbags' bytes back to the same values."""

import json

import pytest
from rosbags.typesys import get_types_from_msg

from conftest import MSGS, rpl_json_lines, run_rpl
from rosbags_store import Values, make_store

STORE = make_store()
CASES_PER_TYPE = 24


def test_every_rust_type_is_a_known_ros_type(rpl_types):
    assert len(rpl_types) >= 30
    missing = [t for t in rpl_types if t not in STORE.fielddefs]
    assert not missing, f"not in ROS 2 Jazzy nor in the project's .msg files: {missing}"


def test_standard_definitions_match_ros2_jazzy(rpl_types):
    """msgs/defs holds the standard definitions the Rust code embeds (for recorder schemas);
    they must describe exactly the fields ROS 2 itself defines."""
    checked = 0
    for t in rpl_types:
        pkg, _, name = t.split("/")
        path = MSGS / "defs" / pkg / "msg" / f"{name}.msg"
        if not path.exists():
            continue
        ours = get_types_from_msg(path.read_text(), t)[t]
        assert ours[1] == STORE.fielddefs[t][1], t
        checked += 1
    assert checked >= 20


def cases(typename):
    values = Values(STORE, seed=hash(typename) % 10_000)
    out = [values.message(typename, empty=True)]
    out += [values.message(typename) for _ in range(CASES_PER_TYPE)]
    return values, out


@pytest.mark.parametrize("typename", sorted(make_store().fielddefs.keys() & set(
    run_rpl("msg", "list").split())))
def test_cdr_bytes_match_rosbags(typename):
    values, msgs = cases(typename)
    theirs = [STORE.serialize_cdr(values.to_ros(typename, m), typename).tobytes() for m in msgs]

    # Rust encode == rosbags encode.
    stdin = "".join(json.dumps(m) + "\n" for m in msgs)
    ours = [bytes.fromhex(h) for h in run_rpl("msg", "encode", typename, stdin=stdin).split()]
    assert len(ours) == len(msgs)
    for i, (a, b) in enumerate(zip(ours, theirs)):
        assert a == b, f"{typename} case {i}: {json.dumps(msgs[i])[:300]}\nrust    {a.hex()}\nrosbags {b.hex()}"

    # Rust decodes rosbags' bytes to values rosbags re-encodes identically.
    decoded = rpl_json_lines("msg", "decode", typename, stdin="".join(b.hex() + "\n" for b in theirs))
    assert len(decoded) == len(msgs)
    for i, (d, b) in enumerate(zip(decoded, theirs)):
        again = STORE.serialize_cdr(values.to_ros(typename, d), typename).tobytes()
        assert again == b, f"{typename} case {i}: decoded {json.dumps(d)[:300]}"


def test_large_depth_image_matches():
    """A ZED-sized 32FC1 depth image (240 x 135 floats) as the depth driver sends it."""
    import numpy as np

    t = "sensor_msgs/msg/Image"
    rng = np.random.default_rng(7)
    data = rng.uniform(0.2, 10.0, size=(135, 240)).astype("<f4").tobytes()
    m = {
        "header": {"stamp": {"sec": 12, "nanosec": 345}, "frame_id": "front_left_camera_optical_frame"},
        "height": 135, "width": 240, "encoding": "32FC1", "is_bigendian": 0, "step": 960,
        "data": list(data),
    }
    theirs = STORE.serialize_cdr(Values(STORE, 0).to_ros(t, m), t).tobytes()
    ours = bytes.fromhex(run_rpl("msg", "encode", t, stdin=json.dumps(m) + "\n").strip())
    assert ours == theirs
    assert len(ours) > 129_600
