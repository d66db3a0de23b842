# Time since the epoch (or sim start), as ROS 2 defines it.
int32 sec
uint32 nanosec
