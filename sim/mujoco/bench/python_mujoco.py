"""The Python side of `rpl-sim-bench`: the same model and the same motor law with the official
`mujoco` bindings, in the loop a Python deploy script would run. Prints one JSON line."""

import json
import sys
import time

import mujoco
import numpy as np

model_path, dt, steps, episode = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
KP = np.array([100, 100, 100, 200, 20, 20] * 2 + [300] * 3 + [90, 60, 20, 60, 4, 4, 4] * 2, dtype=float)
KD = np.array([2.5, 2.5, 2.5, 5, 0.2, 0.1] * 2 + [5] * 3 + [2, 1, 0.4, 1, 0.2, 0.2, 0.2] * 2, dtype=float)
Q = np.zeros(29)
Q[[0, 6]], Q[[3, 9]], Q[[4, 10]] = -0.1, 0.3, -0.2

m = mujoco.MjModel.from_xml_path(model_path)
m.opt.timestep = dt
d = mujoco.MjData(m)
lo, hi = m.actuator_ctrlrange[6:, 0], m.actuator_ctrlrange[6:, 1]
ctrl = np.zeros(m.nu)


def reset():
    mujoco.mj_resetData(m, d)
    d.qpos[2] = 0.7842021823953048
    d.qpos[7:] = Q
    mujoco.mj_forward(m, d)


reset()
t0 = time.perf_counter()
for k in range(steps):
    if k and k % episode == 0:
        reset()
    ctrl[6:] = np.clip(KP * (Q - d.qpos[7:]) - KD * d.qvel[6:], lo, hi)
    d.ctrl[:] = ctrl
    mujoco.mj_step(m, d)
wall = time.perf_counter() - t0
print(json.dumps({"steps": steps, "wall": wall, "steps_per_s": steps / wall, "mujoco": mujoco.__version__}))
