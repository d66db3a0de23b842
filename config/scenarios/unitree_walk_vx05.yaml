# The shared reference case for the unitree_rl_gym 12-DoF policy
# (reference/unitree_g1_12dof/ref_traj_vx0.5_onnx.csv): walk at vx 0.5 m/s for 20 s.
scenario:
  name: unitree_walk_vx05
  segments:
    - {duration: 20.0, gait: walk, vx: 0.5}
