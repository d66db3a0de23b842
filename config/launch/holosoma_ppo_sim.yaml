# holosoma's blind G1 29-DoF locomotion policy (PPO, config/policies/holosoma_ppo_g1_29dof.yaml)
# walking the MuJoCo G1: falcon_sim's graph with this policy (the same sim, bridge, scenario
# and monitor; the bridge's start-up ramp takes the robot from FALCON's stance to holosoma's
# bent-knee default). A blind baseline for rpl-eval. Its model comes from the holosoma-inference
# wheel (launch_scripts/setup.sh: rpl_setup_holosoma, or RPL_HOLOSOMA).
launch:
  name: holosoma_ppo_sim
  policy: holosoma_ppo_g1_29dof
  target: sim
  scenario: ../scenarios/falcon_walk_fwd.yaml
  monitor:
    physics_dt: 0.005
    decimation: 4
    first_tick: 0
    start_height: 0.7842021823953048   # the sim config's initial pelvis height above the ground
    joints: 29
    format: falcon
    targets: [/rpl/action/lower, /rpl/action/upper]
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
      config: ../policies/holosoma_ppo_g1_29dof.yaml
      health: /rpl/holosoma_ppo_g1_29dof
      set: [node.command_timing=stamped]
      lockstep_set: [node.lockstep.wait_for_commands=true]
    - name: bridge
      bin: rpl-bridge
      config: ../bridge/g1_29dof_sim.yaml
      health: /rpl/bridge
      role: bridge
      realtime_set: [bridge.lockstep.enabled=false]
    - name: sim
      bin: rpl-sim
      config: ../sim/falcon_g1_29dof.yaml
      health: /rpl/sim
      role: sim
      realtime_set: [sim.mode=realtime]
