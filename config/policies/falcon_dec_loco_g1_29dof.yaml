# FALCON decoupled locomotion policy (lower body 0..14), G1 29 DoF
# (policies/falcon_dec_loco_g1_29dof/SPEC.md). The arms follow the upper-body reference.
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
  name: falcon_dec_loco_g1_29dof
  model: "{assets}/policies/falcon_dec_loco_g1_29dof/policy.onnx"
  timing:
    control_dt: 0.02
    decimation: 4
  observed_joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  upper_body_joints: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
  default_pos: [-0.1, 0.0, 0.0, 0.3, -0.2, 0.0, -0.1, 0.0, 0.0, 0.3, -0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  joint_limits:   # the MJCF joint ranges (policies/falcon_g1_29dof/SPEC.md: target clip)
    lower: [-2.5307, -0.5236, -2.7576, -0.087267, -0.87267, -0.2618, -2.5307, -2.9671, -2.7576, -0.087267, -0.87267, -0.2618, -2.618, -0.52, -0.52, -3.0892, -1.5882, -2.618, -1.0472, -1.97222, -1.61443, -1.61443, -3.0892, -2.2515, -2.618, -1.0472, -1.97222, -1.61443, -1.61443]
    upper: [2.8798, 2.9671, 2.7576, 2.8798, 0.5236, 0.2618, 2.8798, 0.5236, 2.7576, 2.8798, 0.5236, 0.2618, 2.618, 0.52, 0.52, 2.6704, 2.2515, 2.618, 2.0944, 1.97222, 1.61443, 1.61443, 2.6704, 1.5882, 2.618, 2.0944, 1.97222, 1.61443, 1.61443]
  kp: [100.0, 100.0, 100.0, 200.0, 20.0, 20.0, 100.0, 100.0, 100.0, 200.0, 20.0, 20.0, 300.0, 300.0, 300.0, 90.0, 60.0, 20.0, 60.0, 4.0, 4.0, 4.0, 90.0, 60.0, 20.0, 60.0, 4.0, 4.0, 4.0]
  kd: [2.5, 2.5, 2.5, 5.0, 0.2, 0.1, 2.5, 2.5, 2.5, 5.0, 0.2, 0.1, 5.0, 5.0, 5.0, 2.0, 1.0, 0.4, 1.0, 0.2, 0.2, 0.2, 2.0, 1.0, 0.4, 1.0, 0.2, 0.2, 0.2]
  phase:
    period: 0.9
    gated_by_stand: true   # phase time = control time x stand (0 = stance freezes it)
  inputs:
    - kind: observation
      name: actor_obs
      shape: [1, 102]
      order: sorted
      terms:
        - {name: actions, source: last_action}
        - {name: base_ang_vel, source: base_ang_vel, scale: 0.25}
        - {name: command_ang_vel, source: command_ang_vel}
        - {name: command_lin_vel, source: command_lin_vel}
        - {name: command_stand, source: command_stand}
        - {name: command_waist_dofs, source: command_waist_dofs}
        - {name: cos_phase, source: cos_phase}
        - {name: dof_pos, source: dof_pos}
        - {name: dof_vel, source: dof_vel, scale: 0.05}
        - {name: projected_gravity, source: projected_gravity}
        - {name: ref_upper_dof_pos, source: ref_upper_dof_pos}
        - {name: sin_phase, source: sin_phase}
  action:
    output: action
    joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14]
    clip: 100.0
    scale: 0.25
    passthrough:
      joints: [15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28]
    clip_to_limits: true
