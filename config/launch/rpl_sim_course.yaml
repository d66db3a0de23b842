# RPL's released depth student on RPL's sim-to-sim course (README: "Run RPL's released
# policies"): the sim on the course (config/sim/rpl_course.yaml: the start at (0, -2), the two
# depth cameras at the released MJCF's mounts, 2.5 kg hands), rpl-depth-preprocess as the
# released image server (config/depth/rpl_front_back.yaml: OpenCV bicubic to 48 x 27, clip,
# normalise, one frame of delay; no DFSV: it is inside the network), the student
# (config/policies/rpl_student.yaml, weights from $RPL_MODELS), the released PD gains, and the
# course check (config/scenarios/rpl_course.yaml: forward, then backward on the way back). The
# summary says PASS or FAIL with the reason. In lockstep the policy waits for each tick's
# commands and for the depth observation of the last capture (10 Hz from t = 0).
launch:
  name: rpl_sim_course
  policy: rpl_student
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
    - name: depth
      bin: rpl-depth-preprocess
      config: ../depth/rpl_front_back.yaml
      health: /rpl/depth_preprocess
    - name: scenario
      bin: rpl-scenario
      config: "{scenario}"
      health: /rpl/scenario
      role: scenario
    - name: policy
      bin: rpl-policy
      config: ../policies/rpl_student.yaml
      health: /rpl/rpl_student
      set: [node.command_timing=stamped]
      lockstep_set:
        - node.lockstep.wait_for_commands=true
        - "node.lockstep.perception={period: 0.1, latency: 0.0}"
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
      realtime_set: [sim.mode=realtime]
