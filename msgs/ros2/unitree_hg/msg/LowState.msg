# Low-level state of the Unitree G1 (unitree_hg::msg::dds_::LowState_), topic rt/lowstate, 500 Hz.
# crc is Unitree's crc32_core over the packed C struct (2092 bytes) without the crc word.
uint32[2] version
uint8 mode_pr
uint8 mode_machine
uint32 tick
IMUState imu_state
MotorState[35] motor_state
uint8[40] wireless_remote   # raw wireless remote frame (see rpl_msgs/WirelessRemote)
uint32[4] reserve
uint32 crc
