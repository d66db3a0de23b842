# State of the PD bridge (the only node that commands motors). Topic /rpl/bridge/status.
uint8 STATE_ZERO_TORQUE=0   # start: all motors disabled
uint8 STATE_RAMP=1          # moving from the measured pose to the default pose
uint8 STATE_HOLD=2          # holding the default pose
uint8 STATE_ACTIVE=3        # forwarding policy targets
uint8 STATE_DAMPING=4       # kp = 0, kd from config; left only on explicit request

uint32 FAULT_STATE_STALE=1
uint32 FAULT_TARGETS_STALE=2
uint32 FAULT_TILT=4
uint32 FAULT_ESTOP=8
uint32 FAULT_BAD_INPUT=16

std_msgs/Header header
uint8 state                  # STATE_*
string reason                # why the last transition happened
float64 time_in_state        # [s]
uint32 faults                # FAULT_* bits active now
uint64 lowstate_received
uint64 lowstate_rejected     # CRC failures and non-finite frames
uint64 targets_received
uint64 targets_rejected      # malformed or non-finite targets
uint64 lowcmd_sent
float64 target_age           # age of the newest targets [s], -1 if none yet
