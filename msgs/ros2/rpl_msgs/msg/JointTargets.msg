# Joint targets computed by a policy, consumed by the PD bridge.
# Topics /rpl/action/lower and /rpl/action/upper.
std_msgs/Header header                # stamp: when the targets were computed
builtin_interfaces/Time state_stamp   # stamp of the RobotState they were computed from
uint32 state_tick                     # LowState tick of that state
string source                         # the node or policy that produced them
uint8[] joint_indices                 # unitree_hg motor indices
float32[] q                           # position targets [rad], one per index
float32[] kp                          # empty: the bridge's configured gains; else one per index
float32[] kd                          # empty: the bridge's configured gains; else one per index
