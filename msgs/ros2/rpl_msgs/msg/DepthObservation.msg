# Stacked multi-view depth for the perceptive locomotion policy: the paper's D_t, preprocessed,
# with the DFSV per-camera scales. Topic /rpl/perception.
std_msgs/Header header
string[] camera_names                   # one per camera, in stacking order
builtin_interfaces/Time[] source_stamps # capture stamp of each camera's frame
float32[] dfsv_scales                   # DFSV scale delta_i per camera, in [0, 1]
uint32 height                           # rows per camera image
uint32 width                            # columns per camera image
float32 near                            # clip range [m] the data was normalized from
float32 far
float32[] data                          # [camera][row][col], normalized as the policy spec says
