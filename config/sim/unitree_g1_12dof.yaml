# unitree_rl_gym's G1 12-DoF MuJoCo model (legs only; physics as in
# policies/unitree_g1_12dof_lstm/SPEC.md: dt 0.002 s, pelvis at (0, 0, 0.793), joints at 0).
runtime:
  dds:
    network: loopback
sim:
  model: "{assets}/robots/g1_12dof_unitree/scene.xml"
  timestep: 0.002
  mode: lockstep
  mode_machine: 5
  motors:
    - left_hip_pitch_joint   # 0
    - left_hip_roll_joint   # 1
    - left_hip_yaw_joint   # 2
    - left_knee_joint   # 3
    - left_ankle_pitch_joint   # 4
    - left_ankle_roll_joint   # 5
    - right_hip_pitch_joint   # 6
    - right_hip_roll_joint   # 7
    - right_hip_yaw_joint   # 8
    - right_knee_joint   # 9
    - right_ankle_pitch_joint   # 10
    - right_ankle_roll_joint   # 11
  base_body: pelvis
  initial:
    base_pos: [0.0, 0.0, 0.793]
    base_quat: [1.0, 0.0, 0.0, 0.0]
  randomization:
    enabled: false
