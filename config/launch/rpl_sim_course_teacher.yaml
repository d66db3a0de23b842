# A height-map teacher of RPL's (stairs_up, the released default; another terrain's with
# --set 'policy:policy.model={models}/rpl_teacher_<terrain>_model_74998.onnx') on RPL's
# sim-to-sim course (README: "Run RPL's released policies"): as rpl_sim_course, but the policy
# reads the sim's privileged height scan (/rpl/sim/height_scan) instead of depth, so no depth
# preprocessing runs. In lockstep the policy waits for each tick's commands and height scan.
launch:
  name: rpl_sim_course_teacher
  policy: rpl_teacher_stairs_up
  target: sim
  scenario: ../scenarios/rpl_course.yaml
  monitor:
    physics_dt: 0.005
    decimation: 4
    first_tick: 0
    start_height: 0.7842021823953048   # the spawn's pelvis height over the floor (feet on it)
    joints: 29
    format: falcon
    targets: [/rpl/action/lower, /rpl/action/upper]
  nodes:
    - name: recorder
      bin: rpl-record
      config: ../recorder/rpl_sim.yaml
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
      config: ../policies/rpl_teacher_stairs_up.yaml
      health: /rpl/rpl_teacher_stairs_up
      set: [node.command_timing=stamped]
      lockstep_set:
        - node.lockstep.wait_for_commands=true
        - node.lockstep.wait_for_height_scan=true
    - name: bridge
      bin: rpl-bridge
      config: ../bridge/rpl_g1_29dof_sim.yaml
      health: /rpl/bridge
      role: bridge
      realtime_set: [bridge.lockstep.enabled=false]
    - name: sim
      bin: rpl-sim
      config: ../sim/rpl_course.yaml
      health: /rpl/sim
      role: sim
      set: [depth.enabled=false]
      realtime_set: [sim.mode=realtime]
