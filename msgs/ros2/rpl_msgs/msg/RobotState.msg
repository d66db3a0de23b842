# Robot state for the policies, published by the PD bridge from each accepted LowState.
# Topic /rpl/state. Joint arrays are in unitree_hg motor order 0..28 (the policies' order).
std_msgs/Header header         # stamp: when the LowState was received (sim time in sim)
uint32 tick                    # LowState tick
uint8 mode_machine
float32[29] q                  # joint positions [rad]
float32[29] dq                 # joint velocities [rad/s]
float32[29] tau_est            # estimated joint torques [N m]
float32[4] quaternion          # pelvis orientation w, x, y, z
float32[3] gyroscope           # pelvis angular velocity, body frame [rad/s]
float32[3] accelerometer       # body frame [m/s^2]
float32[3] rpy                 # roll, pitch, yaw [rad]
float32[3] projected_gravity   # (0, 0, -1) rotated into the pelvis frame
WirelessRemote remote
