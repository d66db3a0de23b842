# The shared reference case falcon walk_bwd: walk at vx -0.4 m/s from t = 0 for 10 s.
scenario:
  name: falcon_walk_bwd
  segments:
    - {duration: 10.0, gait: walk, vx: -0.4}
