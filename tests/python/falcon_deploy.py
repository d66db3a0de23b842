"""An independent FALCON 29-DoF deploy loop, written from policies/falcon_g1_29dof/SPEC.md with the
Python mujoco bindings and onnxruntime (no Rust code involved), driven by an rpl-rs scenario file.
It is what the original deploy logic does for any command sequence, so the whole Rust stack can be
checked against it on scenarios the shared reference rollouts do not cover.

The robot interface is float32 (LowState and LowCmd carry float32 fields), so the loop reads the
state and writes targets and gains through float32, as a deploy script on the robot does.
"""

import math
from pathlib import Path

import mujoco
import numpy as np
import onnxruntime
import yaml

JOINTS = [
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
    "left_ankle_pitch_joint", "left_ankle_roll_joint", "right_hip_pitch_joint", "right_hip_roll_joint",
    "right_hip_yaw_joint", "right_knee_joint", "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint", "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint", "left_shoulder_yaw_joint", "left_elbow_joint", "left_wrist_roll_joint",
    "left_wrist_pitch_joint", "left_wrist_yaw_joint", "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint", "right_shoulder_yaw_joint", "right_elbow_joint", "right_wrist_roll_joint",
    "right_wrist_pitch_joint", "right_wrist_yaw_joint",
]
DEFAULT = np.zeros(29)
DEFAULT[[0, 6]] = -0.1
DEFAULT[[3, 9]] = 0.3
DEFAULT[[4, 10]] = -0.2
KP = np.array([100, 100, 100, 200, 20, 20] * 2 + [300] * 3 + [90, 60, 20, 60, 4, 4, 4] * 2, dtype=float)
KD = np.array([2.5, 2.5, 2.5, 5, 0.2, 0.1] * 2 + [5] * 3 + [2, 1, 0.4, 1, 0.2, 0.2, 0.2] * 2, dtype=float)
TAU_MAX = np.array([88, 88, 88, 139, 50, 50] * 2 + [88, 50, 50] + [25, 25, 25, 25, 25, 5, 5] * 2, dtype=float)
DT, DECIMATION, INIT_Z = 0.005, 4, 0.7842021823953048


class Scenario:
    """The scenario file format of config/scenarios/ (segments; joint motion
    offset + a sin(2 pi f t) + b (1 - cos(2 pi f t)) / 2 from the segment's start)."""

    def __init__(self, path):
        s = yaml.safe_load(Path(path).read_text())["scenario"]
        self.segments = s["segments"]
        self.duration = sum(seg["duration"] for seg in self.segments)

    def at(self, t):
        start = 0.0
        for seg in self.segments:
            if t < start + seg["duration"]:
                break
            start += seg["duration"]
        else:
            seg = self.segments[-1]
            start -= seg["duration"]
        local = max(t - start, 0.0)
        upper = np.zeros(14)
        for name, m in seg.get("upper_body", {}).items():
            j = int(name) if name.isdigit() else JOINTS.index(name)
            phi = 2 * math.pi * m.get("f", 0.0) * local
            upper[j - 15] = m.get("offset", 0.0) + m.get("a", 0.0) * math.sin(phi) + m.get("b", 0.0) * (1 - math.cos(phi)) / 2
        f32 = lambda x: float(np.float32(x))
        return {
            "stand": 1.0 if seg.get("gait", "stance") == "walk" else 0.0,
            "vx": f32(seg.get("vx", 0.0)), "vy": f32(seg.get("vy", 0.0)), "wz": f32(seg.get("yaw_rate", 0.0)),
            "height": f32(seg.get("base_height", 0.75)),
            "waist": [f32(w) for w in seg.get("waist", [0.0, 0.0, 0.0])],
            "upper": upper.astype(np.float32).astype(float),
        }


def gravity_in_body(q):
    w, x, y, z = q
    # R^T (0, 0, -1) for the rotation of unit quaternion (w, x, y, z).
    return np.array([-2 * (x * z - w * y), -2 * (y * z + w * x), -(1 - 2 * (x * x + y * y))])


def run(assets, scenario_path, duration=None):
    """Runs the scenario; returns rows (t, base xyz, quat wxyz, 29 q) at each control step and the
    state at the end, like rpl-launch's trajectory.csv."""
    scenario = Scenario(scenario_path)
    duration = scenario.duration if duration is None else duration
    m = mujoco.MjModel.from_xml_path(str(Path(assets) / "robots/g1_29dof_falcon/scene_g1_29dof_freebase.xml"))
    m.opt.timestep = DT
    d = mujoco.MjData(m)
    qadr = [m.jnt_qposadr[m.joint(n).id] for n in JOINTS]
    vadr = [m.jnt_dofadr[m.joint(n).id] for n in JOINTS]
    act = [next(a for a in range(m.nu) if m.actuator_trnid[a, 0] == m.joint(n).id) for n in JOINTS]
    lo = np.array([m.jnt_range[m.joint(n).id, 0] for n in JOINTS])
    hi = np.array([m.jnt_range[m.joint(n).id, 1] for n in JOINTS])
    d.qpos[:3] = [0, 0, INIT_Z]
    d.qpos[3:7] = [1, 0, 0, 0]
    d.qpos[qadr] = DEFAULT
    mujoco.mj_forward(m, d)
    sess = onnxruntime.InferenceSession(str(Path(assets) / "policies/falcon_g1_29dof/policy.onnx"))
    history = np.zeros((5, 115), dtype=np.float32)
    last_action = np.zeros(29, dtype=np.float32)
    target = np.zeros(29, dtype=np.float32)
    kp = np.zeros(29, dtype=np.float32)
    kd = np.zeros(29, dtype=np.float32)
    rows = []
    steps = int(round(duration / DT))
    for k in range(steps + 1):
        if k % DECIMATION == 0:
            t = k * DT
            rows.append([t, *d.qpos[:7], *d.qpos[qadr]])
            if k == steps:
                break
            # The robot's state as LowState carries it (float32).
            q = d.qpos[qadr].astype(np.float32).astype(float)
            dq = d.qvel[vadr].astype(np.float32).astype(float)
            quat = d.qpos[3:7].astype(np.float32).astype(float)
            gyro = d.qvel[3:6].astype(np.float32).astype(float)
            c = scenario.at(t)
            frame = np.concatenate([
                last_action, gyro * 0.25, [c["wz"]], [c["height"] * 2.0], [c["vx"], c["vy"]], [c["stand"]],
                c["waist"], q - DEFAULT, dq * 0.05, gravity_in_body(quat), c["upper"],
            ]).astype(np.float32)
            history = np.concatenate([history[1:], frame[None]])
            out = sess.run(["action"], {"actor_obs": history.reshape(1, -1)})[0][0]
            a = np.clip(out, -100, 100).astype(np.float32)
            last_action = a
            tgt = 0.25 * a.astype(float) + DEFAULT
            tgt[15:] += c["upper"] - DEFAULT[15:]
            target = np.clip(tgt, lo, hi).astype(np.float32)
            kp, kd = KP.astype(np.float32), KD.astype(np.float32)
        if k == steps:
            break
        qf, dqf = d.qpos[qadr], d.qvel[vadr]
        tau = kp.astype(float) * (target.astype(float) - qf) + kd.astype(float) * (0.0 - dqf)
        d.ctrl[act] = np.clip(tau, -TAU_MAX, TAU_MAX)
        mujoco.mj_step(m, d)
    return np.array(rows)
