# A policy's raw output at one step: its action after the clip (before scale and offset), by
# motor. Topic node.action_topic of rpl-policy (e.g. /rpl/action/raw/rpl_student), read by a
# second policy whose observation holds this one's last action (the split loco-manipulation
# set-up), and recorded for training.
std_msgs/Header header                # stamp: when it was computed
builtin_interfaces/Time state_stamp   # stamp of the RobotState it was computed from
uint32 state_tick                     # LowState tick of that state
string source                         # the policy
uint8[] joint_indices                 # unitree_hg motor of each action element
float32[] action                      # clipped raw action, one per index
