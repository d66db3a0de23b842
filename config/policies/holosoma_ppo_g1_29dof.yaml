# holosoma's blind G1 29-DoF locomotion policy (PPO), as holosoma-inference 0.1.3 (PyPI,
# Amazon FAR; the project is Apache-2.0) deploys it: `models/loco/g1_29dof/ppo_g1_29dof.onnx`
# of the package (the file's metadata gives the dof names, kp, kd and command ranges used here),
# the observation `loco_g1_29dof` (config_values/observation.py: 100 values, terms in sorted
# order, no history), the task `locomotion` (50 Hz, action scale 0.25, gait period 1 s) and the
# robot `g1_29dof` (its stock bent-knee default pose). The file is found at
# `{holosoma}` = $RPL_HOLOSOMA (the setup points it at the package in its venv), else
# `{models}/holosoma`.
runtime:
  dds:
    network: loopback
node:
  state_topic: /rpl/state
  locomotion_topic: /rpl/cmd/locomotion
  upper_body_topic: /rpl/cmd/upper_body
  outputs:
    - topic: /rpl/action/lower
      joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14]
    - topic: /rpl/action/upper
      joints: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  state_timeout: 0.1       # s: an older state is not acted on
  command_timeout: 0.5     # s without a locomotion command before it decays ...
  command_decay: 1.0       # ... over this long to stance at zero velocity
policy:
  name: holosoma_ppo_g1_29dof
  model: "{holosoma}/ppo_g1_29dof.onnx"
  engine: auto
  timing:
    control_dt: 0.02       # rl_rate 50
    decimation: 4          # LowState ticks per policy step (physics dt 0.005)
  observed_joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  upper_body_joints: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  # robot g1_29dof's default_dof_angles: legs -0.312/0.669/-0.363, arms 0.2, +-0.2, 0, 0.6.
  default_pos: [-0.312, 0.0, 0.0, 0.669, -0.363, 0.0, -0.312, 0.0, 0.0, 0.669, -0.363, 0.0, 0.0, 0.0, 0.0, 0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0, 0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0]
  joint_limits:   # the MJCF joint ranges (not applied: action.clip_to_limits is off, as holosoma deploys; the bridge clips to the URDF limits)
    lower: [-2.5307, -0.5236, -2.7576, -0.087267, -0.87267, -0.2618, -2.5307, -2.9671, -2.7576, -0.087267, -0.87267, -0.2618, -2.618, -0.52, -0.52, -3.0892, -1.5882, -2.618, -1.0472, -1.97222, -1.61443, -1.61443, -3.0892, -2.2515, -2.618, -1.0472, -1.97222, -1.61443, -1.61443]
    upper: [2.8798, 2.9671, 2.7576, 2.8798, 0.5236, 0.2618, 2.8798, 0.5236, 2.7576, 2.8798, 0.5236, 0.2618, 2.618, 0.52, 0.52, 2.6704, 2.2515, 2.618, 2.0944, 1.97222, 1.61443, 1.61443, 2.6704, 1.5882, 2.618, 2.0944, 1.97222, 1.61443, 1.61443]
  kp: [40.179238471, 99.098427777, 40.179238471, 99.098427777, 28.501246196, 28.501246196, 40.179238471, 99.098427777, 40.179238471, 99.098427777, 28.501246196, 28.501246196, 40.179238471, 28.501246196, 28.501246196, 14.250623098, 14.250623098, 14.250623098, 14.250623098, 14.250623098, 16.778327481, 16.778327481, 14.250623098, 14.250623098, 14.250623098, 14.250623098, 14.250623098, 16.778327481, 16.778327481]
  kd: [2.557889765, 6.308801854, 2.557889765, 6.308801854, 1.814445687, 1.814445687, 2.557889765, 6.308801854, 2.557889765, 6.308801854, 1.814445687, 1.814445687, 2.557889765, 1.814445687, 1.814445687, 0.907222843, 0.907222843, 0.907222843, 0.907222843, 0.907222843, 1.068141502, 1.068141502, 0.907222843, 0.907222843, 0.907222843, 0.907222843, 0.907222843, 1.068141502, 1.068141502]
  command:
    gate_by_stand: true    # velocity x stand_command (LocomotionPolicy._apply_velocity)
    vx: [-1.0, 1.0]        # the file's command_ranges
    vy: [-1.0, 1.0]
    yaw_rate: [-1.0, 1.0]
  foot_phase:
    period: 1.0            # gait_period; phases (0, pi), held at pi while the command is still
  inputs:
    - kind: observation
      name: actor_obs
      shape: [1, 100]
      order: sorted        # holosoma concatenates a group's terms in sorted name order
      terms:
        - {name: actions, source: last_action}
        - {name: base_ang_vel, source: base_ang_vel, scale: 0.25}
        - {name: command_ang_vel, source: command_ang_vel}
        - {name: command_lin_vel, source: command_lin_vel}
        - {name: cos_phase, source: cos_foot_phase}
        - {name: dof_pos, source: dof_pos}
        - {name: dof_vel, source: dof_vel, scale: 0.05}
        - {name: projected_gravity, source: gravity_from_quaternion}
        - {name: sin_phase, source: sin_foot_phase}
  action:
    output: action
    joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
    clip: 100.0
    scale: 0.25            # q = 0.25 clip(a, +-100) + default, every joint
    residual_upper: []
    clip_to_limits: false
