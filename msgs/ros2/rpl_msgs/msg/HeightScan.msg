# Terrain heights around the robot for privileged (teacher) policies, from the sim's ground
# truth (the robot has no such sensor). Topic /rpl/sim/height_scan.
# A grid of points in the pelvis yaw frame (x forward, y left, centred on the pelvis), the world
# height of the terrain under each and of the pelvis, in f64, so a consumer computes its value in
# the order it needs (RPL's teachers read clip(pelvis_z - 0.7 - terrain_z, -0.5, 0.5)).
std_msgs/Header header   # stamp: the sim time of the state it was computed from
uint32 tick              # LowState tick of that state
float32[] x              # point offsets along x (m), rear to front
float32[] y              # point offsets along y (m), right to left
float64 pelvis_z         # pelvis height (world z, m)
float64[] terrain_z      # len(x) * len(y) terrain heights (world z, m), x-major: index
                         # len(y) * ix + iy; -inf where no terrain is under the point
