# The default graph: the FALCON 29-DoF whole-body policy walking the MuJoCo G1, every node its own
# process over DDS. Nodes start in this order, each once the previous one sends its heartbeat.
# Lockstep (default): the sim waits for each LowCmd, the bridge for each control tick's targets,
# the policy for the scenario's command of that tick, so a run is reproducible bit for bit.
# Real time (--realtime): the sim steps on the wall clock and nobody waits.
launch:
  name: falcon_sim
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
      nice: 10            # yields the CPU to the control path under load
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
      realtime_set: [sim.mode=realtime]
