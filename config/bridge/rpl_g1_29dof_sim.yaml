# The PD bridge for RPL's released policies against the sim (config/policies/rpl_*.yaml): as
# g1_29dof_sim.yaml (lockstep, sim time, starts and activates by itself), with the released
# preset's stand pose and gains (contract §6.2) for the hold.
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
  hold_kp: [100.0, 100.0, 100.0, 150.0, 40.0, 40.0, 100.0, 100.0, 100.0, 150.0, 40.0, 40.0, 200.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0]
  hold_kd: [2.0, 2.0, 2.0, 4.0, 2.0, 2.0, 2.0, 2.0, 2.0, 4.0, 2.0, 2.0, 5.0, 5.0, 5.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
  damping_kd: [8.0, 8.0, 8.0, 8.0, 4.0, 4.0, 8.0, 8.0, 8.0, 8.0, 4.0, 4.0, 8.0, 8.0, 8.0, 3.0, 3.0, 3.0, 3.0, 1.0, 1.0, 1.0, 3.0, 3.0, 3.0, 3.0, 1.0, 1.0, 1.0]
  mode_pr: 0
  ramp_time: 0.0
  # RPL's released sim-to-sim sends the policy's targets unclipped and its sim clips only the
  # torque to the effort limits: here the step and torque-band rules are set out of the way
  # (10 rad per LowCmd, 10 x the torque limit) so the sim sees the released commands; the URDF
  # joint limits still apply (README: what still differs). config/bridge/rpl_g1_29dof.yaml, for
  # the robot, keeps them at 1.0.
  max_target_step: 10.0     # rad per LowCmd
  torque_error_margin: 10.0 # kp * |target - q| <= margin * torque limit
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
    decimation: 4           # the FALCON policies' decimation at dt 0.005
    first_tick: 0
    wait_for: [/rpl/action/lower, /rpl/action/upper]
    timeout: 2.0
  status_period: 0.1
