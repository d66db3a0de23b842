# A tour of what the FALCON policy can do: stand, walk forward, turn, side-step, back up, crouch
# and wave while standing. Not a reference case; a demo and a regression scenario.
scenario:
  name: falcon_tour
  segments:
    - {duration: 2.0, gait: stance}
    - {duration: 4.0, gait: walk, vx: 0.5}
    - {duration: 3.0, gait: walk, vx: 0.3, yaw_rate: 0.5}
    - {duration: 3.0, gait: walk, vy: 0.3}
    - {duration: 3.0, gait: walk, vx: -0.3}
    - {duration: 2.0, gait: stance, base_height: 0.65}
    - duration: 4.0
      gait: stance
      upper_body:
        right_shoulder_pitch_joint: {offset: -1.2}
        right_shoulder_roll_joint: {offset: -0.3, a: -0.3, f: 1.0}
        right_elbow_joint: {offset: 0.3}
