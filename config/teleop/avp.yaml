# Teleoperate the walking G1 from an Apple Vision Pro running the VisionProTeleop app (the open
# avp_stream ecosystem): rpl-teleop connects to the headset's gRPC stream, turns gestures into
# /rpl/cmd/locomotion and the hands into arm targets on /rpl/cmd/upper_body. The G1's wireless
# remote stays a lower-priority source (it takes over when the headset is disabled or stalls
# and the robot is at rest). README "Teleop" has the operator's set-up and gestures.
runtime:
  dds:
    network: loopback
teleop:
  dead_zone: 0.1           # fraction of full (virtual) stick
  vx_forward: 0.8          # m/s at full stick (FALCON's command range)
  vx_backward: 0.5         # m/s at full stick back
  vy_max: 0.3              # m/s (remote only: the headset's drag does not strafe)
  yaw_rate_max: 0.8        # rad/s at full stick sideways
  accel: [0.8, 0.6, 1.5]   # m/s^2, m/s^2, rad/s^2
  base_height: [0.75, 0.02, 0.65, 0.79]   # m: initial, step, lowest, highest
  input_timeout: 0.2       # s without input from a source: ease to a stop, then stance
  buttons: {enable: x, walk: y, height_up: up, height_down: down}
avp:
  address: http://192.168.123.200:12345   # the headset's IP (shown in the app) and gRPC port
  reconnect: [0.5, 5.0]    # s: first and longest wait between connection attempts
  pinch_on: 0.02           # m thumb tip to index tip: pinch closes ...
  pinch_off: 0.035         # ... and opens (hysteresis)
  fist_radius: 0.09        # m: every finger tip this close to the wrist is a fist
  hold: 0.3                # s a gesture must hold (enable: both pinch; stop: a fist)
  estop_hold: 0.5          # s both fists must hold for the e-stop (bridge damping)
  drag_full: 0.15          # m of left-hand drag for full speed / full turn
  max_offset: 0.5          # m from the calibrated neutral: farther is out of range (hold)
arms:
  urdf: "{assets}/robots/g1_29dof_falcon/g1_29dof.urdf"
  base_link: torso_link
  tips: [left_wrist_yaw_link, right_wrist_yaw_link]
  # Where the operator's neutral (calibrated at enable) maps to, and where the arms return:
  # forearms forward (left arm, then right arm: shoulder pitch, roll, yaw, elbow, wrist roll,
  # pitch, yaw; rad).
  default: [0.2, 0.2, 0.0, 0.9, 0.0, 0.0, 0.0, 0.2, -0.2, 0.0, 0.9, 0.0, 0.0, 0.0]
  scale: 1.0               # robot wrist displacement per operator wrist displacement
  smoothing: 0.05          # s time constant of the target low-pass
  max_velocity: 3.0        # rad/s per joint at most
  hold: 0.5                # s a lost hand's arm holds before easing home
node:
  sources: [avp, remote]   # priority order
  state_topic: /rpl/state
  command_topic: /rpl/cmd/locomotion
  upper_body_topic: /rpl/cmd/upper_body
  request_topic: /rpl/bridge/request
  rate_hz: 50.0
