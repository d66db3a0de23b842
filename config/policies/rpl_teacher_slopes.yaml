# RPL's height-map teacher for slopes (github.com/amazon-far/RPL: the PPO checkpoint exported by
# rpl_sim2sim/tools/export_teacher_onnx.py as rpl_teacher_slopes_model_74998.onnx), fed as its
# Python sim-to-sim feeds it (../shared/reference/rpl-released-contract.md: inputs §3, height
# scan §5, actions and gains §6). Export the file into $RPL_MODELS (default: models/ in this
# clone; README: "Run RPL's released policies"). The height scan is privileged: the sim
# publishes it (/rpl/sim/height_scan), the robot has none.
runtime:
  dds:
    network: loopback
node:
  outputs:
    - topic: /rpl/action/lower
      joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14]
    - topic: /rpl/action/upper
      joints: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  state_timeout: 0.1       # s: an older state is not acted on
  command_timeout: 0.5     # s without a locomotion command before it decays ...
  command_decay: 1.0       # ... over this long to stance at zero velocity
  perception_timeout:      # s since the newest height scan (or since the first state)
    warn: 0.1              # SCAN_STALE_WARN_S
    stop: 0.5              # SCAN_STALE_STOP_S: then no targets, and damping if the bridge applies them
policy:
  name: rpl_teacher_slopes
  model: "{models}/rpl_teacher_slopes_model_74998.onnx"
  engine: auto             # native where it runs every operator, else tract (logged at start)
  timing:
    control_dt: 0.02       # 50 Hz (rl_rate 50)
    decimation: 4          # LowState ticks per policy step (physics dt 0.005)
  observed_joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  upper_body_joints: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  # _STAND (contract §6.2): the released preset replaces holosoma's stock bent-knee pose.
  default_pos: [-0.1, 0.0, 0.0, 0.3, -0.2, 0.0, -0.1, 0.0, 0.0, 0.3, -0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  joint_limits:   # the MJCF joint ranges (not applied: action.clip_to_limits is off, as released)
    lower: [-2.5307, -0.5236, -2.7576, -0.087267, -0.87267, -0.2618, -2.5307, -2.9671, -2.7576, -0.087267, -0.87267, -0.2618, -2.618, -0.52, -0.52, -3.0892, -1.5882, -2.618, -1.0472, -1.97222, -1.61443, -1.61443, -3.0892, -2.2515, -2.618, -1.0472, -1.97222, -1.61443, -1.61443]
    upper: [2.8798, 2.9671, 2.7576, 2.8798, 0.5236, 0.2618, 2.8798, 0.5236, 2.7576, 2.8798, 0.5236, 0.2618, 2.618, 0.52, 0.52, 2.6704, 2.2515, 2.618, 2.0944, 1.97222, 1.61443, 1.61443, 2.6704, 1.5882, 2.618, 2.0944, 1.97222, 1.61443, 1.61443]
  kp: [100.0, 100.0, 100.0, 150.0, 40.0, 40.0, 100.0, 100.0, 100.0, 150.0, 40.0, 40.0, 200.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0]
  kd: [2.0, 2.0, 2.0, 4.0, 2.0, 2.0, 2.0, 2.0, 2.0, 4.0, 2.0, 2.0, 5.0, 5.0, 5.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
  command:
    gate_by_stand: true    # velocity x command_stand: zero in stance (holosoma's deploy)
    vx: [-1.0, 1.0]        # m/s: training's ranges (the released pad's +-1; its keyboard is unbounded)
    vy: [-1.0, 1.0]
    yaw_rate: [-1.0, 1.0]  # rad/s
  height_scan:             # what height_scan reads from /rpl/sim/height_scan
    size_x: 16             # x = linspace(-0.8, 0.8, 16), rear to front
    size_y: 10             # y = linspace(-0.5, 0.5, 10), right to left (index 10 ix + iy)
  observation_groups:
    actor_obs:             # 115 values a frame, terms in sorted order, 5 frames time-major
      order: sorted
      history: {length: 5, order: oldest_first, fill: zeros, layout: time_major}
      terms:
        - {name: actions, source: last_action}
        - {name: base_ang_vel, source: base_ang_vel, scale: 0.25}
        - {name: command_ang_vel, source: command_ang_vel}
        - {name: command_base_height, source: command_base_height, scale: 2.0}
        - {name: command_lin_vel, source: command_lin_vel}
        - {name: command_stand, source: command_stand}
        - {name: command_waist_dofs, source: command_waist_dofs}
        - {name: dof_pos, source: dof_pos}
        - {name: dof_vel, source: dof_vel, scale: 0.05}
        - {name: projected_gravity, source: gravity_from_quaternion}
        - {name: ref_upper_dof_pos, source: ref_upper_dof_pos}
    perception_obs:        # 160 values: clip(pelvis_z - 0.7 - terrain_z, -0.5, 0.5); no terrain reads +0.5
      terms:
        - {name: height_scan, source: height_scan, offset: -0.7, clip: 0.5}
  inputs:
    - kind: observation
      name: actor_obs_lower_body
      shape: [1, 735]
      groups: [actor_obs, perception_obs]
    - kind: observation
      name: actor_obs_upper_body
      shape: [1, 575]
      groups: [actor_obs]
  action:
    output: action
    joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
    clip: 100.0
    scale: 0.25            # q = 0.25 clip(a, +-100) + default, every joint
    residual_upper: []
    clip_to_limits: false  # as released (the bridge still clips to the URDF limits)
