"""An independent builder of the inputs RPL's released Python deploy feeds its depth student, written
from ../shared/reference/rpl-released-contract.md (not from the Rust code): from recorded
LowStates, locomotion commands and raw depth images it makes `actor_obs_lower_body` [5761] and
`actor_obs_upper_body` [575] for every policy step, so a test can compare them with what the
rpl-policy node fed its model (its `node.dump_inputs`).

What the contract fixes, and this follows:
- §3.1/3.2: groups `actor_obs` (11 terms in sorted order, 115 a frame, 5 frames time-major,
  oldest first, zero fill), `perception_obs` (`cam_depth`, 2 frames, a push every 5 steps from
  the first, held in between), `command_lin_vel_obs` (current vx, vy); `actions` = the previous
  raw network output clipped to +-100; `base_ang_vel` = gyro x 0.25; `command_base_height` = the
  absolute height x 2; `dof_pos` = q - stand pose; `dof_vel` = dq x 0.05; `projected_gravity` =
  quat_rotate_inverse(q_imu, (0, 0, -1)) = v (2w^2 - 1) - 2w (u x v) + 2u (u . v);
  `ref_upper_dof_pos` = the stand arms (zeros) under keyboard/UDP input.
- §7: the stand gate (velocities x command_stand).
- §4.2: depth per camera: cv2.resize to 48 x 27 with INTER_CUBIC, clip [0.1, 2.0],
  (d - 0.1) / 1.9 - 0.5; a one-frame delay (the image server publishes capture k-1 at capture
  k, the first at once); front camera first.
Arithmetic is numpy float64 from the recorded float32 values, cast to float32 at the end, as the
deploy's numpy code does with the SDK's Python floats.

Which depth the policy reads at a step is a property of the transport, not of the contract (the
released sim and policy are asynchronous): in rpl-rs's lockstep the policy at state time t
reads the image server's output for the last capture at or before t (captures every 0.1 s from
0, no latency). `depth_capture_for` says so in one place.
"""

import numpy as np

STAND = np.array([-0.1, 0.0, 0.0, 0.3, -0.2, 0.0, -0.1, 0.0, 0.0, 0.3, -0.2, 0.0] + [0.0] * 17)
NEAR, FAR = 0.1, 2.0
CAPTURE_PERIOD = 0.1


def cv2_resize(img, w, h):
    import cv2
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)


def depth_frame(img, miss=100.0):
    """One camera's 240 x 135 metric depth -> normalised 27 x 48 (float32). A ray that hit
    nothing (+inf, or NaN) reads the renderer's far plane (100 m in the released MuJoCo
    renderer). Not in the contract: the released OpenGL renderer never returns anything closer
    than its 0.02 m near plane; the sim marks such pixels -inf, as a ZED marks too-close ones,
    and they read the near clip."""
    img = np.where(np.isneginf(img), NEAR, np.where(np.isfinite(img), img, miss)).astype(np.float32)
    d = np.clip(cv2_resize(img, 48, 27), NEAR, FAR)
    return ((d - NEAR) / (FAR - NEAR) - 0.5).astype(np.float32)


def projected_gravity(q):
    """holosoma's quat_rotate_inverse(q, (0, 0, -1)) as the contract writes it (IsaacGym's form)."""
    w, u = float(q[0]), np.array(q[1:], dtype=np.float64)
    v = np.array([0.0, 0.0, -1.0])
    a = v * (2.0 * w**2 - 1.0)
    b = np.cross(u, v) * w * 2.0
    c = u * np.dot(u, v) * 2.0
    return a - b + c


def actor_frame(ls, cmd, last_action):
    """The 115-value frame of one LowState under one command."""
    q = np.array([m["q"] for m in ls["motors"][:29]], dtype=np.float64)
    dq = np.array([m["dq"] for m in ls["motors"][:29]], dtype=np.float64)
    gyro = np.array(ls["gyro"], dtype=np.float64)
    s = float(cmd["mode"])  # command_stand: 0 stand, 1 walk
    terms = {
        "actions": np.clip(np.asarray(last_action, dtype=np.float64), -100, 100),
        "base_ang_vel": gyro * 0.25,
        "command_ang_vel": np.array([cmd["yaw_rate"] * s]),
        "command_base_height": np.array([cmd["base_height"] * 2.0]),
        "command_lin_vel": np.array([cmd["vx"] * s, cmd["vy"] * s]),
        "command_stand": np.array([s]),
        "command_waist_dofs": np.array([cmd["waist_yaw"], cmd["waist_roll"], cmd["waist_pitch"]]),
        "dof_pos": q - STAND,
        "dof_vel": dq * 0.05,
        "projected_gravity": projected_gravity(ls["quat"]),
        "ref_upper_dof_pos": STAND[15:29],
    }
    return np.concatenate([terms[k] for k in sorted(terms)]).astype(np.float32)


def depth_capture_for(t):
    """The capture whose image-server output the policy reads at state time t (lockstep)."""
    return int(np.floor(t / CAPTURE_PERIOD + 1e-6))


class Student:
    """The released deploy's observation state across steps."""

    def __init__(self):
        self.actor = [np.zeros(115, np.float32) for _ in range(5)]
        self.depth = [np.zeros(2592, np.float32) for _ in range(2)]
        self.counter = 0

    def step(self, ls, cmd, last_action, served_depth):
        """served_depth: the image server's current [front | back] block (2592)."""
        self.actor = self.actor[1:] + [actor_frame(ls, cmd, last_action)]
        if self.counter % 5 == 0:
            self.depth = self.depth[1:] + [np.asarray(served_depth, np.float32)]
        self.counter += 1
        s = float(cmd["mode"])
        actor = np.concatenate(self.actor)
        lower = np.concatenate([actor, *self.depth, np.array([cmd["vx"] * s, cmd["vy"] * s], np.float32)])
        return lower.astype(np.float32), actor


def served(captures, k):
    """The image server's block at capture k: capture k-1's frames (k = 0: its own), front
    then back. captures: {k: (front_img, back_img)} in metres."""
    src = captures[max(k - 1, 0)]
    return np.concatenate([depth_frame(src[0]).ravel(), depth_frame(src[1]).ravel()])
