# The FALCON G1 29-DoF MuJoCo model standing in for the robot (physics as in
# policies/falcon_g1_29dof/SPEC.md: dt 0.005 s, start in the default pose at pelvis z 0.7842).
runtime:
  dds:
    network: loopback
sim:
  model: "{assets}/robots/g1_29dof_falcon/scene_g1_29dof_freebase.xml"
  timestep: 0.005
  mode: lockstep
  mode_machine: 5
  # unitree_hg motor index -> joint (the policies' joint order).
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
  initial:
    base_pos: [0.0, 0.0, 0.7842021823953048]   # lowest foot sphere on the floor
    base_quat: [1.0, 0.0, 0.0, 0.0]
    joint_pos:
      left_hip_pitch_joint: -0.1
      left_knee_joint: 0.3
      left_ankle_pitch_joint: -0.2
      right_hip_pitch_joint: -0.1
      right_knee_joint: 0.3
      right_ankle_pitch_joint: -0.2
  # terrain: {family: stairs_up, level: 0.5, seed: 1}   # absent = the scene's flat floor
  # (family rpl_course is RPL's released sim-to-sim course, which stands on this floor).
  # Optional, all off here (config/sim/rpl_course.yaml sets them):
  # terrain_contact: {margin: 0.01, solimp: [0.99, 0.99, 0.01], solref: [0.005, 1.0]}
  # body_inertial:   # replaces a body's <inertial>, by body name
  #   left_rubber_hand: {mass: 2.5, pos: [0.0, 0.0, 0.0], diaginertia: [1.0e-4, 1.0e-4, 1.0e-4]}
  # height_scan: {enabled: true, topic: /rpl/sim/height_scan, every: 4}   # rpl_msgs/HeightScan
  randomization:
    enabled: false
  lockstep:
    timeout: 1.0
    start_timeout: 60.0
# Simulated depth cameras (the ZED ROS 2 wrapper's topics: /<name>/zed_node/depth/depth_registered
# as sensor_msgs/Image 32FC1 in metres, and .../camera_info), rendered by rpl-raycast from the
# robot's visual meshes and the terrain on sim time. Off here (the FALCON policy is blind);
# config/launch/falcon_sim_depth.yaml turns them on.
depth:
  enabled: false
  # A camera's orientation is yaw_deg + pitch_deg, or quat_mujoco: [w, x, y, z] (an MJCF
  # <camera> quat: looking along its -z, +y up); the field of view hfov_deg + vfov_deg, or
  # fovy_deg alone (square pixels, as MuJoCo's fovy).
  cameras:   # mounts on the torso link (x forward, y left, z up), looking 40 deg down
    - {name: front, body: torso_link, position: [0.09, 0.0, 0.36], yaw_deg: 0.0, pitch_deg: 40.0}
    - {name: rear, body: torso_link, position: [-0.09, 0.0, 0.36], yaw_deg: 180.0, pitch_deg: 40.0}
  rate_hz: 10.0            # frames per second of sim time
  width: 240               # the ZED 2i as the paper simulates it
  height: 135
  hfov_deg: 101.0
  vfov_deg: 69.0
  far: 5.0                 # m: the ray caster's far plane (nothing hit reads +inf)
  visual_group: 1          # MJCF geom group of the visual meshes
  noise_per_m: 0.1         # the paper: sigma = 0.1 x depth
  dropout: 0.05            # the paper: 5 % of pixels without a measurement (NaN)
  min_depth: 0.3           # m: closer reads -inf (ZED 2i minimum range)
  max_depth: 20.0          # m: farther reads +inf
  latency: 0.02            # s of sim time from capture to delivery (the stamp is the capture)
  randomize: false         # true: the paper's mount translation/rotation/FOV ranges, drawn once
  seed: 0
  render_threads: 1        # the render worker's threads (it renders beside the physics loop)
