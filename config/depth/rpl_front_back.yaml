# depth_preprocess as RPL's released sim-to-sim image server prepares depth for its released
# depth student (contract section 4): the sim's two RPL cameras (240 x 135, front first),
# OpenCV INTER_CUBIC to 48 x 27, clip to [0.1, 2.0] m, (d - 0.1) / 1.9 - 0.5, one capture of
# delay (10 Hz). No DFSV here (the student applies it inside its network) and no RSM (training
# only). Offline on recorded arrays: rpl-depth-preprocess --config THIS --offline IN.npz OUT.npz
runtime:
  dds:
    network: loopback
depth:
  cameras:
    # direction is DFSV's viewing direction; unused here (no dfsv) but part of a camera.
    - {name: front, topic: /front/zed_node/depth/depth_registered, direction: [1.0, 0.0]}
    - {name: back, topic: /back/zed_node/depth/depth_registered, direction: [-1.0, 0.0]}
  preprocess:
    method: rpl            # fill invalid -> cv2 INTER_CUBIC resize -> clip -> centred
    in_width: 240
    in_height: 135
    out_width: 48
    out_height: 27
    near: 0.1              # m
    far: 2.0               # m
    # Invalid pixels, replaced before the resize (released sim2sim renders none): +inf (a ray
    # caster's miss) reads miss_depth, the released renderer's 100 m far plane, so it clips to
    # far (+0.5); -inf reads near (-0.5); NaN reads miss_depth (far) or near.
    miss_depth: 100.0
    nan: far
  delay_frames: 1          # observation at capture k holds capture k-1 (the first at once)
  mode: deploy
