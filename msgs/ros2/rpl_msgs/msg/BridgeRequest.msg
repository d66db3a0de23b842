# A request to change the PD bridge's state. Topic /rpl/bridge/request.
uint8 REQUEST_ZERO_TORQUE=0
uint8 REQUEST_START=1       # ramp to the default pose, then hold
uint8 REQUEST_ACTIVATE=2    # forward policy targets (from hold)
uint8 REQUEST_DAMP=3
uint8 REQUEST_ESTOP=4

std_msgs/Header header
uint8 request   # REQUEST_*
string reason   # logged with the transition
