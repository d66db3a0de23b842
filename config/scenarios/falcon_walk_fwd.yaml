# The shared reference case falcon walk_fwd (reference/falcon/ref_falcon_walk_fwd.csv): walk at
# vx 0.5 m/s from t = 0 for 10 s, arms at the default pose.
scenario:
  name: falcon_walk_fwd
  segments:
    - {duration: 10.0, gait: walk, vx: 0.5}
