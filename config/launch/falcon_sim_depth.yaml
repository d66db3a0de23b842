# falcon_sim plus the perception path: the sim renders its front and rear depth cameras (ZED
# wrapper topics, 10 Hz sim time, noise, dropout, latency), rpl-depth-preprocess stacks them into
# /rpl/perception (48 x 27, DFSV from the scenario's command), and the recorder records every
# topic (discover). The FALCON policy itself is blind: this is the data path a perceptive
# student runs on, and a way to collect depth with the robot walking.
launch:
  name: falcon_sim_depth
  policy: falcon_g1_29dof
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
      set: [recorder.discover=true, "recorder.topics=[]"]
      nice: 10            # yields the CPU to the control path under load
    - name: depth
      bin: rpl-depth-preprocess
      config: ../depth/front_rear.yaml
      health: /rpl/depth_preprocess
    - name: scenario
      bin: rpl-scenario
      config: "{scenario}"
      health: /rpl/scenario
      role: scenario
    - name: policy
      bin: rpl-policy
      config: ../policies/falcon_g1_29dof.yaml
      health: /rpl/falcon_g1_29dof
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
      set: [depth.enabled=true]
      realtime_set: [sim.mode=realtime]
