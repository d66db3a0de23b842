# An example perceptive policy: the transformer student fixture (nodes/policy/fixtures, random
# weights, the paper's shape) with front and rear depth, DFSV scales and FALCON's proprioception.
# Shows how a perceptive model is described; its actions are meaningless.
runtime:
  dds:
    network: loopback
node:
  state_topic: /rpl/state
  locomotion_topic: /rpl/cmd/locomotion
  upper_body_topic: /rpl/cmd/upper_body
  perception_topic: /rpl/perception
  outputs:
    - topic: /rpl/action/lower
      joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14]
    - topic: /rpl/action/upper
      joints: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  state_timeout: 0.1       # s: an older state is not acted on
  command_timeout: 0.5     # s without a locomotion command before it decays ...
  command_decay: 1.0       # ... over this long to stance at zero velocity
policy:
  name: student_depth_example
  model: "../../nodes/policy/fixtures/student_depth.onnx"
  engine: native           # rpl-rs's own executor (see docs/ARCHITECTURE.md: Engine); or tract
  timing:
    control_dt: 0.02
    decimation: 4          # LowState ticks per policy step (physics dt 0.005)
  observed_joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  upper_body_joints: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  default_pos: [-0.1, 0.0, 0.0, 0.3, -0.2, 0.0, -0.1, 0.0, 0.0, 0.3, -0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  joint_limits:   # the MJCF joint ranges (policies/falcon_g1_29dof/SPEC.md: target clip)
    lower: [-2.5307, -0.5236, -2.7576, -0.087267, -0.87267, -0.2618, -2.5307, -2.9671, -2.7576, -0.087267, -0.87267, -0.2618, -2.618, -0.52, -0.52, -3.0892, -1.5882, -2.618, -1.0472, -1.97222, -1.61443, -1.61443, -3.0892, -2.2515, -2.618, -1.0472, -1.97222, -1.61443, -1.61443]
    upper: [2.8798, 2.9671, 2.7576, 2.8798, 0.5236, 0.2618, 2.8798, 0.5236, 2.7576, 2.8798, 0.5236, 0.2618, 2.618, 0.52, 0.52, 2.6704, 2.2515, 2.618, 2.0944, 1.97222, 1.61443, 1.61443, 2.6704, 1.5882, 2.618, 2.0944, 1.97222, 1.61443, 1.61443]
  kp: [100.0, 100.0, 100.0, 200.0, 20.0, 20.0, 100.0, 100.0, 100.0, 200.0, 20.0, 20.0, 300.0, 300.0, 300.0, 90.0, 60.0, 20.0, 60.0, 4.0, 4.0, 4.0, 90.0, 60.0, 20.0, 60.0, 4.0, 4.0, 4.0]
  kd: [2.5, 2.5, 2.5, 5.0, 0.2, 0.1, 2.5, 2.5, 2.5, 5.0, 0.2, 0.1, 5.0, 5.0, 5.0, 2.0, 1.0, 0.4, 1.0, 0.2, 0.2, 0.2, 2.0, 1.0, 0.4, 1.0, 0.2, 0.2, 0.2]
  inputs:
    - {kind: depth, name: depth, shape: [1, 2, 27, 48]}   # /rpl/perception data, [camera][row][col]
    - {kind: dfsv, name: dfsv, shape: [1, 2]}             # /rpl/perception dfsv_scales
    - kind: observation
      name: proprio
      shape: [1, 575]
      order: sorted        # FALCON concatenates terms in ASCII-sorted name order
      history: {length: 5, order: oldest_first, fill: zeros}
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
        - {name: projected_gravity, source: projected_gravity}
        - {name: ref_upper_dof_pos, source: ref_upper_dof_pos}
  action:
    output: action
    joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
    clip: 100.0
    scale: 0.25
    residual_upper: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
    clip_to_limits: true
