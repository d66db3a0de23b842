# Low-level command to the Unitree G1 (unitree_hg::msg::dds_::LowCmd_), topic rt/lowcmd.
# crc is Unitree's crc32_core over the packed C struct (1004 bytes) without the crc word.
uint8 mode_pr             # 0 = PR (pitch/roll serial for ankles and waist), 1 = AB
uint8 mode_machine        # robot type: copy from LowState (5 = G1 29 DoF rev 1.0)
MotorCmd[35] motor_cmd    # indexed by motor; the G1 29 DoF uses 0..28
uint32[4] reserve
uint32 crc
