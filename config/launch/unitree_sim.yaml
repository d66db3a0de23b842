# The unitree_rl_gym 12-DoF LSTM walking policy on its own legs-only MuJoCo G1 (dt 0.002 s,
# policy every 10 steps from tick 10). Lockstep by default, --realtime on request.
launch:
  name: unitree_sim
  policy: unitree_g1_12dof_lstm
  target: sim
  scenario: ../scenarios/unitree_walk_vx05.yaml
  monitor:
    physics_dt: 0.002
    decimation: 10
    first_tick: 10
    start_height: 0.793   # the sim config's initial pelvis height above the ground
    joints: 12
    format: unitree_rl_gym
    targets: [/rpl/action/lower]
  nodes:
    - name: recorder
      bin: rpl-record
      config: ../recorder/sim.yaml
      health: /rpl/recorder
      role: recorder
      args: [--output, "{run_dir}/recording.mcap"]
      nice: 10            # yields the CPU to the control path under load
    - name: scenario
      bin: rpl-scenario
      config: "{scenario}"
      health: /rpl/scenario
      role: scenario
    - name: policy
      bin: rpl-policy
      config: ../policies/unitree_g1_12dof_lstm.yaml
      health: /rpl/unitree_g1_12dof_lstm
      set: [node.command_timing=stamped]
      lockstep_set: [node.lockstep.wait_for_commands=true]
    - name: bridge
      bin: rpl-bridge
      config: ../bridge/g1_12dof_unitree_sim.yaml
      health: /rpl/bridge
      role: bridge
      realtime_set: [bridge.lockstep.enabled=false]
    - name: sim
      bin: rpl-sim
      config: ../sim/unitree_g1_12dof.yaml
      health: /rpl/sim
      role: sim
      realtime_set: [sim.mode=realtime]
