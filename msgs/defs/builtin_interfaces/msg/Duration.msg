# A span of time, as ROS 2 defines it.
int32 sec
uint32 nanosec
