# RPL's released MuJoCo sim-to-sim (rpl_sim2sim, see ../../../shared/reference/
# rpl-released-contract.md sections 4.1, 5 and 8) on the FALCON G1 29-DoF model: the course
# scene (terrain rpl_course: stairs, stepping stones, platforms, 20 deg slope, standing on the
# floor), the released contact parameters of its boxes, the 2.5 kg rubber hands, the two depth
# cameras on the torso as the released MJCF mounts them (planar depth, no noise, 10 Hz), and the
# teachers' height scan. Physics as falcon_g1_29dof.yaml (dt 0.005 s, as the released sim's
# SIMULATE_DT).
runtime:
  dds:
    network: loopback
sim:
  model: "{assets}/robots/g1_29dof_falcon/scene_g1_29dof_freebase.xml"
  timestep: 0.005
  mode: lockstep
  mode_machine: 5
  # unitree_hg motor index -> joint (RPL's dof_names order, the same as FALCON's).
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
  base_body: pelvis
  # The released course run starts the pelvis at world (0, -2, 0.8) facing +x (--spawn 0 -2 0.8),
  # hanging on the elastic band with every joint at 0 (legs straight, feet 8 mm above the floor;
  # the band carries the robot's weight) until the band is released. This sim has no band, so
  # the robot starts where the release leaves it: standing on the floor in RPL's default pose
  # (_STAND: the same legs as FALCON's), lowest foot sphere on the floor. x and y are relative
  # to the terrain's spawn point, which for rpl_course is the released (0, -2) on the floor:
  # this is world (0, -2, 0.7842), facing +x.
  initial:
    base_pos: [0.0, 0.0, 0.7842021823953048]
    base_quat: [1.0, 0.0, 0.0, 0.0]
    joint_pos:
      left_hip_pitch_joint: -0.1
      left_knee_joint: 0.3
      left_ankle_pitch_joint: -0.2
      right_hip_pitch_joint: -0.1
      right_knee_joint: 0.3
      right_ankle_pitch_joint: -0.2
  # The released course (scene_g1_29dof_terrains_freebase_real.xml), in its world coordinates;
  # level and seed do not change it. It stands on the scene's floor plane, which stays on.
  terrain: {family: rpl_course}
  floor_geom: floor
  # Every box of the released course: margin="0.01" solimp="0.99 0.99 0.01" solref="0.005 1"
  # (the floor keeps MuJoCo's defaults, as there).
  terrain_contact:
    margin: 0.01
    solimp: [0.99, 0.99, 0.01]
    solref: [0.005, 1.0]
  # The released MJCF's rubber hands: <inertial pos="0 0 0" mass="2.5" diaginertia="0.0001
  # 0.0001 0.0001"/> each (the FALCON model has them massless). Robot mass 35.1 -> 40.1 kg.
  body_inertial:
    left_rubber_hand: {mass: 2.5, pos: [0.0, 0.0, 0.0], diaginertia: [1.0e-4, 1.0e-4, 1.0e-4]}
    right_rubber_hand: {mass: 2.5, pos: [0.0, 0.0, 0.0], diaginertia: [1.0e-4, 1.0e-4, 1.0e-4]}
  # The teachers' height scan on /rpl/sim/height_scan (rpl_msgs/HeightScan): 16 x 10 points in
  # the pelvis yaw frame, x = linspace(-0.8, 0.8, 16), y = linspace(-0.5, 0.5, 10), each
  # pelvis_z - terrain_z (+inf over nothing), every 4 physics steps (50 Hz) from tick 0, published
  # before the LowState of its tick. The policy's input is clip(value - 0.7, -0.5, 0.5).
  height_scan:
    enabled: true
    topic: /rpl/sim/height_scan
    every: 4
    x: {start: -0.8, stop: 0.8, num: 16}
    y: {start: -0.5, stop: 0.5, num: 10}
  randomization:
    enabled: false
  lockstep:
    timeout: 1.0
    start_timeout: 60.0
# The released MJCF's depth cameras cam_front_depth / cam_back_depth on torso_link (topics
# /front/zed_node/depth/depth_registered and /back/zed_node/depth/depth_registered): 240 x 135,
# fovy 69 deg with square pixels (hfov 101.40 deg, f = 98.2 px), planar depth, no noise or
# dropout, 10 Hz of sim time from t = 0, each frame delivered at its capture (latency 0: the
# released one-frame delay belongs to the depth preprocessing). The released renderer's near and
# far planes are 0.02 m and 100 m: closer reads -inf, nothing within 100 m reads +inf (the
# released renderer reads 100 m there).
depth:
  enabled: true
  cameras:
    # euler="0 -0.2618 -1.57": optical axis (0.259, 0, -0.966) in the torso frame, image up +x.
    - {name: front, body: torso_link, position: [0.15, 0.06, 0.02],
       quat_mujoco: [0.70133644, 0.09225941, -0.09233291, -0.70077817]}
    # euler="0 0.2618 1.57": axis (-0.259, 0, -0.966), image up -x.
    - {name: back, body: torso_link, position: [-0.13, -0.06, 0.02],
       quat_mujoco: [0.70133644, 0.09225941, 0.09233291, 0.70077817]}
  rate_hz: 10.0
  width: 240
  height: 135
  fovy_deg: 69.0
  far: 100.0
  visual_group: 1
  noise_per_m: 0.0
  dropout: 0.0
  min_depth: 0.02
  max_depth: 100.0
  latency: 0.0
  randomize: false
  seed: 0
  render_threads: 1
