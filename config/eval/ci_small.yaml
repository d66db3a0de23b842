# A sweep small enough for CI minutes: FALCON (blind) on two of the paper's families at three
# levels, three seeds each, walking 2 m forward. `rpl-eval --sweep ci_small --out DIR`.
sweep:
  name: ci_small
  profiles: [falcon_sim]
  families: [slope_up, stairs_up]
  levels: {from: 0.0, to: 1.0, steps: 3}
  seeds: 3
  directions: [forward]
  goal: 2.0          # m from the start
  speed: 0.5         # m/s
  time_limit: 8.0    # s of walking after 1 s of stance
