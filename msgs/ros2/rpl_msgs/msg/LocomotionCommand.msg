# Locomotion (lower-body) goal for the locomotion policy: the paper's G^l
# (velocity, yaw rate, stance/walk mode, root height, torso orientation).
# Topic /rpl/cmd/locomotion. Root height and torso orientation are tracked in stance only.
uint8 MODE_STANCE=0
uint8 MODE_WALK=1

std_msgs/Header header
uint8 mode            # MODE_STANCE or MODE_WALK
float32 vx            # forward velocity [m/s], pelvis heading frame
float32 vy            # lateral velocity [m/s], left positive
float32 yaw_rate      # [rad/s], counter-clockwise positive
float32 base_height   # pelvis height target [m]
float32 waist_yaw     # torso orientation targets [rad]
float32 waist_roll
float32 waist_pitch
