# rpl-depth-driver reading a front and a rear ZED 2i straight through the ZED SDK (no ROS 2
# wrapper on the Jetson): needs a build with the SDK backend,
#   cargo build --release -p rpl-depth --features zed-sdk
# on a machine with the ZED SDK and its C API (libsl_zed_c) installed. Frames go out on the same
# /rpl/depth/<camera> topics, 240 x 135 metres with the ZED's NaN / -inf / +inf conventions,
# stamped with the SDK's capture time, each with a camera_info (the SDK's calibration scaled to
# `size`) on /rpl/depth/<camera>/camera_info.
runtime:
  dds:
    network: loopback
driver:
  cameras:
    - name: front
      output: /rpl/depth/front
      zed:
        device: 0          # the SDK's camera id (the device index unless serial is set)
        serial: 0          # the camera's serial number (ZED Explorer shows it); 0 = by device
        resolution: vga    # hd2k | hd1080 | hd720 | vga
        fps: 15
        depth_mode: performance   # performance | quality | ultra | neural
        min_depth: 0.3     # m; nearer reads -inf
        max_depth: 10.0    # m; farther reads +inf
        size: [240, 135]   # depth retrieved at this size
    - name: rear
      output: /rpl/depth/rear
      zed: {device: 1}
  window: 100
