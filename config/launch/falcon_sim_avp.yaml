# The FALCON G1 in the sim teleoperated from an Apple Vision Pro (or the fake headset in
# tests/python/avp_peer.py): rpl-teleop (config/teleop/avp.yaml) streams the headset's hands,
# gestures walk the robot (both pinches enable; a left pinch-drag walks forward and turns), the
# hands move the arms. No scenario: the teleop is the command source. Run it in real time, since
# the headset streams on the wall clock, and point the relay at the headset:
#   rpl-launch --profile falcon_sim_avp --realtime --duration 60 \
#     --set teleop:avp.address=http://<headset-ip>:12345
launch:
  name: falcon_sim_avp
  policy: falcon_g1_29dof
  target: sim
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
    - name: teleop
      bin: rpl-teleop
      config: ../teleop/avp.yaml
      health: /rpl/teleop
    - name: policy
      bin: rpl-policy
      config: ../policies/falcon_g1_29dof.yaml
      health: /rpl/falcon_g1_29dof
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
