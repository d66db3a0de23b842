"""The perception path from outside, on DDS: the sim's depth cameras publish like the ZED ROS 2
wrapper (sensor_msgs/Image 32FC1 in metres with the ZED's invalid-pixel conventions, camera_info
with the intrinsics) at 10 Hz of sim time, and rpl-depth-preprocess stacks front and rear into
/rpl/perception for a policy; an independent reader (mcap + mcap-ros2-support) decodes them from
the run's recording.
"""

import subprocess
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import REPO, bin_dir, next_domain, recorder, running, wait_recorded
from test_launch import launch


@pytest.fixture(scope="module")
def depth_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("depth") / "stand"
    code, summary, out = launch(run_dir, "--profile", "falcon_sim_depth", "--scenario", "falcon_stand",
                                "--duration", "2")
    assert code == 0, out[-4000:]
    return run_dir, summary, read(run_dir / "recording.mcap")


def read(path):
    msgs = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append(decoded)
    return msgs


def stamp(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def test_the_sim_publishes_zed_like_depth_at_10_hz_of_sim_time(depth_run):
    _, summary, msgs = depth_run
    for cam in ("front", "rear"):
        images = msgs[f"/{cam}/zed_node/depth/depth_registered"]
        infos = msgs[f"/{cam}/zed_node/depth/camera_info"]
        assert 15 <= len(images) <= 21, len(images)  # 2 s at 10 Hz (the recorder finds them late)
        stamps = [stamp(i.header) for i in images]
        assert np.allclose(np.diff(stamps), 0.1, atol=1e-6), stamps
        img = images[-1]
        assert (img.width, img.height, img.encoding, img.is_bigendian, img.step) == (240, 135, "32FC1", 0, 960)
        d = np.frombuffer(bytes(img.data), dtype="<f4").reshape(135, 240)
        valid = np.isfinite(d)
        assert np.isnan(d).mean() == pytest.approx(0.05 * (d != np.inf).mean(), abs=0.01), "dropout"
        assert valid.mean() > 0.3 and (d[valid] >= 0.3).all() and (d[valid] <= 20.0).all()
        info = infos[-1]
        k = np.array(info.k).reshape(3, 3)
        assert (info.width, info.height) == (240, 135)
        assert k[0, 0] == pytest.approx(120 / np.tan(np.radians(50.5)))
        # A centred camera: camera_info counts pixel centres from 0 (ROS, OpenCV), so the middle
        # of 240 x 135 pixels is (119.5, 67).
        assert (k[0, 2], k[1, 2]) == (119.5, 67.0)
        assert img.header.frame_id == info.header.frame_id == f"{cam}_left_camera_optical_frame"


def test_preprocessing_stacks_front_and_rear_for_the_policy(depth_run):
    _, _, msgs = depth_run
    obs = msgs["/rpl/perception"]
    assert len(obs) >= 10
    o = obs[-1]
    assert list(o.camera_names) == ["front", "rear"]
    assert (o.width, o.height, o.near, o.far) == (48, 27, pytest.approx(0.3), pytest.approx(3.0))
    data = np.array(o.data, dtype=np.float32).reshape(2, 27, 48)
    assert np.isfinite(data).all() and (data >= 0.3 - 1e-6).all() and (data <= 3.0 + 1e-6).all()
    # Standing still: zero velocity, so DFSV weighs both cameras the same, and low.
    assert o.dfsv_scales[0] == pytest.approx(o.dfsv_scales[1]) and o.dfsv_scales[0] < 0.5
    # Each observation pairs one front and one rear frame; the header is the newer capture.
    src = [s.sec + s.nanosec * 1e-9 for s in o.source_stamps]
    assert stamp(o.header) == pytest.approx(max(src)) and abs(src[0] - src[1]) < 0.11


def test_a_recording_replayed_through_the_driver_is_relayed_with_its_stamps(depth_run, tmp_path):
    """`rpl-mcap play` of the run's camera topics (what a ZED with the ROS 2 wrapper publishes)
    into rpl-depth-driver: every frame comes out on /rpl/depth/<camera> with its capture stamp,
    and every camera_info on /rpl/depth/<camera>/camera_info."""
    run_dir, _, msgs = depth_run
    net = ["--domain-id", str(next_domain()), "--network", "loopback"]
    with running(tmp_path, {
        "recorder": recorder(tmp_path, "relayed", [
            *[(f"/rpl/depth/{cam}", "sensor_msgs/msg/Image", "sensor") for cam in ("front", "rear")],
            *[(f"/rpl/depth/{cam}/camera_info", "sensor_msgs/msg/CameraInfo", "sensor") for cam in ("front", "rear")],
        ], net),
        "driver": ([bin_dir() / "rpl-depth-driver", "--config", REPO / "config/depth/driver_front_rear.yaml", *net],
                   "depth driver running"),
    }):
        time.sleep(1.0)  # the recorder's readers match the driver's writers
        play = subprocess.run([str(bin_dir() / "rpl-mcap"), "play", str(run_dir / "recording.mcap"),
                               *[a for cam in ("front", "rear") for kind in ("depth_registered", "camera_info")
                                 for a in ("--topic", f"/{cam}/zed_node/depth/{kind}")], "--rate", "1",
                               "--wait-for-readers", "60", *net], capture_output=True, text=True, timeout=120)
        assert play.returncode == 0, play.stdout + play.stderr
        # The last frames reach the recorder.
        wait_recorded(tmp_path / "relayed.mcap", {
            f"/rpl/depth/{cam}{kind}": len(msgs[f"/{cam}/zed_node/depth/{src}"])
            for cam in ("front", "rear") for kind, src in (("", "depth_registered"), ("/camera_info", "camera_info"))
        })
    relayed = read(tmp_path / "relayed.mcap")
    for cam in ("front", "rear"):
        sent = [stamp(i.header) for i in msgs[f"/{cam}/zed_node/depth/depth_registered"]]
        got = [stamp(i.header) for i in relayed.get(f"/rpl/depth/{cam}", [])]
        assert got == sent, (cam, len(got), len(sent))
        last = relayed[f"/rpl/depth/{cam}"][-1]
        assert bytes(last.data) == bytes(msgs[f"/{cam}/zed_node/depth/depth_registered"][-1].data)
        infos = msgs[f"/{cam}/zed_node/depth/camera_info"]
        got = relayed.get(f"/rpl/depth/{cam}/camera_info", [])
        assert [stamp(i.header) for i in got] == [stamp(i.header) for i in infos], (cam, len(got), len(infos))
        assert list(got[-1].k) == list(infos[-1].k) and got[-1].header.frame_id == infos[-1].header.frame_id


def test_zed_sdk_cameras_need_the_sdk_build_and_well_formed_sources(tmp_path):
    """A `zed:` camera in a build without the SDK backend stops the driver with an error naming
    the camera and the feature to build; a camera with both or neither of `input` and `zed` is a
    config error naming it."""
    net = ["--domain-id", str(next_domain()), "--network", "loopback"]
    driver = str(bin_dir() / "rpl-depth-driver")
    r = subprocess.run([driver, "--config", str(REPO / "config/depth/driver_zed_sdk.yaml"), *net],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    assert "`front`" in r.stderr and "--features zed-sdk" in r.stderr, r.stderr
    for cam, want in [("{name: front, output: /rpl/depth/front, input: /x, zed: {device: 0}}", "cameras[0]"),
                      ("{name: front, output: /rpl/depth/front}", "cameras[0]"),
                      ("{name: front, output: /rpl/depth/front, zed: {device: 0, fps: 500}}", "cameras[0].zed.fps")]:
        cfg = tmp_path / "driver.yaml"
        cfg.write_text(f"driver:\n  cameras:\n    - {cam}\n")
        r = subprocess.run([driver, "--config", str(cfg), *net], capture_output=True, text=True, timeout=60)
        assert r.returncode != 0 and f"key `driver.{want}`:" in r.stderr, r.stderr
