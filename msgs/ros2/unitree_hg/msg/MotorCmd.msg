# One motor command of the Unitree G1 low-level API (unitree_hg::msg::dds_::MotorCmd_).
# Applied by the motor driver as tau + kp * (q - q_meas) + kd * (dq - dq_meas).
uint8 mode      # 0 = no torque (disabled), 1 = enabled
float32 q       # target position [rad]
float32 dq      # target velocity [rad/s]
float32 tau     # feed-forward torque [N m]
float32 kp      # position gain [N m / rad]
float32 kd      # velocity gain [N m s / rad]
uint32 reserve
