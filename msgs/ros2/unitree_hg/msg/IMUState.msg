# Pelvis IMU of the Unitree G1 (unitree_hg::msg::dds_::IMUState_).
float32[4] quaternion     # w, x, y, z
float32[3] gyroscope      # body frame [rad/s]
float32[3] accelerometer  # body frame [m/s^2]
float32[3] rpy            # roll, pitch, yaw [rad]
int16 temperature
