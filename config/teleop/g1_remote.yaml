# Walk the G1 with its own wireless remote (Unitree's deploy does the same): the PD bridge decodes
# the remote from rt/lowstate into /rpl/state; rpl-teleop turns it into /rpl/cmd/locomotion.
# The bridge itself keeps start (ramp to the default pose), A (activate), select (damping) and
# L2+B (e-stop).
runtime:
  dds:
    network: loopback
teleop:
  dead_zone: 0.1           # fraction of full stick deflection
  vx_forward: 0.8          # m/s at full left stick up (FALCON's command range)
  vx_backward: 0.5         # m/s at full left stick down
  vy_max: 0.3              # m/s at full left stick sideways
  yaw_rate_max: 0.8        # rad/s at full right stick sideways
  accel: [0.8, 0.6, 1.5]   # m/s^2, m/s^2, rad/s^2
  base_height: [0.75, 0.02, 0.65, 0.79]   # m: initial, step, lowest, highest
  input_timeout: 0.2       # s without a remote reading: ease to a stop, then stance
  buttons: {enable: x, walk: y, height_up: up, height_down: down}
node:
  state_topic: /rpl/state
  command_topic: /rpl/cmd/locomotion
  rate_hz: 50.0
