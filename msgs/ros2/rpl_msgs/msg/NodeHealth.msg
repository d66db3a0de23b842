# Heartbeat of an rpl-rs node, published about once a second. Topic /rpl/health.
uint8 LEVEL_OK=0
uint8 LEVEL_WARN=1
uint8 LEVEL_ERROR=2

std_msgs/Header header
string node                # fully qualified node name
uint8 level                # LEVEL_*
string message             # human-readable summary
uint64 seq                 # heartbeat counter, from 0
float64 uptime             # [s] since the node started
string[] counter_names
uint64[] counter_values    # one per name
