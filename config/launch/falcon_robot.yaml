# FALCON 29-DoF on the real G1 (run on its Jetson Orin NX, or a PC on the robot's network):
# policy and PD bridge, no sim. rpl-launch needs --network (the interface facing the G1, e.g.
# eth0) and takes --domain-id (default 0, the G1's). Without --scenario no command source runs:
# the policy stands (commands decay to stance at zero velocity) until a teleop relay or another
# node publishes /rpl/cmd/locomotion; with one, the scenario runs on the wall clock.
#
# The bridge starts in zero torque and moves only on request: wireless remote start = ramp to the
# default pose and hold, A = follow the policy, select = damping, L2 + B = emergency stop (or the
# same requests on /rpl/bridge/request). See README "On the robot" for the G1's preparation.
launch:
  name: falcon_robot
  policy: falcon_g1_29dof
  target: robot
  monitor:
    physics_dt: 0.002      # LowState arrives at 500 Hz
    decimation: 10         # a trajectory row every 10 LowState ticks
    first_tick: 0
    joints: 29
    format: falcon
    targets: [/rpl/action/lower, /rpl/action/upper]
  nodes:
    - name: recorder
      bin: rpl-record
      config: ../recorder/robot.yaml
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
      # The G1's LowState comes at 500 Hz: every 10th is a 50 Hz policy step (the config's 4
      # is the sim's 200 Hz).
      set: [policy.timing.decimation=10]
    - name: bridge
      bin: rpl-bridge
      config: ../bridge/g1_29dof.yaml
      health: /rpl/bridge
      role: bridge
