# unitree_rl_gym G1 walking policy, 12 leg DoF, LSTM (policies/unitree_g1_12dof_lstm/SPEC.md).
# Motors 12..28 are not driven by this policy (on a 29-DoF robot the bridge holds them).
runtime:
  dds:
    network: loopback
node:
  state_topic: /rpl/state
  locomotion_topic: /rpl/cmd/locomotion
  upper_body_topic: /rpl/cmd/upper_body
  outputs:
    - topic: /rpl/action/lower
      joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
  state_timeout: 0.1       # s: an older state is not acted on
  command_timeout: 0.5     # s without a locomotion command before it decays ...
  command_decay: 1.0       # ... over this long to stance at zero velocity
policy:
  name: unitree_g1_12dof_lstm
  model: "{assets}/policies/unitree_g1_12dof_lstm/policy.onnx"
  timing:
    control_dt: 0.02
    decimation: 10         # physics dt 0.002
    first_tick: 10         # the deploy script first acts after one control period
  observed_joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
  default_pos: [-0.1, 0.0, 0.0, 0.3, -0.2, 0.0, -0.1, 0.0, 0.0, 0.3, -0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  joint_limits:
    lower: [-2.5307, -0.5236, -2.7576, -0.087267, -0.87267, -0.2618, -2.5307, -2.9671, -2.7576, -0.087267, -0.87267, -0.2618, -2.618, -0.52, -0.52, -3.0892, -1.5882, -2.618, -1.0472, -1.97222, -1.61443, -1.61443, -3.0892, -2.2515, -2.618, -1.0472, -1.97222, -1.61443, -1.61443]
    upper: [2.8798, 2.9671, 2.7576, 2.8798, 0.5236, 0.2618, 2.8798, 0.5236, 2.7576, 2.8798, 0.5236, 0.2618, 2.618, 0.52, 0.52, 2.6704, 2.2515, 2.618, 2.0944, 1.97222, 1.61443, 1.61443, 2.6704, 1.5882, 2.618, 2.0944, 1.97222, 1.61443, 1.61443]
  kp: [100.0, 100.0, 100.0, 150.0, 40.0, 40.0, 100.0, 100.0, 100.0, 150.0, 40.0, 40.0, 300.0, 300.0, 300.0, 100.0, 100.0, 50.0, 50.0, 20.0, 20.0, 20.0, 100.0, 100.0, 50.0, 50.0, 20.0, 20.0, 20.0]
  kd: [2.0, 2.0, 2.0, 4.0, 2.0, 2.0, 2.0, 2.0, 2.0, 4.0, 2.0, 2.0, 3.0, 3.0, 3.0, 2.0, 2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0, 1.0, 1.0, 1.0]
  phase:
    period: 0.8
    time_offset: 0.02      # the first observation is built at t = 0.02 s
  inputs:
    - kind: observation
      name: obs
      shape: [1, 47]
      order: listed
      terms:
        - {name: ang_vel, source: base_ang_vel, scale: 0.25}
        - {name: gravity, source: projected_gravity}
        - {name: cmd_lin, source: command_lin_vel, scale: 2.0}
        - {name: cmd_yaw, source: command_ang_vel, scale: 0.25}
        - {name: dof_pos, source: dof_pos}
        - {name: dof_vel, source: dof_vel, scale: 0.05}
        - {name: last_action, source: last_action}
        - {name: sin_phase, source: sin_phase}
        - {name: cos_phase, source: cos_phase}
    - {kind: recurrent, name: h_in, shape: [1, 1, 64], from_output: h_out}
    - {kind: recurrent, name: c_in, shape: [1, 1, 64], from_output: c_out}
  action:
    output: action
    joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
    scale: 0.25            # no clip, no limit clip (the deploy script does neither)
    clip_to_limits: false
