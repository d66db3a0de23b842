# Terrain heights around the robot for privileged (teacher) policies, from the sim's ground
# truth (the robot has no such sensor). Topic /rpl/sim/height_scan.
# A grid of points in the pelvis yaw frame (x forward, y left, centred on the pelvis); each value
# is the pelvis height above the terrain under that point: pelvis_z - terrain_z (m), +inf where
# no terrain is under the point.
std_msgs/Header header   # stamp: the sim time of the state it was computed from
uint32 tick              # LowState tick of that state
float32[] x              # point offsets along x (m), rear to front
float32[] y              # point offsets along y (m), right to left
float32[] data           # len(x) * len(y) values, x-major: index = len(y) * ix + iy
