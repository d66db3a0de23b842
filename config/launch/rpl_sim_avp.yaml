# RPL's released depth student as the paper's loco-manipulation set-up, teleoperated: the two
# policy nodes of rpl_sim_course_split (locomotion: legs and waist from depth; upper body: the
# arms' head) on the course scene, with rpl-teleop (config/teleop/avp.yaml) as the command
# source: a Vision Pro (or the fake headset in tests/python/avp_peer.py) walks the robot
# (/rpl/cmd/locomotion: velocity and base height) and its hands set the arms' reference
# (/rpl/cmd/upper_body -> ref_upper_dof_pos, which both nodes observe). No scenario; real time
# only (the headset streams on the wall clock):
#   RPL_MODELS=~/rpl/models rpl-launch --profile rpl_sim_avp --realtime --duration 60 \
#     --set teleop:avp.address=http://<headset-ip>:12345
launch:
  name: rpl_sim_avp
  policy: rpl_student
  target: sim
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
    - name: teleop
      bin: rpl-teleop
      config: ../teleop/avp.yaml
      health: /rpl/teleop
    - name: policy
      bin: rpl-policy
      config: ../policies/rpl_student.yaml
      health: /rpl/rpl_student
      set:
        - "node.outputs=[{topic: /rpl/action/lower, joints: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14]}]"
        - node.action_topic=/rpl/action/raw/rpl_student
      lockstep_set: ["node.lockstep.perception={period: 0.1, latency: 0.0}"]
    - name: upper
      bin: rpl-policy
      config: ../policies/rpl_student_upper.yaml
      health: /rpl/rpl_student_upper
      lockstep_set: [node.lockstep.wait_for_peer_action=true]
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
