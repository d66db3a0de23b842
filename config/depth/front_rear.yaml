# depth_preprocess for a front and a rear ZED 2i feeding the transformer student
# (config/policies/student_depth_example.yaml: depth [1, 2, 27, 48], dfsv [1, 2]).
# The topics are the ZED ROS 2 wrapper's, which the sim publishes too.
runtime:
  dds:
    network: loopback
depth:
  cameras:
    - {name: front, topic: /front/zed_node/depth/depth_registered, direction: [1.0, 0.0]}
    - {name: rear, topic: /rear/zed_node/depth/depth_registered, direction: [-1.0, 0.0]}
  preprocess:
    in_width: 240          # the ZED 2i at the resolution the paper simulates
    in_height: 135
    out_width: 48          # what the policy's CNN takes
    out_height: 27
    near: 0.3              # m; the ZED 2i's minimum range
    far: 3.0               # m
    nan: far               # no measurement reads as nothing seen
    downsample: mean       # mean | min over each 5 x 5 block
    normalize: metres      # metres | unit ((d - near) / (far - near))
  dfsv: {k: 10.0, v_th: 0.1}   # delta_i = 1 - sigmoid(-k (<v, n_i> - v_th))
  # RSM for data collection (mode: collect): mask fractions per side and per-terrain
  # probabilities of none / small / large (larger masks on stairs and slopes, smaller on stones).
  rsm:
    small: 0.1
    large: 0.25
    probabilities:
      stairs_up: [0.4, 0.3, 0.3]
      stairs_down: [0.4, 0.3, 0.3]
      slope_up: [0.4, 0.3, 0.3]
      slope_down: [0.4, 0.3, 0.3]
      stepping_stones: [0.6, 0.3, 0.1]
  mode: deploy             # deploy | collect
  command_timeout: 0.5     # s without a locomotion command before DFSV assumes zero velocity
