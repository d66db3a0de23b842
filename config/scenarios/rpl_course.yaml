# RPL's sim-to-sim course check (closed_loop_check.py, contract §8.3), both ways as the paper's
# table reports them: from the spawn at (0, -2) walk forward at 0.5 m/s with the heading hold
# (desired heading atan2(-0.8 (y + 2), 1), yaw rate clip(round(1.5 err, 0.1), +-0.5), updated
# at 5 Hz) up the stairs, over the stones to the far-left platform; zero velocity past x 5.9;
# PASS needs the pelvis past x 5.8 within 25 s. Then the way back, walking backward, down to
# the floor before the stairs (past x 0.5 within 25 s). A fall (pelvis less than 0.45 m over the
# surface under it at any 5 Hz check) fails it. Needs the sim on `{family: rpl_course}`
# (config/sim/rpl_course.yaml): the ground truth steers it.
scenario:
  name: rpl_course
  period: 0.02               # s: one command per policy step
  course:
    terrain: {family: rpl_course}
    speed: 0.5               # m/s (w pressed 5 times)
    start_delay: 1.0         # s of stance first
    pause: 2.0               # s at zero velocity between the legs
    check_period: 0.2        # s: 5 Hz checks and heading updates
    fall_height: 0.45        # m of pelvis over the surface
    heading: {line_y: -2.0, line_gain: 0.8, gain: 1.5, max_rate: 0.5, quantum: 0.1}
    legs:
      - {direction: forward, stop_x: 5.9, success_x: 5.8, time_limit: 25.0}
      - {direction: backward, stop_x: 0.3, success_x: 0.5, time_limit: 25.0}
