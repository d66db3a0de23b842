# What a sim run records (rpl-launch starts rpl-record with this and --output <run folder>):
# the robot's interface, the policy path, commands, bridge status, heartbeats, sim time and
# ground truth. (The falcon_sim_depth profile records every topic by discovery, cameras included.)
runtime:
  dds:
    network: loopback
recorder:
  output: recording.mcap
  compression: zstd
  chunk_size: 1048576      # uncompressed bytes per chunk
  flush_period: 1.0        # s: a chunk is closed at least this often (a crash loses at most this)
  queue: 16384             # messages the writer may lag before drops (counted)
  split: {max_bytes: 0, max_duration: 0.0}   # 0: one file; else recording_1.mcap, ... per limit
  topics:
    - {topic: rt/lowstate, type: unitree_hg/msg/LowState}
    - {topic: rt/lowcmd, type: unitree_hg/msg/LowCmd}
    - {topic: /rpl/state, type: rpl_msgs/msg/RobotState}
    - {topic: /rpl/action/lower, type: rpl_msgs/msg/JointTargets}
    - {topic: /rpl/action/upper, type: rpl_msgs/msg/JointTargets}
    - {topic: /rpl/cmd/locomotion, type: rpl_msgs/msg/LocomotionCommand}
    - {topic: /rpl/cmd/upper_body, type: rpl_msgs/msg/UpperBodyCommand}
    - {topic: /rpl/bridge/status, type: rpl_msgs/msg/BridgeStatus, qos: latched}
    - {topic: /rpl/bridge/request, type: rpl_msgs/msg/BridgeRequest}
    - {topic: /rpl/health, type: rpl_msgs/msg/NodeHealth}
    - {topic: /clock, type: rosgraph_msgs/msg/Clock}
    - {topic: /rpl/sim/ground_truth, type: nav_msgs/msg/Odometry}
