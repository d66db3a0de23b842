# The shared reference case falcon arms_stand: stance for 10 s while the arms follow a 0.5 Hz
# sinusoid (phi = 2 pi 0.5 t, c = (1 - cos phi) / 2): L shoulder pitch +0.5 sin phi, R -0.5 sin
# phi; L shoulder roll +0.3 c, R -0.3 c; both elbows 0.8 c.
scenario:
  name: falcon_arms_stand
  segments:
    - duration: 10.0
      gait: stance
      upper_body:
        left_shoulder_pitch_joint: {a: 0.5, f: 0.5}
        right_shoulder_pitch_joint: {a: -0.5, f: 0.5}
        left_shoulder_roll_joint: {b: 0.3, f: 0.5}
        right_shoulder_roll_joint: {b: -0.3, f: 0.5}
        left_elbow_joint: {b: 0.8, f: 0.5}
        right_elbow_joint: {b: 0.8, f: 0.5}
