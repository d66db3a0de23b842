# The state of a scripted task with a verdict (e.g. crossing RPL's sim-to-sim course).
# Topic /rpl/scenario/status (latched).
uint8 STATE_RUNNING=0
uint8 STATE_PASS=1
uint8 STATE_FAIL=2

std_msgs/Header header
string task        # the task's name
uint8 state        # STATE_*
string phase       # the phase now (e.g. stand, forward, backward, done)
string reason      # why it passed or failed (empty while running)
float64 progress   # how far it got: the pelvis x reached in the current leg (m)
uint32 legs_passed # legs (crossings) passed so far
float64 elapsed    # seconds of the task so far (sim time)
