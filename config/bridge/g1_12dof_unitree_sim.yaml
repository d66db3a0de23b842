# The PD bridge for the unitree_rl_gym 12-DoF policy against its legs-only sim, in lockstep. As
# g1_29dof_sim.yaml, but the hold pose and gains are that policy's (the deploy script holds the
# default pose with them until its first step at tick 10), control ticks are every 10 LowState
# ticks from tick 10, and only the legs' targets are waited for. Motors 12..28 do not exist in
# that model; the bridge holds them at 0.
runtime:
  dds:
    network: loopback
  use_sim_time: true
bridge:
  urdf: "{assets}/robots/g1_29dof_falcon/g1_29dof.urdf"
  joints:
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
    - waist_yaw_joint   # 12
    - waist_roll_joint   # 13
    - waist_pitch_joint   # 14
    - left_shoulder_pitch_joint   # 15
    - left_shoulder_roll_joint   # 16
    - left_shoulder_yaw_joint   # 17
    - left_elbow_joint   # 18
    - left_wrist_roll_joint   # 19
    - left_wrist_pitch_joint   # 20
    - left_wrist_yaw_joint   # 21
    - right_shoulder_pitch_joint   # 22
    - right_shoulder_roll_joint   # 23
    - right_shoulder_yaw_joint   # 24
    - right_elbow_joint   # 25
    - right_wrist_roll_joint   # 26
    - right_wrist_pitch_joint   # 27
    - right_wrist_yaw_joint   # 28
  default_pose: [-0.1, 0.0, 0.0, 0.3, -0.2, 0.0, -0.1, 0.0, 0.0, 0.3, -0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  hold_kp: [100.0, 100.0, 100.0, 150.0, 40.0, 40.0, 100.0, 100.0, 100.0, 150.0, 40.0, 40.0, 300.0, 300.0, 300.0, 100.0, 100.0, 50.0, 50.0, 20.0, 20.0, 20.0, 100.0, 100.0, 50.0, 50.0, 20.0, 20.0, 20.0]
  hold_kd: [2.0, 2.0, 2.0, 4.0, 2.0, 2.0, 2.0, 2.0, 2.0, 4.0, 2.0, 2.0, 3.0, 3.0, 3.0, 2.0, 2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0, 1.0, 1.0, 1.0]
  damping_kd: [8.0, 8.0, 8.0, 8.0, 4.0, 4.0, 8.0, 8.0, 8.0, 8.0, 4.0, 4.0, 8.0, 8.0, 8.0, 3.0, 3.0, 3.0, 3.0, 1.0, 1.0, 1.0, 3.0, 3.0, 3.0, 3.0, 1.0, 1.0, 1.0]
  mode_pr: 0
  ramp_time: 0.0
  max_target_step: 1.0      # rad per LowCmd (the shared policies step at most 0.56 rad)
  torque_error_margin: 1.0  # kp * |target - q| <= margin * torque limit
  tilt_limit: 1.0           # rad of pelvis tilt before damping
  watchdog:
    target_timeout: 0.06    # s (3 control periods): then hold the last targets ...
    hold_time: 0.25         # ... for this long, then damping
    state_timeout: 0.05     # s without LowState: damping
  auto_start: true
  auto_activate: true
  remote: false
  lockstep:
    enabled: true
    decimation: 10          # the unitree policy's decimation at dt 0.002
    first_tick: 10
    wait_for: [/rpl/action/lower]
    timeout: 2.0
  status_period: 0.1
  topics:
    targets: [/rpl/action/lower]   # the 12-DoF policy publishes no upper-body targets
