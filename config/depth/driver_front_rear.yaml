# rpl-depth-driver for a front and a rear ZED 2i: the ZED ROS 2 wrapper's depth topics (a real
# ZED, the sim, or `rpl-mcap play` of a recording) relayed with their capture stamps to
# /rpl/depth/<camera>, with rate and latency in the heartbeat; each camera's camera_info (read
# beside its depth topic, .../depth/camera_info, unless `info_input` names another) is relayed to
# /rpl/depth/<camera>/camera_info.
runtime:
  dds:
    network: loopback
driver:
  cameras:
    - {name: front, input: /front/zed_node/depth/depth_registered, output: /rpl/depth/front}
    - {name: rear, input: /rear/zed_node/depth/depth_registered, output: /rpl/depth/rear}
  window: 100          # frames kept for the rate and latency statistics
