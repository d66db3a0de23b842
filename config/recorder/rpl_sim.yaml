# What a run of RPL's released policies in the sim records (config/launch/rpl_sim_course.yaml):
# everything sim.yaml records, plus the two depth cameras as the sim publishes them, the
# preprocessed observation the student reads, the height scan teachers read and the course's
# verdict. Listed (not discovered) so the readers exist before the first frame.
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
    - {topic: /front/zed_node/depth/depth_registered, type: sensor_msgs/msg/Image, qos: sensor}
    - {topic: /back/zed_node/depth/depth_registered, type: sensor_msgs/msg/Image, qos: sensor}
    - {topic: /front/zed_node/depth/camera_info, type: sensor_msgs/msg/CameraInfo, qos: sensor}
    - {topic: /back/zed_node/depth/camera_info, type: sensor_msgs/msg/CameraInfo, qos: sensor}
    - {topic: /rpl/perception, type: rpl_msgs/msg/DepthObservation, qos: sensor}
    - {topic: /rpl/sim/height_scan, type: rpl_msgs/msg/HeightScan}
    - {topic: /rpl/scenario/status, type: rpl_msgs/msg/TaskStatus, qos: latched}
