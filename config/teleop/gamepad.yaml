# Walk the G1 (or the sim) from a gamepad: an Xbox-layout controller on Linux's xpad / hid
# drivers, read from its evdev device (no SDL, no libudev). `evtest` lists a controller's codes;
# the mapping below makes the pad act as the G1 remote's buttons for the same teleop core.
# Hold LB (the dead-man button) for the sticks to count; B is the emergency stop (the PD
# bridge's damping request). The robot's remote stays a lower-priority source.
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
  input_timeout: 0.2       # s without input (device gone, states gone): ease to a stop, stance
  buttons: {enable: x, walk: y, height_up: up, height_down: down}
gamepad:
  device: /dev/input/by-id/usb-Microsoft_Controller-event-joystick   # yours: ls /dev/input/by-id
  reopen: 1.0              # s between attempts to (re)open the device
  axes:                    # evdev ABS_* codes and raw ranges
    lx: {code: 0, min: -32768, max: 32767}                 # ABS_X, right positive
    ly: {code: 1, min: -32768, max: 32767, invert: true}   # ABS_Y grows downward
    rx: {code: 3, min: -32768, max: 32767}                 # ABS_RX
  buttons:                 # remote button name (as in teleop.buttons) or estop -> BTN_* code
    x: 307                 # 0x133 (xpad: X): enable / disable
    y: 308                 # 0x134 (xpad: Y): walk / stance
    up: 315                # 0x13b BTN_START: base height up
    down: 314              # 0x13a BTN_SELECT: base height down
    estop: 305             # 0x131 BTN_EAST (B): emergency stop
  deadman: 310             # 0x136 BTN_TL (LB) held, or the sticks read zero
node:
  sources: [gamepad, remote]   # priority order
  state_topic: /rpl/state
  command_topic: /rpl/cmd/locomotion
  request_topic: /rpl/bridge/request
  rate_hz: 50.0
