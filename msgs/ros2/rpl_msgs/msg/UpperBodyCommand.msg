# Upper-body goal for the upper-body policy: the paper's G^u (absolute joint targets).
# Topic /rpl/cmd/upper_body. Joints not listed keep their default targets.
std_msgs/Header header
uint8[] joint_indices   # unitree_hg motor indices (G1 29 DoF: 12..14 waist, 15..28 arms)
float32[] q             # absolute joint targets [rad], one per index
