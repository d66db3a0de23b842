# The blind baselines over the paper's terrain families: FALCON 29-DoF, FALCON's decoupled
# dec_loco, unitree_rl_gym's 12-DoF LSTM and holosoma's FastSAC and PPO G1 29-DoF locomotion
# policies (their models: launch_scripts/setup.sh's rpl_setup_holosoma), each on 5 levels x 10
# seeds, walking 3 m forward
# and 3 m backward from the centre of the 8 m pyramid tile at 0.5 m/s, under the paper's domain
# randomization (each seed another robot). This is the table the perceptive policies must beat
# (README, "Evaluate a policy"):
#   rpl-eval --sweep baselines --out runs/eval-baselines
sweep:
  name: baselines
  profiles: [falcon_sim, falcon_dec_loco_sim, unitree_sim, holosoma_sim, holosoma_ppo_sim]
  families: [slope_up, slope_down, stairs_up, stairs_down, stepping_stones]
  levels: {from: 0.0, to: 1.0, steps: 5}
  seeds: 10
  directions: [forward, backward]
  goal: 3.0          # m from the start
  speed: 0.5         # m/s
  time_limit: 12.0   # s of walking after 1 s of stance
  randomization: true
