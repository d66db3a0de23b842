# The upper-body half of RPL's released depth student as its own node (the paper's two policy
# nodes; config/launch/rpl_sim_course_split.yaml): the same model file as rpl_student.yaml,
# computing only the 14 arm actions, action[15:29], from actor_obs_upper_body (the engine plans
# only the upper head, so no depth is needed). Its `actions` term is the whole last action: the
# arms' from itself, the legs' and waist's from the locomotion node's PolicyOutput
# (/rpl/action/raw/rpl_student). Otherwise fed exactly as the released Python sim-to-sim feeds it
# (../shared/reference/rpl-released-contract.md: inputs §3, actions and gains §6, commands §7).
runtime:
  dds:
    network: loopback
node:
  outputs:
    - topic: /rpl/action/upper
      joints: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  peer_action_topic: /rpl/action/raw/rpl_student   # the locomotion node's last action
  state_timeout: 0.1       # s: an older state is not acted on
  command_timeout: 0.5     # s without a locomotion command before it decays ...
  command_decay: 1.0       # ... over this long to stance at zero velocity
policy:
  name: rpl_student_upper
  model: "{models}/rpl_holosoma_model_19999.onnx"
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
  inputs:
    - kind: observation
      name: actor_obs_upper_body
      shape: [1, 575]
      groups: [actor_obs]
  action:
    output: action
    output_elements: [15, 29]   # the upper head's 14 arm actions
    joints: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
    last_action_joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
    clip: 100.0
    scale: 0.25            # q = 0.25 clip(a, +-100) + default
    residual_upper: []
    clip_to_limits: false  # as released (the bridge still clips to the URDF limits)
